// Tuning files: see host/tuning.hpp for the format.
#include "host/tuning.hpp"

#include <cerrno>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "clbvh/clbvh.hpp"

namespace clbvh::detail {
namespace {

// Every failure of this file is about an input file.
Error file_error(const std::string& message) { return Error(message, ErrorKind::InputFile); }

std::string_view trim(std::string_view s) {
  const auto first = s.find_first_not_of(" \t\r");
  if (first == std::string_view::npos) return {};
  const auto last = s.find_last_not_of(" \t\r");
  return s.substr(first, last - first + 1);
}

std::string sanitize(std::string_view device) {
  std::string out;
  for (char c : device) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    out += ok ? c : '_';
  }
  return out.empty() ? std::string("device") : out;
}

}  // namespace

TuningTable parse_tuning(std::string_view text, const std::string& name, std::string_view device,
                         std::size_t max_work_group) {
  TuningTable table;
  bool have_device = false;
  std::size_t line_no = 0;
  while (!text.empty()) {
    ++line_no;
    const auto end = text.find('\n');
    std::string_view line = text.substr(0, end);
    text = end == std::string_view::npos ? std::string_view{} : text.substr(end + 1);
    if (const auto hash = line.find('#'); hash != std::string_view::npos)
      line = line.substr(0, hash);
    line = trim(line);
    if (line.empty()) continue;
    const std::string where = name + ":" + std::to_string(line_no) + ": ";
    const auto space = line.find_first_of(" \t");
    const std::string_view key = line.substr(0, space);
    const std::string_view rest =
        space == std::string_view::npos ? std::string_view{} : trim(line.substr(space));
    if (key == "device") {
      if (have_device) throw file_error(where + "a second device line");
      if (rest != device) {
        throw file_error(where + "tuned for device '" + std::string(rest) +
                         "', but this context runs on '" + std::string(device) +
                         "'; run `clbvh tune` again or remove the file");
      }
      table.device = std::string(rest);
      have_device = true;
      continue;
    }
    if (!have_device) throw file_error(where + "an entry before the device line");
    if (rest.empty()) throw file_error(where + "'" + std::string(key) + "' has no size");
    if (rest.find_first_of(" \t") != std::string_view::npos) {
      throw file_error(where + "extra words after the size of '" + std::string(key) + "'");
    }
    std::size_t size = 0;
    if (rest == "null") {
      size = kRuntimeLocal;
    } else {
      const auto [ptr, ec] = std::from_chars(rest.data(), rest.data() + rest.size(), size);
      if (ec != std::errc() || ptr != rest.data() + rest.size() || size == 0) {
        throw file_error(where + "size '" + std::string(rest) + "' of '" + std::string(key) +
                         "' is not a positive integer or null");
      }
      if (size > max_work_group) {
        throw file_error(where + "size " + std::to_string(size) + " of '" + std::string(key) +
                         "' exceeds the device's largest work-group (" +
                         std::to_string(max_work_group) + ")");
      }
    }
    // Not a work-group size: the BVH width that BuildOptions::width 0 takes (lib/build.hpp,
    // kWidthTuningKey).
    if (key == "bvh_width" && size != 2 && size != 4 && size != 8) {
      throw file_error(where + "'bvh_width' must be 2, 4 or 8, not '" + std::string(rest) + "'");
    }
    if (!table.sizes.emplace(std::string(key), size).second) {
      throw file_error(where + "'" + std::string(key) + "' is given twice");
    }
  }
  if (!have_device) throw file_error(name + ": no device line (not a clbvh tuning file?)");
  return table;
}

std::string format_tuning(const TuningTable& table, std::string_view comment) {
  std::ostringstream out;
  out << "# clbvh work-group sizes (host/tuning.hpp); written by `clbvh tune`\n";
  if (!comment.empty()) {
    std::istringstream lines{std::string(comment)};
    for (std::string l; std::getline(lines, l);) out << "# " << l << "\n";
  }
  out << "device " << table.device << "\n";
  for (const auto& [key, size] : table.sizes) {
    out << key << " ";
    if (size == kRuntimeLocal) {
      out << "null";
    } else {
      out << size;
    }
    out << "\n";
  }
  return out.str();
}

std::string default_tuning_path(std::string_view device) {
  if (const char* file = std::getenv("CLBVH_TUNING_FILE"); file && *file) return file;
  std::filesystem::path dir;
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg) {
    dir = std::filesystem::path(xdg) / "clbvh";
  } else if (const char* home = std::getenv("HOME"); home && *home) {
    dir = std::filesystem::path(home) / ".cache" / "clbvh";
  } else {
    return {};
  }
  return (dir / (sanitize(device) + ".tune")).string();
}

TuningTable load_tuning(const std::string& path, std::string_view device,
                        std::size_t max_work_group, bool* found) {
  *found = false;
  std::error_code ec;
  if (path.empty() || !std::filesystem::exists(path, ec)) return {};
  std::ifstream in(path, std::ios::binary);
  if (!in) throw file_error("cannot read the tuning file " + path + ": " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  *found = true;
  return parse_tuning(text.str(), path, device, max_work_group);
}

void save_tuning(const std::string& path, const std::string& text) {
  const std::filesystem::path p(path);
  std::error_code ec;
  if (p.has_parent_path()) std::filesystem::create_directories(p.parent_path(), ec);
  if (ec) throw file_error("cannot create " + p.parent_path().string() + ": " + ec.message());
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw file_error("cannot write " + tmp + ": " + std::strerror(errno));
    out << text;
    if (!out.flush()) throw file_error("cannot write " + tmp + ": " + std::strerror(errno));
  }
  std::filesystem::rename(tmp, p, ec);
  if (ec) throw file_error("cannot rename " + tmp + " to " + path + ": " + ec.message());
}

}  // namespace clbvh::detail
