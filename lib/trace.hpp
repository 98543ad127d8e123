// Internals of trace() and occluded() that tests check directly.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"

namespace clbvh::detail {

/// The work-group size of a traversal kernel: TraceOptions::local_size when set (an Error
/// naming `call` when the kernel allows less), else the tuned size for `key` or 64 (two warps,
/// one wavefront; PoCL does not care much, research/pocl.md section 5), capped by the kernel.
std::size_t traversal_local(ContextImpl& ctx, cl::Kernel& kernel, const TraceOptions& options,
                            std::string_view key, std::string_view call);

/// The STACK_SIZE of kernels/traverse_stack.cl for a tree of `depth` internal levels: 64 below
/// 64 levels, else the depth rounded up to a multiple of 32 (a visit at level L holds at most
/// L - 1 entries and pushes one more). Each distinct value is a separate program build.
unsigned stack_size_for_depth(std::uint32_t depth);

}  // namespace clbvh::detail
