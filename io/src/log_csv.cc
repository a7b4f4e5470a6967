#include "ironcal/log_csv.h"

#include "ironcal/rotation.h"

#include <memory>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cstdio>
#include <sstream>

#include <zlib.h>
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

// Cells of one line: separated by delim outside double quotes; a quoted
// cell loses its quotes ("" inside stands for "); surrounding blanks and a
// trailing CR are dropped.
void split(const std::string& line, char delim, std::vector<std::string>* out) {
  // The cells' strings are reused from line to line: no allocation per cell.
  std::size_t n = 0;
  auto blank = [delim](char c) { return c == ' ' || c == '\r' || (c == '\t' && delim != '\t'); };
  auto put = [&](const std::string& src, std::size_t b, std::size_t e) {  // src[b, e), trimmed
    while (e > b && blank(src[e - 1])) --e;
    while (b < e && blank(src[b])) ++b;
    if (n == out->size()) out->emplace_back();
    (*out)[n++].assign(src, b, e - b);
  };
  if (line.find('"') == std::string::npos) {  // the usual line: cells are plain ranges
    for (std::size_t b = 0;;) {
      const std::size_t e = line.find(delim, b);
      put(line, b, e == std::string::npos ? line.size() : e);
      if (e == std::string::npos) break;
      b = e + 1;
    }
    out->resize(n);
    return;
  }
  std::string cell;
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (c == '"') {
      if (quoted && i + 1 < line.size() && line[i + 1] == '"') {
        cell += '"';
        ++i;
      } else {
        quoted = !quoted;
      }
    } else if (c == delim && !quoted) {
      put(cell, 0, cell.size());
      cell.clear();
    } else {
      cell += c;
    }
  }
  put(cell, 0, cell.size());
  out->resize(n);
}

// The header's delimiter: comma, else tab, else semicolon.
char detect_delimiter(const std::string& header) {
  for (char d : {',', '\t', ';'}) {
    if (header.find(d) != std::string::npos) return d;
  }
  return ',';
}

// Empty cell: false. Otherwise a number (nan/inf accepted: the estimator
// counts them) or an error naming the place (where(): built only then).
template <typename Where>
bool parse_cell(const std::string& cell, double* v, const Where& where) {
  if (cell.empty()) return false;
  // std::from_chars: correctly rounded like strtod, without its locale and
  // errno handling. What it does not take ("+1", hex, out of range) goes to
  // strtod, which decides.
  const char* const first = cell.data();
  const char* const last = first + cell.size();
  const auto [ptr, ec] = std::from_chars(first, last, *v);
  if (ec == std::errc() && ptr == last) return true;
  char* end = nullptr;
  *v = std::strtod(cell.c_str(), &end);
  if (end == cell.c_str() || *end != '\0') {
    const bool decimal_comma = *end == ',';
    throw std::invalid_argument(where() + ": '" + cell.substr(0, 40) + "' is not a number" +
                                (decimal_comma ? " (a decimal comma? numbers need a decimal point)" : ""));
  }
  return true;
}

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

const char* quantity_of(const std::string& field) {
  if (field == "t") return "time";
  switch (field[0]) {
    case 'g': return "gyro";
    case 'a': return "acc";
    case 'm': return "mag";
    default: return "other";
  }
}

// "Gyroscope X (deg/s)" → field "gx", unit "deg/s"; "Time (s)" → "t", "s".
bool recognise(const std::string& header, std::string* field, std::string* unit) {
  std::string name = header;
  unit->clear();
  const auto open = header.find('(');
  const auto close = header.rfind(')');
  if (open != std::string::npos && close != std::string::npos && close > open) {
    *unit = header.substr(open + 1, close - open - 1);
    name = header.substr(0, open);
  }
  name = lower(name);
  while (!name.empty() && name.back() == ' ') name.pop_back();
  if (name == "time" || name == "timestamp" || name == "t") {
    *field = "t";
    return true;
  }
  const char* prefix = nullptr;
  if (name.rfind("gyro", 0) == 0) prefix = "g";
  else if (name.rfind("acc", 0) == 0) prefix = "a";
  else if (name.rfind("mag", 0) == 0) prefix = "m";
  if (!prefix || name.size() < 2) return false;
  const char axis = name.back();
  if ((axis != 'x' && axis != 'y' && axis != 'z') || name[name.size() - 2] != ' ') return false;
  *field = std::string(prefix) + axis;
  return true;
}

