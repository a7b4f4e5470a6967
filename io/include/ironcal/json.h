// The JSON report of `ironcal calibrate` (schema in the README).
#pragma once

#include <ostream>
#include <string>

#include "ironcal/calibrate.h"

namespace ironcal {

// Writes one result as a JSON object. `log_name` is recorded as "log".
void write_result_json(std::ostream& out, const CalibrationResult& r, const std::string& log_name);

}  // namespace ironcal
