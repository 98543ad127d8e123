// Builder::Implicit (Chitalu, Dubach, Komura 2020, "Binary Ostensibly-Implicit Trees"): the
// host side of kernels/build/oibvh.cl and of the implicit-tree traversal kernels in
// trace/implicit_stack.cl and trace/implicit_stackless.cl.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include "clbvh/clbvh.hpp"
#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/build.hpp"

namespace clbvh::detail {

/// The most primitives an implicit tree takes (32-bit implicit indices: L <= 31).
inline constexpr std::uint32_t kMaxImplicitPrims = 0x7FFFFFFFu;

/// Throws Error unless `leaf_size` is 0 (auto) or a power of two up to 2^CLBVH_OIBVH_MAX_SHIFT,
/// and unless the mesh's n fits an implicit tree. `call` names the caller in the message.
void check_implicit_options(unsigned leaf_size, std::size_t prim_count, const char* call);

/// The implicit tree over bvh's sorted order (bvh.order after the Morton sort; n >= 1): the
/// boxes (bvh.boxes), sorted triangles (bvh.tris) and the figures in bvh.info and
/// stats.implicit.leaf_size. leaf_size 0 picks, of 1, 2, 4, 8 and 16, the leaf size with the
/// lowest SAH cost (one build at leaf size 1 gives all five costs; the chosen tree is a prefix
/// of its memory). Blocks until done; returns the device time (ms) of the build.
double build_implicit(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, unsigned leaf_size);

/// Refit of an implicit tree: every box again over the new vertices (s.mesh), the same leaf
/// size and order. Blocks until done; fills bvh.info.
void refit_implicit(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s);

/// Traversal of an implicit tree (bvh.implicit, non-empty; `rays` non-empty): the stack or the
/// stackless kernel per options.traversal, closest hits (Hit, `any` false) or occluded flags
/// (uint8_t, `any` true) into `out`, and options.counters filled when set.
void run_implicit_traversal(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                            const TraceOptions& options, bool any, const char* call, void* out,
                            std::size_t out_bytes);

}  // namespace clbvh::detail
