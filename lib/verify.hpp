// The oracle-agreement set that `clbvh verify` runs on a user's device and the portability
// tests assert (tests/portability_test.cpp): every builder x traversal x packet mode on small
// adversarial scenes against the brute-force oracle (lib/oracle.hpp), and the radix sort and
// Morton codes against their serial references.
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::detail {

/// Sizes of the set: Small (about 4,000 rays over 10 scenes, sorts up to 20,011 keys) for
/// real implementations; Tiny (about a tenth) for simulators such as Oclgrind.
enum class VerifyScale { Small, Tiny };
/// Which traversal kernels trace the builds: Every (every traversal, packet mode, stack width
/// and tree width: the full set) or Auto (each build traced by the device's Auto traversal
/// only, and of the wide trees Apetrei's 4-wide: every build kernel still runs, few traversal
/// kernels do). Auto is for implementations where creating a kernel is what costs, such as
/// Mesa's llvmpipe from a cold shader cache (tens of seconds per traversal kernel).
enum class VerifyKernels { Every, Auto };

/// One line of the report: one builder with one traversal over every scene, or one sort
/// variant, or the Morton codes.
struct VerifyResult {
  std::string group;        // "trace", "sort" or "morton"
  std::string name;         // e.g. "HLBVH, leaves of 1 / stack, packets"
  std::size_t checked = 0;  // rays (closest and any hit) or keys compared
  std::size_t wrong = 0;    // of them, answers that differ from the reference
  std::string first_wrong;  // the scene and case of the first difference, if any
  std::string error;        // the message of a clbvh::Error thrown on the way, if any
  bool passed() const { return error.empty() && wrong == 0 && checked > 0; }
};

/// Runs the set on `context`'s device and returns one VerifyResult per line; `each` (if set)
/// sees every line as soon as it is done. A clbvh::Error inside a line is caught and reported
/// in it; other exceptions propagate. Cost: Small takes a few seconds on PoCL, about a minute
/// on Mesa llvmpipe.
std::vector<VerifyResult> verify(Context& context, VerifyScale scale,
                                 const std::function<void(const VerifyResult&)>& each = {},
                                 VerifyKernels kernels = VerifyKernels::Every);

}  // namespace clbvh::detail
