// Reading and writing the CSV logs the `ironcal` command works on.
//
// Native layout (the shared BROAD logs): a header naming the columns
//   t,gx,gy,gz,ax,ay,az,mx,my,mz[,ref_qw,ref_qx,ref_qy,ref_qz][,anything else]
// in any order; units s, rad/s, m/s², µT; reference quaternion Hamilton,
// scalar first, sensor to ENU. Extra columns are ignored. A row whose three
// magnetometer cells are empty is an IMU-only row (and vice versa); a
// partly empty triple is read as NaN, so the estimator counts it as a
// non-finite sample. Empty reference cells mean "no reference".
#pragma once

#include <cstdint>
#include <istream>
#include <ostream>
#include <string>

#include "ironcal/calibrate.h"

namespace ironcal {

struct CsvReadReport {
  std::uint64_t rows = 0;              // data rows read into the log
  std::uint64_t truncated_last_line = 0;  // 1 if the file ended inside a row (dropped)
  bool has_reference = false;
};

// Throws std::invalid_argument with file, line and column for: no header,
// missing required columns, a cell that is not a number, a row with too few
// or too many cells (other than a truncated last line, which is dropped and
// reported), lines over 1 MiB, and files with no data rows.
SensorLog read_log_csv(std::istream& in, const std::string& name, CsvReadReport* report = nullptr);
SensorLog read_log_csv(const std::string& path, CsvReadReport* report = nullptr);

// Writes the same layout (with ref_q* when any row has a reference).
void write_log_csv(std::ostream& out, const SensorLog& log);

}  // namespace ironcal
