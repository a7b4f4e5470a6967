#include "ironcal/log_csv.h"

#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <limits>
#include <stdexcept>
#include <vector>

namespace ironcal {
namespace {

constexpr std::size_t kMaxLine = 1 << 20;

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    std::string cell = line.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    while (!cell.empty() && (cell.back() == ' ' || cell.back() == '\r' || cell.back() == '\t')) cell.pop_back();
    std::size_t b = 0;
    while (b < cell.size() && (cell[b] == ' ' || cell[b] == '\t')) ++b;
    out.push_back(cell.substr(b));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

// Empty cell: nullopt. Otherwise a number (nan/inf accepted: the estimator
// counts them) or an error naming the place.
bool parse_cell(const std::string& cell, double* v, const std::string& where) {
  if (cell.empty()) return false;
  errno = 0;
  char* end = nullptr;
  *v = std::strtod(cell.c_str(), &end);
  if (end == cell.c_str() || *end != '\0') {
    throw std::invalid_argument(where + ": '" + cell.substr(0, 40) + "' is not a number");
  }
  return true;
}

}  // namespace

SensorLog read_log_csv(std::istream& in, const std::string& name, CsvReadReport* report) {
  CsvReadReport rep;
  std::string line;
  std::size_t line_no = 0;
  auto next_line = [&](std::string* l) -> bool {
    if (!std::getline(in, *l)) return false;
    ++line_no;
    if (l->size() > kMaxLine) {
      throw std::invalid_argument(name + ":" + std::to_string(line_no) + ": line longer than 1 MiB");
    }
    return true;
  };
  if (!next_line(&line)) throw std::invalid_argument(name + ": empty file (no header)");
  if (line.find('\0') != std::string::npos) {
    throw std::invalid_argument(name + ": binary data, not a CSV log");
  }
  const std::vector<std::string> header = split(line);
  auto col = [&](const char* c) -> int {
    for (std::size_t i = 0; i < header.size(); ++i) {
      if (header[i] == c) return static_cast<int>(i);
    }
    return -1;
  };
  const char* required[] = {"t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"};
  std::array<int, 10> idx{};
  std::string missing;
  for (int k = 0; k < 10; ++k) {
    idx[k] = col(required[k]);
    if (idx[k] < 0) missing += std::string(missing.empty() ? "" : ", ") + required[k];
  }
  if (!missing.empty()) {
    throw std::invalid_argument(name + ": missing column(s) " + missing +
                                " (expected header t,gx,gy,gz,ax,ay,az,mx,my,mz)");
  }
  std::array<int, 4> ref_idx{col("ref_qw"), col("ref_qx"), col("ref_qy"), col("ref_qz")};
  const bool has_ref_cols = ref_idx[0] >= 0 && ref_idx[1] >= 0 && ref_idx[2] >= 0 && ref_idx[3] >= 0;

  SensorLog log;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  while (next_line(&line)) {
    if (line.empty() || line == "\r") continue;
    const bool last_without_newline = in.eof();
    const std::vector<std::string> cells = split(line);
    const std::string where = name + ":" + std::to_string(line_no);
    if (cells.size() != header.size()) {
      if (last_without_newline && cells.size() < header.size()) {
        rep.truncated_last_line = 1;  // the logger stopped mid-row
        break;
      }
      throw std::invalid_argument(where + ": expected " + std::to_string(header.size()) +
                                  " cells, got " + std::to_string(cells.size()));
    }
    auto read3 = [&](int first, Vec3d* v) -> bool {  // false: all three empty
      int present = 0;
      for (int k = 0; k < 3; ++k) {
        double x = nan;
        if (parse_cell(cells[idx[first + k]], &x, where + ", column '" + required[first + k] + "'")) ++present;
        (*v)[k] = x;
      }
      return present > 0;
    };
    double t = nan;
    if (!parse_cell(cells[idx[0]], &t, where + ", column 't'")) {
      throw std::invalid_argument(where + ", column 't': empty time");
    }
    Vec3d gyr, acc, mag;
    const bool g = read3(1, &gyr);
    const bool a = read3(4, &acc);
    const bool m = read3(7, &mag);
    Eigen::Quaterniond q;
    bool ref = false;
    if (has_ref_cols) {
      double wxyz[4];
      int present = 0;
      for (int k = 0; k < 4; ++k) {
        wxyz[k] = nan;
        if (parse_cell(cells[ref_idx[k]], &wxyz[k], where + ", reference quaternion")) ++present;
      }
      const double norm = std::sqrt(wxyz[0] * wxyz[0] + wxyz[1] * wxyz[1] + wxyz[2] * wxyz[2] + wxyz[3] * wxyz[3]);
      ref = present == 4 && std::isfinite(norm) && std::abs(norm - 1.0) < 1e-3;
      if (ref) q = Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]).normalized();
      rep.has_reference = rep.has_reference || ref;
    }
    const bool imu = g || a;
    log.push_back(t, imu ? &gyr : nullptr, imu ? &acc : nullptr, m ? &mag : nullptr, ref ? &q : nullptr);
  }
  if (log.size() == 0) throw std::invalid_argument(name + ": no data rows");
  rep.rows = log.size();
  if (report) *report = rep;
  return log;
}

SensorLog read_log_csv(const std::string& path, CsvReadReport* report) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open file");
  return read_log_csv(in, path, report);
}

void write_log_csv(std::ostream& out, const SensorLog& log) {
  log.validate();
  bool any_ref = false;
  for (auto r : log.has_ref) any_ref = any_ref || r;
  out << "t,gx,gy,gz,ax,ay,az,mx,my,mz" << (any_ref ? ",ref_qw,ref_qx,ref_qy,ref_qz" : "") << "\n";
  out << std::setprecision(10);
  auto put3 = [&](bool has, const Vec3d& v) {
    for (int k = 0; k < 3; ++k) {
      out << ',';
      if (has) out << v[k];
    }
  };
  for (std::size_t i = 0; i < log.size(); ++i) {
    out << log.t[i];
    put3(log.has_imu[i], log.gyr[i]);
    put3(log.has_imu[i], log.acc[i]);
    put3(log.has_mag[i], log.mag[i]);
    if (any_ref) {
      const auto& q = log.ref_q_es[i];
      if (log.has_ref[i]) {
        out << ',' << q.w() << ',' << q.x() << ',' << q.y() << ',' << q.z();
      } else {
        out << ",,,,";
      }
    }
    out << '\n';
  }
}

}  // namespace ironcal