// Whole file into memory, gunzipped when it starts with the gzip magic.
std::string read_file(const std::string& path, bool* gz) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::invalid_argument(path + ": cannot open file");
  std::string head(2, '\0');
  in.read(&head[0], 2);
  *gz = in.gcount() == 2 && static_cast<unsigned char>(head[0]) == 0x1f &&
        static_cast<unsigned char>(head[1]) == 0x8b;
  if (!*gz) return std::string();
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw std::invalid_argument(path + ": cannot open gzip file");
  std::string out;
  char buf[1 << 16];
  int n;
  while ((n = gzread(f, buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(n));
  int err = 0;
  const char* msg = gzerror(f, &err);
  const bool bad = n < 0 || (err != Z_OK && err != Z_STREAM_END);
  const std::string why = bad && msg ? msg : "";
  gzclose(f);
  // A truncated gzip stream still yields its complete rows; the CSV reader
  // then drops and reports a partial last line.
  if (bad && out.empty()) throw std::invalid_argument(path + ": corrupt gzip data (" + why + ")");
  return out;
}

}  // namespace

const std::vector<std::string>& csv_fields() {
  static const std::vector<std::string> fields = {"t",  "gx", "gy", "gz", "ax",     "ay",     "az",
                                                  "mx", "my", "mz", "ref_qw", "ref_qx", "ref_qy", "ref_qz"};
  return fields;
}

double unit_factor(const std::string& quantity, const std::string& unit_in) {
  const std::string u = lower(unit_in);
  struct U { const char* q; const char* name; double f; };
  static const U units[] = {
      {"time", "s", 1.0}, {"time", "ms", 1e-3}, {"time", "us", 1e-6}, {"time", "µs", 1e-6}, {"time", "ns", 1e-9},
      {"gyro", "rad/s", 1.0}, {"gyro", "deg/s", M_PI / 180.0}, {"gyro", "dps", M_PI / 180.0},
      {"gyro", "°/s", M_PI / 180.0},
      {"acc", "m/s^2", 1.0}, {"acc", "m/s2", 1.0}, {"acc", "m/s²", 1.0}, {"acc", "g", kGravity},
      {"mag", "ut", 1.0}, {"mag", "µt", 1.0}, {"mag", "nt", 1e-3}, {"mag", "mg", 0.1}, {"mag", "g", 100.0},
      {"mag", "gauss", 100.0}, {"mag", "t", 1e6}};
  std::string accepted;
  for (const U& x : units) {
    if (quantity != x.q) continue;
    if (u == x.name) return x.f;
    accepted += std::string(accepted.empty() ? "" : ", ") + x.name;
  }
  throw std::invalid_argument("unknown " + quantity + " unit '" + unit_in + "' (accepted: " + accepted + ")");
}


struct CsvLogReader::Impl {
  std::istream& in;
  std::string name;
  CsvReadReport rep;
  std::string line;
  std::size_t line_no = 0;
  std::vector<std::string> header;
  std::array<int, 10> idx{};
  std::array<int, 4> ref_idx{};
  bool has_ref_cols = false;
  char delim = ',';
  std::vector<std::string> cells;
  double f_t = 1, f_g = 1, f_a = 1, f_m = 1;
  bool done = false;
  Impl(std::istream& s, const std::string& n) : in(s), name(n) {}
  bool next_line(std::string* l) {
    if (!std::getline(in, *l)) return false;
    ++line_no;
    if (l->size() > kMaxLine) {
      throw std::invalid_argument(name + ":" + std::to_string(line_no) + ": line longer than 1 MiB");
    }
    return true;
  }
};

const char* const kRequired[] = {"t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"};

