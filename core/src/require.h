// Config validation shared by the core's validate() functions (internal).
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace ironcal::detail {

// Throws std::invalid_argument "Struct.field must be <rule> (got <value>)".
inline void require(bool ok, const char* strct, const char* field, double value, const char* rule) {
  if (ok) return;
  std::ostringstream msg;
  msg << strct << "." << field << " must be " << rule << " (got " << value << ")";
  throw std::invalid_argument(msg.str());
}

}  // namespace ironcal::detail
