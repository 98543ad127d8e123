// The per-device table of tuned work-group sizes that `clbvh tune` writes and every Context
// loads on start (ContextImpl::local_size consults it at the launch call sites).
//
// File format (text, one entry a line; `#` starts a comment; blank lines are ignored):
//   device <CL_DEVICE_NAME as the context reports it>     (exactly once, before the entries)
//   <key> <size>|null                                      (key: a kernel name, or a group
//                                                           such as radix_sort_pass)
// `null` lets the runtime choose (a NULL local size) where the call site allows it. One key is
// not a size: `bvh_width`, 2, 4 or 8, the width BuildOptions::width 0 builds. Keys this
// library does not use are kept and ignored, so files of other versions still load. Anything
// else (no device line, another device's name, a malformed or zero size, a size above the
// device's work-group limit, a key given twice, extra words) is a clbvh::Error naming the file
// and line: a bad table would silently change every launch, so it is not skipped.
#pragma once

#include <cstddef>
#include <limits>
#include <map>
#include <string>
#include <string_view>

namespace clbvh::detail {

/// A local size meaning NULL in clEnqueueNDRangeKernel: the runtime chooses the work-group.
inline constexpr std::size_t kRuntimeLocal = std::numeric_limits<std::size_t>::max();

struct TuningTable {
  std::string device;                                     // CL_DEVICE_NAME it was tuned on
  std::map<std::string, std::size_t, std::less<>> sizes;  // key -> size, or kRuntimeLocal
};

/// Parses the text of a tuning file; `name` stands for the file in messages. `device` is the
/// context's device name, `max_work_group` its CL_DEVICE_MAX_WORK_GROUP_SIZE.
TuningTable parse_tuning(std::string_view text, const std::string& name, std::string_view device,
                         std::size_t max_work_group);

/// The text of a tuning file for `table` (parse_tuning reads it back to the same table).
std::string format_tuning(const TuningTable& table, std::string_view comment = {});

/// The default location of the tuning file of `device`: $CLBVH_TUNING_FILE if set, else
/// $XDG_CACHE_HOME/clbvh/<device>.tune, else $HOME/.cache/clbvh/<device>.tune (the device
/// name with every character outside [A-Za-z0-9._-] replaced by '_'). Empty when none of
/// these variables is set.
std::string default_tuning_path(std::string_view device);

/// Reads and parses the file at `path`; a missing file gives an empty table (defaults) and
/// *found = false. An unreadable or malformed file throws Error naming it.
TuningTable load_tuning(const std::string& path, std::string_view device,
                        std::size_t max_work_group, bool* found);

/// Writes `text` to `path` (creating its folder), through a temporary file and a rename.
void save_tuning(const std::string& path, const std::string& text);

}  // namespace clbvh::detail