CsvLogReader::CsvLogReader(std::istream& in, const std::string& name, const CsvLayout& layout)
    : impl_(std::make_unique<Impl>(in, name)) {
  Impl& m = *impl_;
  CsvReadReport& rep = m.rep;
  std::string& line = m.line;
  if (!m.next_line(&line)) throw std::invalid_argument(name + ": empty file (no header)");
  if (line.find('\0') != std::string::npos) {
    throw std::invalid_argument(name + ": binary data, not a CSV log");
  }
  if (line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // UTF-8 byte-order mark
  m.delim = detect_delimiter(line);
  rep.delimiter = m.delim;
  split(line, m.delim, &m.header);
  const std::vector<std::string>& header = m.header;
  const char* const* required = kRequired;
  const char* ref_names[] = {"ref_qw", "ref_qx", "ref_qy", "ref_qz"};
  for (const auto& entry : layout.columns) {
    const std::string& field = entry.first;
    auto is = [&](const char* k) { return field == k; };
    if (std::none_of(std::begin(kRequired), std::end(kRequired), is) &&
        std::none_of(std::begin(ref_names), std::end(ref_names), is)) {
      throw std::invalid_argument("unknown column field '" + field +
                                  "' (fields: t, gx, gy, gz, ax, ay, az, mx, my, mz, ref_qw, ref_qx, ref_qy, ref_qz)");
    }
  }
  std::map<std::string, int> where_col;
  std::map<std::string, std::string> header_unit;  // quantity → unit read from the header
  for (std::size_t i = 0; i < header.size(); ++i) {
    const std::string& h = header[i];
    where_col.emplace(h, static_cast<int>(i));
    std::string field, unit;
    if (recognise(h, &field, &unit)) {
      where_col.emplace(field, static_cast<int>(i));
      if (!unit.empty()) header_unit.emplace(quantity_of(field), unit);
    }
  }
  auto col = [&](const std::string& field) -> int {
    auto it = layout.columns.find(field);
    const std::string& key = it != layout.columns.end() ? it->second : field;
    auto c = where_col.find(key);
    if (it != layout.columns.end() && c == where_col.end()) {
      throw std::invalid_argument(name + ": no column named '" + key + "' (for " + field + ")");
    }
    return c == where_col.end() ? -1 : c->second;
  };
  std::string missing;
  for (int k = 0; k < 10; ++k) {
    m.idx[k] = col(required[k]);
    if (m.idx[k] < 0) missing += std::string(missing.empty() ? "" : ", ") + required[k];
    else rep.columns[required[k]] = header[static_cast<std::size_t>(m.idx[k])];
  }
  if (!missing.empty()) {
    throw std::invalid_argument(name + ": missing column(s) " + missing +
                                " (expected header t,gx,gy,gz,ax,ay,az,mx,my,mz, headers like "
                                "'Gyroscope X (deg/s)', or a column mapping)");
  }
  m.ref_idx = {col(ref_names[0]), col(ref_names[1]), col(ref_names[2]), col(ref_names[3])};
  m.has_ref_cols = m.ref_idx[0] >= 0 && m.ref_idx[1] >= 0 && m.ref_idx[2] >= 0 && m.ref_idx[3] >= 0;
  auto unit_for = [&](const char* quantity, const std::optional<std::string>& given, const char* def) {
    if (given) return *given;
    auto it = header_unit.find(quantity);
    return it == header_unit.end() ? std::string(def) : it->second;
  };
  rep.time_unit = unit_for("time", layout.time_unit, "s");
  rep.gyro_unit = unit_for("gyro", layout.gyro_unit, "rad/s");
  rep.acc_unit = unit_for("acc", layout.acc_unit, "m/s^2");
  rep.mag_unit = unit_for("mag", layout.mag_unit, "uT");
  m.f_t = unit_factor("time", rep.time_unit);
  m.f_g = unit_factor("gyro", rep.gyro_unit);
  m.f_a = unit_factor("acc", rep.acc_unit);
  m.f_m = unit_factor("mag", rep.mag_unit);
}

CsvLogReader::~CsvLogReader() = default;

const CsvReadReport& CsvLogReader::report() const { return impl_->rep; }

bool CsvLogReader::next(LogRow* row) {
  Impl& m = *impl_;
  if (m.done) return false;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<std::string>& header = m.header;
  const char* const* required = kRequired;
  std::string& line = m.line;
  while (m.next_line(&line)) {
    if (line.empty() || line == "\r") continue;
    const bool last_without_newline = m.in.eof();
    split(line, m.delim, &m.cells);
    const std::vector<std::string>& cells = m.cells;
    auto where = [&m] { return m.name + ":" + std::to_string(m.line_no); };
    if (cells.size() != header.size()) {
      if (last_without_newline && cells.size() < header.size()) {
        m.rep.truncated_last_line = 1;  // the logger stopped mid-row
        break;
      }
      throw std::invalid_argument(where() + ": expected " + std::to_string(header.size()) +
                                  " cells, got " + std::to_string(cells.size()));
    }
    auto read3 = [&](int first, Vec3d* v) -> bool {  // false: all three empty
      int present = 0;
      for (int k = 0; k < 3; ++k) {
        double x = nan;
        auto at = [&] { return where() + ", column '" + required[first + k] + "'"; };
        if (parse_cell(cells[m.idx[first + k]], &x, at)) ++present;
        (*v)[k] = x;
      }
      return present > 0;
    };
    double t = nan;
    auto at_t = [&] { return where() + ", column 't'"; };
    if (!parse_cell(cells[m.idx[0]], &t, at_t)) {
      throw std::invalid_argument(at_t() + ": empty time");
    }
    const bool g = read3(1, &row->gyr);
    const bool a = read3(4, &row->acc);
    row->has_mag = read3(7, &row->mag);
    row->has_ref = false;
    if (m.has_ref_cols) {
      double wxyz[4];
      int present = 0;
      for (int k = 0; k < 4; ++k) {
        wxyz[k] = nan;
        auto at = [&] { return where() + ", reference quaternion"; };
        if (parse_cell(cells[m.ref_idx[k]], &wxyz[k], at)) ++present;
      }
      const double norm = std::sqrt(wxyz[0] * wxyz[0] + wxyz[1] * wxyz[1] + wxyz[2] * wxyz[2] + wxyz[3] * wxyz[3]);
      row->has_ref = present == 4 && std::isfinite(norm) && std::abs(norm - 1.0) < 1e-3;
      if (row->has_ref) row->q_es = unit_quat_from_wxyz(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
      m.rep.has_reference = m.rep.has_reference || row->has_ref;
    }
    row->has_imu = g || a;
    row->t = t * m.f_t;
    row->gyr *= m.f_g;
    row->acc *= m.f_a;
    row->mag *= m.f_m;
    ++m.rep.rows;
    return true;
  }
  m.done = true;
  return false;
}

SensorLog read_log_csv(std::istream& in, const std::string& name, CsvReadReport* report,
                       const CsvLayout& layout) {
  CsvLogReader reader(in, name, layout);
  SensorLog log;
  LogRow r;
  while (reader.next(&r)) {
    log.push_back(r.t, r.has_imu ? &r.gyr : nullptr, r.has_imu ? &r.acc : nullptr, r.has_mag ? &r.mag : nullptr,
                  r.has_ref ? &r.q_es : nullptr);
  }
  if (log.size() == 0) throw std::invalid_argument(name + ": no data rows");
  if (report) *report = reader.report();
  return log;
}

SensorLog read_log_csv(const std::string& path, CsvReadReport* report, const CsvLayout& layout) {
  bool gz = false;
  const std::string text = read_file(path, &gz);
  CsvReadReport rep;
  SensorLog log;
  if (gz) {
    std::istringstream in(text);
    log = read_log_csv(in, path, &rep, layout);
  } else {
    std::ifstream in(path, std::ios::binary);
    log = read_log_csv(in, path, &rep, layout);
  }
  rep.gzip = gz;
  if (report) *report = rep;
  return log;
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
