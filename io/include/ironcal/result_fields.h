// One description of a CalibrationResult: every reported field with its
// name, unit and value, in a fixed order. The JSON report (json.h) and the
// Python result (ironcal.CalibrationResult) are both made from it, so they
// have the same keys, units and values. Per-row series (the calibrated
// reading and statuses of every input row) are not fields: they go to the
// per-row CSV (rows_csv.h) and to Python arrays.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "ironcal/calibrate.h"

namespace ironcal {

struct Field;

// A JSON-shaped value. Numbers that are not finite are written as null.
struct Value {
  enum class Kind { kNull, kBool, kInt, kNumber, kString, kArray, kList, kObject };
  Kind kind = Kind::kNull;
  bool b = false;
  std::int64_t i = 0;
  double x = 0.0;
  std::string s;
  // kArray: numbers, row-major; shape {n} (vector) or {rows, cols} (matrix).
  std::vector<std::size_t> shape;
  std::vector<double> a;
  std::vector<Value> items;   // kList
  std::vector<Field> fields;  // kObject

  static Value null() { return Value(); }
  static Value boolean(bool v);
  static Value integer(std::int64_t v);
  static Value number(double v);
  static Value string(std::string v);
  static Value vector(const Vec3d& v);
  static Value matrix(const Eigen::MatrixXd& m);
  static Value list(std::vector<Value> v);
  static Value object(std::vector<Field> f);
};

struct Field {
  std::string name;
  std::string unit;  // "uT", "s", "deg", "rad/s", "" (dimensionless, text, counts)
  Value value;
};

// The result's fields, "log" (the log's name) first.
std::vector<Field> describe_result(const CalibrationResult& r, const std::string& log_name);

// Shortest text that reads back as the same double ("0.1", "44.3",
// "1e-05", "2.0"); "null" when not finite.
std::string format_number(double v);

}  // namespace ironcal
