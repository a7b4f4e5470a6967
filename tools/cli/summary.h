// The summary `ironcal calibrate` prints on stdout.
#pragma once

#include <string>

#include "ironcal/calibrate.h"

namespace ironcal::cli {

// W, V and σ, time offset, gyro bias, solver, field strength, sample counts,
// change events, RMS and world-direction figures, then the quality report.
void print_summary(const CalibrationResult& r, const std::string& log_name);

}  // namespace ironcal::cli
