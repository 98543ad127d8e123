// Internals of trace() and occluded() that tests check directly.
#pragma once

#include <cstdint>

namespace clbvh::detail {

/// The STACK_SIZE of kernels/traverse_stack.cl for a tree of `depth` internal levels: 64 below
/// 64 levels, else the depth rounded up to a multiple of 32 (a visit at level L holds at most
/// L - 1 entries and pushes one more). Each distinct value is a separate program build.
unsigned stack_size_for_depth(std::uint32_t depth);

}  // namespace clbvh::detail
