// Locale-independent number formatting for error messages.
#pragma once

#include <charconv>
#include <glm/vec3.hpp>
#include <string>

namespace clbvh::detail {

/// The shortest decimal that reads back as `value` ("0.1", "nan", "-inf"), whatever the locale.
inline std::string format_float(float value) {
  char buffer[32];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  return std::string(buffer, result.ptr);
}

/// "(x, y, z)" with each coordinate as format_float writes it.
inline std::string format_vec3(glm::vec3 p) {
  std::string out = "(";  // appended piece by piece: GCC 12 warns (-Wrestrict) on "(" + string
  out.append(format_float(p.x)).append(", ").append(format_float(p.y)).append(", ");
  return out.append(format_float(p.z)).append(")");
}

}  // namespace clbvh::detail
