// One OpenCL context for the whole test binary, so kernels compile once per process.
#pragma once

#include <functional>
#include <string>

#include "clbvh/clbvh.hpp"

namespace clbvh::test {

/// The process-wide Context (device chosen as a user's would be, CLBVH_DEVICE honoured).
/// Prints the chosen device to stderr on first use.
Context& test_context();

/// `options` with BuildOptions::width 2: the binary tree. Tests of binary-tree internals (the
/// builders' topology, the Stackless hash, the binary stack and packet kernels) ask for it,
/// since the default width (Auto) is wide with the cpu kernel shape.
inline BuildOptions binary(BuildOptions options = {}) {
  options.width = 2;
  return options;
}

/// The message of the clbvh::Error that `f` throws, or "(no clbvh::Error)".
std::string message_of(const std::function<void()>& f);

}  // namespace clbvh::test
