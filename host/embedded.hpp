// The kernel sources of kernels/, embedded into the library at build time.
#pragma once

#include <span>
#include <string_view>

namespace clbvh::detail {

/// One file of kernels/: its name ("build/morton.cl", "types.h") and its text.
struct EmbeddedFile {
  std::string_view name;
  std::string_view source;
};

/// Every embedded file, headers first, sorted by name.
std::span<const EmbeddedFile> embedded_files();

}  // namespace clbvh::detail
