// Builder::Implicit (Chitalu, Dubach, Komura 2020, "Binary Ostensibly-Implicit Trees"): the
// host side of kernels/build/oibvh.cl (lib/implicit.cpp). Its traversal plans are in lib/trace.cpp.
#pragma once

#include <cstddef>
#include <cstdint>

#include "clbvh/clbvh.hpp"
#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/build.hpp"

namespace clbvh::detail {

struct Workspace;

/// The most primitives an implicit tree takes (32-bit implicit indices: L <= 31).
inline constexpr std::uint32_t kMaxImplicitPrims = 0x7FFFFFFFu;

/// Throws Error unless `leaf_size` is 0 (auto) or a power of two up to 2^CLBVH_OIBVH_MAX_SHIFT,
/// and unless the mesh's n fits an implicit tree. `call` names the caller in the message.
void check_implicit_options(unsigned leaf_size, std::size_t prim_count, const char* call);

/// The scratch of the implicit builder: the exact boxes when they are to be quantised, the
/// levels' SAH costs (ping-pong between launches), and the quantisation's status and SAH terms.
struct ImplicitScratch {
  Buffer exact_boxes;      // float[6] per node: "implicit exact boxes"
  Buffer costs[2];         // OibvhCosts per work-item of a level: "implicit costs a", "b"
  Buffer quantize_status;  // uint: CLBVH_STATUS_OIBVH_* bits
  Buffer quantize_sah;     // float per work-item of oibvh_quantize, then the root's area
};

/// The implicit tree over bvh's sorted order (bvh.order after the Morton sort; n >= 1):
/// bvh.tree becomes an ImplicitTree with its boxes (quantised where options.quantize asks and
/// the grid allows), the sorted triangles (bvh.tris) and the figures in bvh.info and
/// stats.implicit. options.leaf_size 0 picks, of 1, 2, 4, 8 and 16, the leaf size with the
/// lowest SAH cost (one build at leaf size 1 gives all five costs; the chosen tree is a prefix
/// of its memory). Blocks until done; returns the device time (ms) of the build.
double build_implicit(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh,
                      const BuildOptions::Implicit& options);

/// Refit of an implicit tree: every box again over the new vertices (ws.mesh), the same leaf
/// size and order. Blocks until done; fills bvh.info.
void refit_implicit(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, ImplicitTree& tree);

}  // namespace clbvh::detail
