// Wavefront OBJ input.
//
// tinyobjloader reads the v and f statements and resolves relative indices. It is lenient: it
// reads a malformed number as 0, skips a face with an index out of range, reads indices through
// atoi (undefined for huge values), triangulates quads by their shorter diagonal and can drop
// triangles of an n-gon it fails to ear-clip. So a check of our own goes over the text first and
// stops at the first bad statement with `name:line: message`; tinyobjloader then sees only the v
// and f statements that passed (no other statement, so mtllib, usemtl, g and the rest can neither
// fail nor touch the file system), and the faces are fanned here.
#include <tiny_obj_loader.h>
#include <zlib.h>

#include <cerrno>
#include <charconv>
#include <clbvh/clbvh.hpp>
#include <climits>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "lib/format.hpp"

namespace clbvh {

namespace {

// Every failure of this file is about an input file.
Error file_error(const std::string& message) { return Error(message, ErrorKind::InputFile); }

/// Triangle indices are 32-bit and 0xFFFFFFFF is kMiss.
constexpr std::size_t kMaxTriangles = 0xFFFFFFFEu;
/// tinyobjloader counts vertices and resolves relative indices in int.
constexpr std::size_t kMaxVertices = INT_MAX;

[[noreturn]] void fail(const std::string& name, std::size_t line, const std::string& message) {
  throw file_error(name + ":" + std::to_string(line) + ": " + message);
}

/// A token for a message: quoted, at most 32 bytes, bytes outside printable ASCII as \xNN.
std::string quote(std::string_view token) {
  constexpr std::size_t kMaxShown = 32;
  std::string out = "'";
  for (std::size_t i = 0; i < token.size() && i < kMaxShown; ++i) {
    const auto c = static_cast<unsigned char>(token[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  if (token.size() > kMaxShown) out += "...";
  return out + "'";
}

bool is_blank(char c) { return c == ' ' || c == '\t'; }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

char to_lower(char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c; }

bool starts_with_ignoring_case(std::string_view s, std::string_view lower_prefix) {
  if (s.size() < lower_prefix.size()) return false;
  for (std::size_t i = 0; i < lower_prefix.size(); ++i) {
    if (to_lower(s[i]) != lower_prefix[i]) return false;
  }
  return true;
}

/// Splits text into lines as tinyobjloader's safeGetline does: "\n", "\r\n" or a lone "\r" ends
/// a line. Each line is cut at its first NUL, since tinyobjloader reads it through c_str().
class LineReader {
 public:
  explicit LineReader(std::string_view text) : text_(text) {}

  /// The next line without its terminator; false after the last one.
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    std::size_t end = text_.find_first_of("\r\n", pos_);
    if (end == std::string_view::npos) end = text_.size();
    line = text_.substr(pos_, end - pos_);
    line = line.substr(0, line.find('\0'));
    pos_ = end;
    if (pos_ < text_.size()) {
      const bool crlf = text_[pos_] == '\r' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n';
      pos_ += crlf ? 2 : 1;
    }
    ++number_;
    return true;
  }

  /// The 1-based number of the line next() returned last.
  std::size_t number() const { return number_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t number_ = 0;
};

/// Splits a statement at spaces and tabs, the separators tinyobjloader uses.
class Tokens {
 public:
  explicit Tokens(std::string_view text) : text_(text) {}

  bool next(std::string_view& token) {
    while (pos_ < text_.size() && is_blank(text_[pos_])) ++pos_;
    if (pos_ == text_.size()) return false;
    const std::size_t begin = pos_;
    while (pos_ < text_.size() && !is_blank(text_[pos_])) ++pos_;
    token = text_.substr(begin, pos_ - begin);
    return true;
  }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
};

enum class Statement { Vertex, Face, Other };

/// The kind of a line, and in `body` the line without its comment. A comment starts at a '#'
/// that begins a token, so "1.#INF" stays one (bad) number.
Statement classify(std::string_view line, std::string_view& body) {
  for (std::size_t i = 0; i < line.size(); ++i) {
    if (line[i] == '#' && (i == 0 || is_blank(line[i - 1]))) {
      line = line.substr(0, i);
      break;
    }
  }
  body = line;
  Tokens tokens(line);
  std::string_view keyword;
  if (!tokens.next(keyword)) return Statement::Other;
  if (keyword == "v") return Statement::Vertex;
  if (keyword == "f") return Statement::Face;
  return Statement::Other;
}

enum class NumberKind { Malformed, NonFinite, Finite };

/// NaN and infinity as C libraries print them: "nan", "inf", "infinity", "nan(...)", and
/// MSVC's "1.#INF", "1.#IND", "1.#QNAN", "1.#SNAN".
bool is_non_finite_word(std::string_view s) {
  if (!s.empty() && (s[0] == '+' || s[0] == '-')) s.remove_prefix(1);
  if (starts_with_ignoring_case(s, "nan") || starts_with_ignoring_case(s, "inf")) return true;
  const std::size_t hash = s.find('#');
  if (hash == std::string_view::npos) return false;
  const std::string_view tail = s.substr(hash);
  return starts_with_ignoring_case(tail, "#inf") || starts_with_ignoring_case(tail, "#ind") ||
         starts_with_ignoring_case(tail, "#qnan") || starts_with_ignoring_case(tail, "#snan");
}

/// Checks a coordinate token. Accepted is the part of tinyobjloader's number grammar where it
/// reads the whole token: [+-] (digits [. [digits]] | . digits) [(e|E) [+-] digits]. Finite
/// means the value rounds to a finite float.
NumberKind classify_number(std::string_view s) {
  const std::size_t n = s.size();
  std::size_t i = 0;
  if (i < n && (s[i] == '+' || s[i] == '-')) ++i;
  const std::size_t int_begin = i;
  while (i < n && is_digit(s[i])) ++i;
  const std::size_t int_end = i;
  std::size_t frac_begin = i;
  std::size_t frac_end = i;
  if (i < n && s[i] == '.') {
    frac_begin = ++i;
    while (i < n && is_digit(s[i])) ++i;
    frac_end = i;
  }
  if (int_begin == int_end && frac_begin == frac_end) {
    return is_non_finite_word(s) ? NumberKind::NonFinite : NumberKind::Malformed;
  }
  // The exponent saturates, so a thousand-digit exponent costs nothing.
  constexpr long long kExponentCap = 1000000000;
  long long exponent = 0;
  if (i < n && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    bool negative = false;
    if (i < n && (s[i] == '+' || s[i] == '-')) negative = s[i++] == '-';
    const std::size_t exponent_begin = i;
    while (i < n && is_digit(s[i])) {
      if (exponent < kExponentCap) exponent = exponent * 10 + (s[i] - '0');
      ++i;
    }
    if (i == exponent_begin) return NumberKind::Malformed;
    if (negative) exponent = -exponent;
  }
  if (i != n) return is_non_finite_word(s) ? NumberKind::NonFinite : NumberKind::Malformed;

  // The value lies in [10^(magnitude-1), 10^magnitude): decide far-out values without parsing.
  std::size_t first = int_begin;
  while (first < int_end && s[first] == '0') ++first;
  long long magnitude = 0;
  if (first < int_end) {
    magnitude = static_cast<long long>(int_end - first);
  } else {
    first = frac_begin;
    while (first < frac_end && s[first] == '0') ++first;
    if (first == frac_end) return NumberKind::Finite;  // zero
    magnitude = -static_cast<long long>(first - frac_begin);
  }
  magnitude += exponent;
  if (magnitude > 320) return NumberKind::NonFinite;
  if (magnitude < -340) return NumberKind::Finite;

  // from_chars is locale-independent but takes no '+'.
  const char* begin = s.data() + (s[0] == '+' ? 1 : 0);
  double value = 0.0;
  const auto [end, ec] = std::from_chars(begin, s.data() + n, value);
  if (ec == std::errc::result_out_of_range) {
    return magnitude > 0 ? NumberKind::NonFinite : NumberKind::Finite;
  }
  if (ec != std::errc() || end != s.data() + n) return NumberKind::Malformed;
  // Halfway between FLT_MAX and 2^128 and above rounds to infinity.
  return std::fabs(value) < 0x1.ffffffp+127 ? NumberKind::Finite : NumberKind::NonFinite;
}

/// An index: an optional sign and decimal digits, as atoi reads them. The magnitude saturates at
/// 2^40, so a huge index reads as out of range instead of wrapping around.
bool parse_index(std::string_view s, long long& value) {
  constexpr long long kCap = 1ll << 40;
  std::size_t i = 0;
  bool negative = false;
  if (i < s.size() && (s[i] == '+' || s[i] == '-')) negative = s[i++] == '-';
  if (i == s.size()) return false;
  long long magnitude = 0;
  for (; i < s.size(); ++i) {
    if (!is_digit(s[i])) return false;
    if (magnitude < kCap) magnitude = magnitude * 10 + (s[i] - '0');
  }
  value = negative ? -magnitude : magnitude;
  return true;
}

/// What the check learnt about the text.
struct CheckedText {
  std::string statements;                 // the v and f statements that passed, one per line
  std::vector<std::uint32_t> face_sizes;  // vertices of each face, in file order
  std::size_t vertex_count = 0;
  std::size_t corner_count = 0;  // sum of face_sizes
};

/// Counts the v statements, so that positive indices may refer forward.
std::size_t count_vertices(std::string_view text, const std::string& name) {
  LineReader lines(text);
  std::string_view line;
  std::string_view body;
  std::size_t count = 0;
  while (lines.next(line)) {
    if (classify(line, body) == Statement::Vertex && ++count > kMaxVertices) {
      fail(name, lines.number(), "more than " + std::to_string(kMaxVertices) + " vertices");
    }
  }
  return count;
}

/// The 1-based line of the v statement that defines vertex `index` (0-based).
std::size_t line_of_vertex(std::string_view text, std::size_t index) {
  LineReader lines(text);
  std::string_view line;
  std::string_view body;
  std::size_t count = 0;
  while (lines.next(line)) {
    if (classify(line, body) == Statement::Vertex && count++ == index) return lines.number();
  }
  return lines.number();
}

void check_vertex(std::string_view body, const std::string& name, std::size_t line) {
  Tokens tokens(body);
  std::string_view token;
  tokens.next(token);  // "v"
  std::size_t count = 0;
  while (tokens.next(token)) {
    const NumberKind kind = classify_number(token);
    if (kind == NumberKind::Malformed) {
      fail(name, line, "malformed number " + quote(token) + " in a vertex");
    }
    // Past x, y, z come w or a colour, which are ignored but must be numbers.
    if (kind == NumberKind::NonFinite && count < 3) {
      fail(name, line, "non-finite coordinate " + quote(token));
    }
    ++count;
  }
  if (count < 3) {
    fail(name, line, "a vertex needs 3 coordinates, this one has " + std::to_string(count));
  }
}

/// Checks one "v", "v/vt", "v//vn" or "v/vt/vn" of a face.
void check_face_vertex(std::string_view token, std::size_t vertices_so_far,
                       std::size_t vertex_count, const std::string& name, std::size_t line) {
  std::string_view parts[3];
  int part_count = 0;
  std::size_t begin = 0;
  for (;;) {
    const std::size_t slash = token.find('/', begin);
    if (part_count == 3) fail(name, line, "malformed face vertex " + quote(token));
    parts[part_count++] =
        token.substr(begin, slash == std::string_view::npos ? slash : slash - begin);
    if (slash == std::string_view::npos) break;
    begin = slash + 1;
  }
  // tinyobjloader rejects an empty texture coordinate unless a normal follows ("1//3").
  const bool shape_ok = part_count == 1 || (part_count == 2 && !parts[1].empty()) ||
                        (part_count == 3 && !parts[2].empty());
  long long index = 0;
  if (!shape_ok || !parse_index(parts[0], index)) {
    fail(name, line, "malformed face vertex " + quote(token));
  }
  if (index == 0) fail(name, line, "vertex index 0 is invalid (OBJ indices start at 1)");
  if (index > 0 && static_cast<unsigned long long>(index) > vertex_count) {
    fail(name, line,
         "vertex index " + std::to_string(index) + " is out of range (the file has " +
             std::to_string(vertex_count) + " vertices)");
  }
  if (index < 0 && static_cast<unsigned long long>(-index) > vertices_so_far) {
    fail(name, line,
         "relative vertex index " + std::to_string(index) + " reaches before the first vertex (" +
             std::to_string(vertices_so_far) + " vertices so far)");
  }
  // Texture coordinates and normals are ignored, but tinyobjloader still reads them with atoi.
  constexpr const char* kWhat[3] = {"", "texture coordinate", "normal"};
  for (int k = 1; k < part_count; ++k) {
    if (parts[k].empty()) continue;
    long long other = 0;
    if (!parse_index(parts[k], other)) fail(name, line, "malformed face vertex " + quote(token));
    if (other == 0) fail(name, line, std::string(kWhat[k]) + " index 0 is invalid");
    if (other > INT_MAX || other < -static_cast<long long>(INT_MAX)) {
      fail(name, line,
           std::string(kWhat[k]) + " index " + std::to_string(other) + " is out of range");
    }
  }
}

CheckedText check_text(std::string_view text, const std::string& name) {
  CheckedText checked;
  const std::size_t vertex_count = count_vertices(text, name);
  std::size_t triangle_count = 0;
  LineReader lines(text);
  std::string_view line;
  std::string_view body;
  while (lines.next(line)) {
    const Statement statement = classify(line, body);
    if (statement == Statement::Other) continue;
    if (statement == Statement::Vertex) {
      check_vertex(body, name, lines.number());
      ++checked.vertex_count;
    } else {
      Tokens tokens(body);
      std::string_view token;
      tokens.next(token);  // "f"
      std::size_t size = 0;
      while (tokens.next(token)) {
        check_face_vertex(token, checked.vertex_count, vertex_count, name, lines.number());
        ++size;
      }
      if (size < 3) {
        fail(name, lines.number(),
             "a face needs at least 3 vertices, this one has " + std::to_string(size));
      }
      triangle_count += size - 2;
      if (triangle_count > kMaxTriangles || size > UINT32_MAX) {
        fail(name, lines.number(), "more than " + std::to_string(kMaxTriangles) + " triangles");
      }
      checked.face_sizes.push_back(static_cast<std::uint32_t>(size));
      checked.corner_count += size;
    }
    checked.statements.append(body);
    checked.statements.push_back('\n');
  }
  return checked;
}

[[noreturn]] void disagree(const std::string& name, const std::string& what) {
  throw file_error(name + ": tinyobjloader disagrees with clbvh's check on " + what +
              " (a bug in clbvh)");
}

}  // namespace

Mesh parse_obj(std::string_view text, const std::string& name) {
  const CheckedText checked = check_text(text, name);
  Mesh mesh;
  if (checked.statements.empty()) return mesh;

  tinyobj::ObjReaderConfig config;
  config.triangulate = false;  // fanned below: tinyobjloader's own triangulation is no fan
  config.vertex_color = false;
  tinyobj::ObjReader reader;
  if (!reader.ParseFromString(checked.statements, std::string(), config)) {
    throw file_error(name + ": tinyobjloader: " + reader.Error());
  }

  const std::vector<tinyobj::real_t>& coords = reader.GetAttrib().vertices;
  if (coords.size() != 3 * checked.vertex_count) disagree(name, "the vertex count");
  mesh.vertices.resize(checked.vertex_count);
  for (std::size_t i = 0; i < checked.vertex_count; ++i) {
    const glm::vec3 p(coords[3 * i], coords[3 * i + 1], coords[3 * i + 2]);
    // The check above parses numbers itself; tinyobjloader's parser can still overflow on
    // extreme spellings such as "0e500" or a few hundred digits.
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      fail(name, line_of_vertex(text, i),
           "tinyobjloader reads this vertex as " + detail::format_vec3(p) + ", not finite");
    }
    mesh.vertices[i] = p;
  }

  // tinyobjloader keeps face sizes in unsigned char; the sizes counted above are used instead.
  std::vector<int> corners;
  for (const tinyobj::shape_t& shape : reader.GetShapes()) {
    for (const tinyobj::index_t& index : shape.mesh.indices) corners.push_back(index.vertex_index);
  }
  if (corners.size() != checked.corner_count) disagree(name, "the number of face vertices");
  for (const int index : corners) {
    if (index < 0 || static_cast<std::size_t>(index) >= checked.vertex_count) {
      disagree(name, "a vertex index");
    }
  }
  mesh.triangles.reserve(checked.corner_count - 2 * checked.face_sizes.size());
  std::size_t first = 0;
  for (const std::uint32_t size : checked.face_sizes) {
    // Fan (v0, vk, vk+1), k = 1 .. size-2.
    const auto v0 = static_cast<std::uint32_t>(corners[first]);
    for (std::size_t k = 1; k + 1 < size; ++k) {
      mesh.triangles.emplace_back(v0, static_cast<std::uint32_t>(corners[first + k]),
                                  static_cast<std::uint32_t>(corners[first + k + 1]));
    }
    first += size;
  }
  return mesh;
}

Mesh load_obj(const std::string& path) {
  // zlib reads gzip-compressed files (bear_fur.obj.gz) and passes any other file through as
  // it is, so one path reads both; it says why a read failed through gzerror.
  errno = 0;
  const std::unique_ptr<gzFile_s, int (*)(gzFile)> file(gzopen(path.c_str(), "rb"), &gzclose);
  if (!file) {
    const int error = errno;
    throw file_error("cannot open '" + path +
                "': " + (error != 0 ? std::generic_category().message(error) : "out of memory"));
  }
  const auto fail_read = [&](const char* what) {
    int code = Z_OK;
    const char* message = gzerror(file.get(), &code);
    const int error = errno;
    std::string reason = what;
    if (code == Z_ERRNO) {
      reason = std::generic_category().message(error);
    } else {
      reason.append(" (").append(message).append(")");
    }
    throw file_error("cannot read '" + path + "': " + reason);
  };
  std::string text;
  char buffer[1 << 16];
  for (;;) {
    const int count = gzread(file.get(), buffer, sizeof buffer);
    if (count < 0) fail_read("corrupt gzip data");
    if (count == 0) break;
    text.append(buffer, static_cast<std::size_t>(count));
  }
  // A gzip stream cut short reads as its end; zlib then reports Z_BUF_ERROR.
  int code = Z_OK;
  gzerror(file.get(), &code);
  if (code != Z_OK) fail_read("gzip data cut short");
  return parse_obj(text, path);
}

}  // namespace clbvh
