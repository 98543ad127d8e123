// Builder::Apetrei (Apetrei 2014, "Fast and Simple Agglomerative LBVH Construction"): the host
// side of kernels/build/apetrei.cl. The leaves (the triangles gathered into sorted order) and the
// hierarchy (apetrei_build, bottom-up over the sorted codes, collapsing small subtrees into
// leaves) with its scratch (HierarchyScratch: flags, mailboxes, build info); HLBVH reuses
// run_apetrei for its cluster subtrees. One launch each, no host round trip until the caller
// reads the build info.
#include <algorithm>
#include <initializer_list>
#include <utility>

#include "lib/build.hpp"
#include "lib/workspace.hpp"

namespace clbvh::detail {

std::size_t lower_local(ContextImpl& ctx, BvhImpl& bvh, cl::Kernel& kernel, std::size_t local,
                        std::size_t max) {
  const std::size_t fitted = std::min({local, max, ctx.launch_limit(kernel).max_local});
  if (fitted < local) {
    std::size_t& lowest = bvh.stats.local_size_lowered;
    lowest = lowest == 0 ? fitted : std::min(lowest, fitted);
  }
  return fitted;
}

std::size_t default_build_local(const ContextImpl& ctx) { return ctx.cpu_shape() ? 64 : 128; }

namespace {

// Makes `buffer` hold `bytes` with CLBVH_INVALID in every word when a build kernel starts: the
// kernels restore the words they change, so the buffer is filled only when (re)allocated.
void ensure_invalid(ContextImpl& ctx, Buffer& buffer, std::size_t bytes, std::string_view what) {
  const std::size_t before = buffer.capacity;
  ctx.ensure(buffer, bytes, what);
  if (buffer.capacity != before) {
    ctx.fill(buffer, CLBVH_INVALID, buffer.capacity / sizeof(cl_uint) * sizeof(cl_uint), what);
  }
}

}  // namespace

void ensure_flags(ContextImpl& ctx, Buffer& flags, std::size_t count) {
  ensure_invalid(ctx, flags, count * sizeof(cl_uint), "build flags");
}

void ensure_mail(ContextImpl& ctx, Buffer& mail, std::size_t count) {
  ensure_invalid(ctx, mail, 2 * count * CLBVH_MAIL_WORDS * sizeof(cl_uint), "build mailboxes");
}

void ensure_hierarchy(ContextImpl& ctx, HierarchyScratch& s, std::size_t count) {
  ensure_flags(ctx, s.flags, count);
  ensure_mail(ctx, s.mail, count);
  ctx.ensure(s.info, sizeof(BuildInfo), "build info");
}

std::uint32_t apetrei_chunk(ContextImpl& ctx, cl::Kernel& kernel) {
  // GPUs want a work-item per leaf (and kernels/build/apetrei.cl gives them a stack of one).
  if (!ctx.cpu_shape()) return 1;
  return static_cast<std::uint32_t>(std::min<std::size_t>(
      ctx.local_size(kernel, "apetrei_chunk", kApetreiChunk), CLBVH_APETREI_MAX_CHUNK));
}

void run_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, BinaryTree& tree, bool refit,
                 const ApetreiClusters& clusters) {
  const std::uint32_t n = bvh.prim_count;
  const bool wide = bvh.stats.morton_bits == 63;
  HierarchyScratch& s = ws.hierarchy;
  ensure_hierarchy(ctx, s, n);
  if (!refit) {
    ctx.ensure(tree.nodes, (n - 1) * sizeof(BvhNode), "BVH nodes");
  } else if (clusters.count <= 1) {
    ctx.write(s.info, &bvh.info, sizeof(BuildInfo), "build info");
  }
  // Without clusters the cluster arguments are unused; any buffer stands in for them.
  const Buffer& first = clusters.count > 1 ? *clusters.first : s.info;
  const Buffer& records = clusters.count > 1 ? *clusters.records : s.info;
  cl::Kernel& kernel = ctx.kernel("build/apetrei.cl", "apetrei_build");
  // The sorted triangles first (a refit's moved vertices too); 0: the tuned or default size.
  gather_triangles(ctx, ws.mesh, bvh.order, bvh.tris, bvh.local_size);
  const std::uint32_t chunk = apetrei_chunk(ctx, kernel);
  const ApetreiParams params{
      wide ? 1u : 0u, n,     bvh.max_leaf_size, refit ? 1u : 0u, clusters.shift,
      clusters.count, chunk, bvh.leaf_lanes};
  ContextImpl::set_args(kernel, params, tree.keys, bvh.tris, tree.nodes, s.flags, s.mail, s.info,
                        ws.bounds.bounds, first, records);
  const std::size_t fallback = ctx.cpu_shape() ? kApetreiCpuLocal : default_build_local(ctx);
  std::size_t local = ctx.local_size(kernel, "apetrei_build", fallback, true);
  // PoCL keeps each work-item's private stack (CLBVH_APETREI_MAX_CHUNK nodes of 64 bytes) on
  // its thread stack once per work-item of a group: 4096 x 8 KB overflows it (a crash), the
  // cap's 2 MB does not (on a stack of 8 MiB; launch_limit knows the stack). A NULL local size
  // (kRuntimeLocal) would let PoCL pick up to 4096.
  const std::size_t cap = ctx.type() != DeviceType::Gpu ? kApetreiMaxLocal : SIZE_MAX;
  if (bvh.local_size != 0) {
    local = lower_local(ctx, bvh, kernel, bvh.local_size, cap);
  } else if (local != kRuntimeLocal || cap != SIZE_MAX) {
    local = ctx.fit_local(kernel, std::min(local, cap));
  }
  ctx.launch(kernel, (std::size_t{n} + chunk - 1) / chunk, local);
}

double build_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Buffer keys) {
  RadixTree& tree = bvh.tree.emplace<RadixTree>();
  tree.keys = std::move(keys);
  const ContextImpl::Mark t0 = ctx.marker();
  run_apetrei(ctx, ws, bvh, tree, false);
  const ContextImpl::Mark t1 = ctx.marker();
  ctx.read(ws.hierarchy.info, &bvh.info, sizeof(BuildInfo), "build info");  // blocking: done
  return ContextImpl::elapsed_ms(t0, t1);
}

void refit_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, RadixTree& tree) {
  run_apetrei(ctx, ws, bvh, tree, true);
  ctx.read(ws.hierarchy.info, &bvh.info, sizeof(BuildInfo), "build info");
}

}  // namespace clbvh::detail
