// Internals of trace() and occluded() (lib/trace.cpp): the traversal stage's scratch, and the
// sizes and choices of its launch plans, which tests check directly.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"

namespace clbvh::detail {

class BvhImpl;

/// The scratch of the traversal stage: the rays of a query, its results (hits of trace(),
/// flags of occluded()), the status word of the kernels with a stack, and the counters.
struct TraceScratch {
  Buffer rays;      // Ray per ray: "trace rays"
  Buffer hits;      // Hit per ray: "trace hits"
  Buffer occluded;  // uint8_t per ray: "trace occluded"
  Buffer status;    // uint: "trace status"
  Buffer counters;  // TraversalCounters per ray: "trace counters"
};

/// The work-group size of a traversal kernel: TraceOptions::local_size when set (an Error
/// naming `call` when the kernel allows less), else the tuned size for `key` or 64 (two warps,
/// one wavefront on GPUs; PoCL runs a group's items as one loop, so any size suits it), capped
/// by the kernel.
std::size_t traversal_local(ContextImpl& ctx, cl::Kernel& kernel, const TraceOptions& options,
                            std::string_view key, std::string_view call);

/// The STACK_SIZE of kernels/trace/stack.cl for a tree of `depth` internal levels: 64 below
/// 64 levels, else the depth rounded up to a multiple of 32 (a visit at level L holds at most
/// L - 1 entries and pushes one more). Each distinct value is a separate program build.
unsigned stack_size_for_depth(std::uint32_t depth);

/// The STACK_SIZE of the 4-wide visit (CLBVH_STACK_WIDE) for a tree of `depth` internal
/// levels: a visit descends two levels and pushes at most three slots, so at most
/// 3 ceil(depth / 2) entries are held; 64 up to that bound, else the bound rounded up to 32.
unsigned stack_size_wide(std::uint32_t depth);

/// The STACK_SIZE of kernels/trace/wide.cl for a wide tree of `depth` levels and `width`: a
/// visit pushes at most width - 1 entries and descends one level, so (width - 1) depth entries
/// suffice; 64 up to that bound, else the bound rounded up to 32.
unsigned stack_size_wide_tree(std::uint32_t depth, std::uint32_t width);

/// Whether the rays are coherent enough in the order given for ray packets (Packets::Auto in
/// clbvh.hpp): of up to 256 packets of kPacketRays consecutive rays taken at golden-ratio steps
/// through `rays` (an even stride could keep to one image column), at least half of those with
/// two or more valid rays have these rays' origins in a box of diagonal at most diagonal / 16
/// and their ends in one of at most diagonal / 4, the end of a ray its origin plus its unit
/// direction times min(tmax, diagonal). `diagonal` is the length of the tree's box diagonal.
/// True when no sampled packet has two valid rays.
bool coherent_rays(std::span<const Ray> rays, double diagonal);
constexpr std::size_t kPacketRays = 8;  // PACKET in kernels/trace/packet.cl

/// Whether a Stack query over a binary or wide tree traces in packets (TraceOptions::packets);
/// never over implicit trees.
bool use_packets(const ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                 const TraceOptions& options);

/// The traversal that `traversal` names on this context's device (Auto: Stack on CPUs).
Traversal resolve_traversal(const ContextImpl& ctx, Traversal traversal);

/// Uploads the rays of a query into `buffer`. A device without single-precision denormals
/// (CL_FP_DENORM; Mesa's Rusticl) flushes them inconsistently inside the kernels, so there
/// every component below 2^-126 in magnitude is uploaded as a zero of its sign, and the query
/// answers for the rays so read (as the oracle does for them: effective_rays).
void upload_rays(ContextImpl& ctx, Buffer& buffer, std::span<const Ray> rays);

/// The rays as a device with or without denormals reads them (above).
std::vector<Ray> effective_rays(std::span<const Ray> rays, bool denormals);

/// The Stack kernel's visit width for `options` (TraceOptions::stack_width; 0: 4 on CPU
/// devices, else 2). Throws Error naming `call` for a value other than 0, 2 or 4.
unsigned stack_width(const ContextImpl& ctx, const TraceOptions& options, std::string_view call);

}  // namespace clbvh::detail
