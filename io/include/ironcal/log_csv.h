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
#include <map>
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "ironcal/sensor_log.h"

namespace ironcal {

// Other layouts. Headers that carry names and units, like x-io's
// "Time (s)", "Gyroscope X (deg/s)", "Accelerometer X (g)",
// "Magnetometer X (uT)", are recognised and converted automatically.
// Anything else: name the column of each field and give the units.
// Units: time s, ms, us, ns; gyro rad/s, deg/s; accelerometer m/s^2, g;
// magnetometer uT, nT, mG, G, T.
struct CsvLayout {
  std::map<std::string, std::string> columns;  // field (t, gx, ..., mz, ref_qw, ...) → header name
  std::optional<std::string> time_unit, gyro_unit, acc_unit, mag_unit;  // override the header's
};

struct CsvReadReport {
  std::uint64_t rows = 0;              // data rows read into the log
  std::uint64_t truncated_last_line = 0;  // 1 if the file ended inside a row (dropped)
  bool has_reference = false;
  bool gzip = false;
  char delimiter = ',';  // from the header: comma, else tab, else semicolon
  std::string time_unit = "s", gyro_unit = "rad/s", acc_unit = "m/s^2", mag_unit = "uT";
  std::map<std::string, std::string> columns;  // field → header name used
};

// Factor taking a value in `unit` to the library's unit for `quantity`
// ("time", "gyro", "acc", "mag"); throws std::invalid_argument listing the
// accepted units.
// The fields a CsvLayout may map: t gx gy gz ax ay az mx my mz ref_qw ref_qx ref_qy ref_qz.
const std::vector<std::string>& csv_fields();

double unit_factor(const std::string& quantity, const std::string& unit);

// Throws std::invalid_argument with file, line and column for: no header,
// missing required columns, a cell that is not a number, a row with too few
// or too many cells (other than a truncated last line, which is dropped and
// reported), lines over 1 MiB, and files with no data rows.
SensorLog read_log_csv(std::istream& in, const std::string& name, CsvReadReport* report = nullptr,
                       const CsvLayout& layout = CsvLayout());
// One row of a log, as CsvLogReader streams it (library units).
struct LogRow {
  double t = 0.0;
  Vec3d gyr = Vec3d::Zero(), acc = Vec3d::Zero(), mag = Vec3d::Zero();
  bool has_imu = false, has_mag = false, has_ref = false;
  Eigen::Quaterniond q_es = Eigen::Quaterniond::Identity();
};

// The same reader one row at a time, in bounded memory (a day-long log
// streams through): the header is read by the constructor (errors as
// read_log_csv), next() fills the next row or returns false at the end.
// report() is complete once next() has returned false.
class CsvLogReader {
 public:
  CsvLogReader(std::istream& in, const std::string& name, const CsvLayout& layout = CsvLayout());
  ~CsvLogReader();
  bool next(LogRow* row);
  const CsvReadReport& report() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// From a file, plain or gzip-compressed (detected from its first bytes).
SensorLog read_log_csv(const std::string& path, CsvReadReport* report = nullptr,
                       const CsvLayout& layout = CsvLayout());

// Writes the same layout (with ref_q* when any row has a reference).
void write_log_csv(std::ostream& out, const SensorLog& log);

}  // namespace ironcal
