// The JSON report of `ironcal calibrate` (schema in the README).
#pragma once

#include <ostream>
#include <string>

#include "ironcal/calibrate.h"

namespace ironcal {

// Writes one result as a JSON object: the fields of describe_result
// (result_fields.h) in order, numbers in their shortest exact form, and a
// last "units" object naming the unit of every field that has one.
void write_result_json(std::ostream& out, const CalibrationResult& r, const std::string& log_name);

}  // namespace ironcal
