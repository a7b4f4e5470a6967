// The files `python3 -m ironcal.plot DIR` draws from (`ironcal calibrate
// --plot DIR`): DIR/result.json (json.h) and DIR/rows.csv with, per
// magnetometer row, t, the raw reading m{x,y,z}, the calibrated one as the
// method gave it (cal_m*) and with the final W, V (fin_m*), |gyro| (rad/s),
// the status, and with a recorded history W, V and their σ at that row.
#pragma once

#include <string>

#include "ironcal/calibrate.h"

namespace ironcal {

// Throws std::invalid_argument when DIR cannot be written.
void write_plot_data(const std::string& dir, const std::string& log_name, const SensorLog& log,
                     const CalibrationResult& r);

}  // namespace ironcal
