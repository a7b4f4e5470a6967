#include "ironcal/json.h"

#include <string>

#include "ironcal/result_fields.h"

namespace ironcal {
namespace {

std::string str(const std::string& v) {
  std::string o = "\"";
  for (char c : v) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      o += ' ';
    } else {
      o += c;
    }
  }
  return o + "\"";
}

void write_value(std::string& o, const Value& v, int indent);

void write_fields(std::string& o, const std::vector<Field>& fields, int indent) {
  // Objects with many fields one per line (indent > 0), small ones inline.
  const bool lines = indent > 0 && fields.size() > 8;
  const std::string pad(static_cast<std::size_t>(lines ? indent + 2 : 0), ' ');
  o += "{";
  for (std::size_t k = 0; k < fields.size(); ++k) {
    o += k ? "," : "";
    o += lines ? "\n" + pad : (k ? " " : "");
    o += str(fields[k].name) + ": ";
    write_value(o, fields[k].value, lines ? indent + 2 : 0);
  }
  if (lines) o += "\n" + std::string(static_cast<std::size_t>(indent), ' ');
  o += "}";
}

void write_value(std::string& o, const Value& v, int indent) {
  switch (v.kind) {
    case Value::Kind::kNull: o += "null"; return;
    case Value::Kind::kBool: o += v.b ? "true" : "false"; return;
    case Value::Kind::kInt: o += std::to_string(v.i); return;
    case Value::Kind::kNumber: o += format_number(v.x); return;
    case Value::Kind::kString: o += str(v.s); return;
    case Value::Kind::kArray: {
      const std::size_t cols = v.shape.size() == 2 ? v.shape[1] : v.a.size();
      const std::size_t rows = v.shape.size() == 2 ? v.shape[0] : 1;
      if (v.shape.size() == 2) o += "[";
      for (std::size_t i = 0; i < rows; ++i) {
        o += i ? ", [" : "[";
        for (std::size_t j = 0; j < cols; ++j) o += (j ? ", " : "") + format_number(v.a[i * cols + j]);
        o += "]";
      }
      if (v.shape.size() == 2) o += "]";
      return;
    }
    case Value::Kind::kList:
      o += "[";
      for (std::size_t k = 0; k < v.items.size(); ++k) {
        o += k ? ", " : "";
        write_value(o, v.items[k], 0);
      }
      o += "]";
      return;
    case Value::Kind::kObject: write_fields(o, v.fields, indent); return;
  }
}

// "units": every field with a unit, nested ones by their dotted path.
void collect_units(const std::vector<Field>& fields, const std::string& prefix, std::vector<Field>* out) {
  for (const Field& f : fields) {
    if (!f.unit.empty()) out->push_back({prefix + f.name, "", Value::string(f.unit)});
    if (f.value.kind == Value::Kind::kObject && f.name != "exports") {
      collect_units(f.value.fields, prefix + f.name + ".", out);
    }
  }
}

}  // namespace

void write_result_json(std::ostream& out, const CalibrationResult& r, const std::string& log_name) {
  std::vector<Field> fields = describe_result(r, log_name);
  std::vector<Field> units;
  collect_units(fields, "", &units);
  fields.push_back({"units", "", Value::object(std::move(units))});
  std::string o = "{";
  for (std::size_t k = 0; k < fields.size(); ++k) {
    o += (k ? ",\n  " : "\n  ") + str(fields[k].name) + ": ";
    write_value(o, fields[k].value, 2);
  }
  o += "\n}\n";
  out << o;
}

}  // namespace ironcal
