// One OpenCL context for the whole test binary, so kernels compile once per process.
#pragma once

#include "clbvh/clbvh.hpp"

namespace clbvh::test {

/// The process-wide Context (device chosen as a user's would be, CLBVH_DEVICE honoured).
/// Prints the chosen device to stderr on first use.
Context& test_context();

}  // namespace clbvh::test
