// The traversal entry points behind trace() and occluded(), with the kernel formulation as a
// parameter so tests and benchmarks can run either on any device.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::detail {

/// Which formulation of kernels/traverse_stack.cl runs. Auto: Lockstep on CPU devices (PoCL
/// runs a group's work-items one after another, and lockstep lets it interleave them), Plain
/// elsewhere.
enum class StackKernel { Auto, Plain, Lockstep };

/// trace() with the formulation chosen by `kernel`.
std::vector<Hit> trace_with(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                            const TraceOptions& options, StackKernel kernel);

/// occluded() with the formulation chosen by `kernel`.
std::vector<std::uint8_t> occluded_with(Context& context, const Bvh& bvh,
                                        std::span<const Ray> rays, const TraceOptions& options,
                                        StackKernel kernel);

/// The STACK_SIZE a tree of `depth` internal levels needs: 64 below 64 levels, else the depth
/// rounded up to a multiple of 32 (a visit at level L holds at most L - 1 entries and pushes
/// one more).
unsigned stack_size_for_depth(std::uint32_t depth);

}  // namespace clbvh::detail
