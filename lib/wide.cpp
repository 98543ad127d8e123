// BuildOptions::width 4 and 8: the host side of kernels/build/wide.cl. The collapse of the
// binary tree into wide nodes, top-down one level at a time (open the level's nodes, scan their
// internal-child counts, number the next level's nodes), with one read of each level's node
// count; the refit bottom-up over the same levels; the tree's figures from the per-node SAH
// terms, summed on the host in node order.
#include "lib/wide.hpp"

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "host/radix_sort.hpp"
#include "host/stages.hpp"
#include "lib/build.hpp"
#include "lib/workspace.hpp"

namespace clbvh::detail {
namespace {

const char* const kFile = "build/wide.cl";

// 32-bit words per child slot of a wide node: six box coordinates and the child word.
constexpr std::size_t kSlotWords = 7;
// Bytes of a full node of width W and of a compressed (8-wide) node.
std::size_t full_node_bytes(std::uint32_t width) { return kSlotWords * width * sizeof(cl_uint); }
constexpr std::size_t kCompressedNodeBytes = CLBVH_WIDE_COMPRESSED_WORDS * sizeof(cl_uint);

// The work-group size of a kernel of this stage: BuildOptions::local_size, checked against
// the kernel as asked (a small level launches only a narrower group), else the tuned size or
// the build default. Launches take min(local, items).
std::size_t stage_local(ContextImpl& ctx, const BvhImpl& bvh, cl::Kernel& kernel, const char* key) {
  if (bvh.local_size != 0) {
    ctx.check_local(kernel, bvh.local_size);
    return bvh.local_size;
  }
  return ctx.local_size(kernel, key, default_build_local(ctx), false);
}

void launch_level(ContextImpl& ctx, cl::Kernel& kernel, std::uint32_t items, std::size_t local) {
  ctx.launch(kernel, items, std::min<std::size_t>(local, items));
}

// The work-group size of scan_uints, which launches three kernels with one size.
std::size_t scan_local(ContextImpl& ctx, const BvhImpl& bvh) {
  cl::Kernel* kernels[3] = {&ctx.kernel("build/scan.cl", "radix_sort_scan"),
                            &ctx.kernel("build/scan.cl", "radix_sort_scan_reduce"),
                            &ctx.kernel("build/scan.cl", "radix_sort_scan_apply")};
  if (bvh.local_size != 0) {
    for (cl::Kernel* k : kernels) ctx.check_local(*k, bvh.local_size);
    return bvh.local_size;
  }
  std::size_t local = ctx.local_size(*kernels[0], "radix_sort_scan", default_build_local(ctx));
  for (cl::Kernel* k : kernels) local = ctx.fit_local(*k, local);
  return local;
}

// The most wide nodes a collapse of a binary tree of `inner` internal nodes (inner + 1
// leaves) makes at width W. A node of s slots opened s - 1 binary internal nodes, each opened
// once: the sum of s - 1 is inner. A node of fewer than W slots has only leaves, at least two,
// so there are at most (inner + 1) / 2 of them, P; the full ones number at most
// (inner - P) / (W - 1). Hence at most inner / (W - 1) + P (W - 2) / (W - 1) nodes in all.
std::size_t most_wide_nodes(std::uint32_t inner, std::uint32_t width) {
  const std::size_t i = inner;
  const std::size_t bound = (2 * i + (i + 1) * (width - 2)) / (2 * (width - 1)) + 1;
  return std::max<std::size_t>(1, std::min(i, bound));
}

// bvh.info of the wide tree from the per-node SAH terms and the root record the kernels left
// in the scratch (blocking): the terms summed in node order in double, so the cost is the same
// every run; divided by the root's area (a flat root: the leaf count, as the binary builders).
// A compressed tree's terms are those of its decoded boxes (wide_compress); the root box is
// the exact one either way.
void finish_info(ContextImpl& ctx, WideScratch& s, BvhImpl& bvh, const WideTree& tree,
                 std::uint32_t leaves) {
  const std::uint32_t nodes = tree.level_first.back();
  float root[7];
  ctx.read(s.root, root, sizeof root, "wide root box");
  const std::vector<float> terms =
      ctx.download<float>(tree.compressed ? s.compressed_costs : s.costs, nodes, "wide SAH terms");
  double sum = 0.0;
  for (const float t : terms) sum += t;
  BuildInfo& info = bvh.info;
  info = BuildInfo{};
  info.root = 0;
  info.root_count = 0;
  info.depth = static_cast<std::uint32_t>(tree.level_first.size() - 1);
  info.inner_nodes = nodes;
  info.leaves = leaves;
  for (int k = 0; k < 3; ++k) {
    info.root_lo[k] = root[1 + k];
    info.root_hi[k] = root[4 + k];
  }
  info.sah_cost = root[0] > 0.0f ? static_cast<float>(sum / root[0]) : static_cast<float>(leaves);
}

// tree.nodes from the full nodes in s.nodes (exact boxes, `nodes` of them): compressed by
// wide_compress where `compress` asks and every node encodes, else the full nodes copied.
// Sets tree.compressed; tree.nodes ends at the exact size either way (the full nodes are
// scratch). A tree whose nodes stop encoding (a refit far out) stays full from then on.
void store_nodes(ContextImpl& ctx, WideScratch& s, const BoundsScratch& bounds, const BvhImpl& bvh,
                 WideTree& tree, bool compress) {
  const std::uint32_t nodes = tree.level_first.back();
  if (compress) {
    if (tree.nodes.capacity != std::max<std::size_t>(nodes * kCompressedNodeBytes, 16)) {
      ctx.pool()->give(tree.nodes);
    }
    ctx.ensure(tree.nodes, nodes * kCompressedNodeBytes, "compressed wide nodes");
    ctx.ensure(s.compressed_costs, nodes * sizeof(float), "compressed wide SAH terms");
    ctx.fill(s.status, 0u, sizeof(cl_uint), "wide compression status");
    cl::Kernel& kernel = ctx.kernel(kFile, "wide_compress");
    const WideLevel all{tree.width, 0, nodes, 0};
    ContextImpl::set_args(kernel, all, s.nodes, bounds.bounds, tree.nodes, s.compressed_costs,
                          s.status);
    launch_level(ctx, kernel, nodes, stage_local(ctx, bvh, kernel, "wide_compress"));
    cl_uint status = 0;
    ctx.read(s.status, &status, sizeof status, "wide compression status");
    tree.compressed = (status & CLBVH_WIDE_STATUS_UNCOMPRESSED) == 0;
    if (tree.compressed) return;
  }
  tree.compressed = false;
  const std::size_t bytes = nodes * full_node_bytes(tree.width);
  if (tree.nodes.capacity != std::max<std::size_t>(bytes, 16)) ctx.pool()->give(tree.nodes);
  ctx.ensure(tree.nodes, bytes, "wide nodes");
  check(ctx.queue().enqueueCopyBuffer(s.nodes.mem, tree.nodes.mem, 0, 0, bytes),
        "clEnqueueCopyBuffer", "copying the wide nodes");
}

}  // namespace

double build_wide(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, std::uint32_t width,
                  bool compress) {
  const BinaryTree* bin = bvh.binary();
  const std::uint32_t n = bvh.prim_count;
  if (bin == nullptr || (width != 4 && width != 8) || bvh.max_leaf_size > width ||
      n > CLBVH_WIDE_MAX_PRIMS || n == 0 || (compress && width != CLBVH_WIDE_MAX)) {
    throw Error("build: the wide collapse of width " + std::to_string(width) +
                (compress ? ", compressed," : "") +
                " needs a binary tree of leaves of at most that many of at most " +
                std::to_string(CLBVH_WIDE_MAX_PRIMS) + " triangles" +
                (compress ? " and width 8" : "") + " (an internal error)");
  }
  WideScratch& s = ws.wide;
  WideTree tree;
  tree.width = width;
  const std::size_t node_bytes = full_node_bytes(width);
  const std::size_t tri_floats = 9 * std::size_t{n};
  ctx.ensure(tree.leaf_tris, (tri_floats + CLBVH_WIDE_LEAF_PAD) * sizeof(float),
             "wide leaf triangles");
  const float zero = 0.0f;
  ctx.fill(tree.leaf_tris, &zero, sizeof zero, tri_floats * sizeof(float),
           CLBVH_WIDE_LEAF_PAD * sizeof(float), "wide leaf padding");
  ctx.ensure(s.root, 7 * sizeof(float), "wide root box");
  ctx.ensure(s.total, sizeof(cl_uint), "wide level size");
  ctx.ensure(s.status, sizeof(cl_uint), "wide collapse status");
  ctx.fill(s.status, 0u, sizeof(cl_uint), "wide collapse status");
  ctx.ensure(s.pending, sizeof(cl_uint), "wide pending nodes");  // unused by the root level
  // The nodes are collected in scratch sized for the most a tree of this size can have (the
  // count is known only at the end), then copied out exactly.
  const std::size_t most = most_wide_nodes(bvh.info.inner_nodes, width);
  ctx.ensure(s.nodes, most * node_bytes, "wide nodes");
  ctx.ensure(s.costs, most * sizeof(float), "wide SAH terms");

  cl::Kernel& open = ctx.kernel(kFile, "wide_collapse_open");
  cl::Kernel& link = ctx.kernel(kFile, "wide_collapse_link");
  const std::size_t open_local = stage_local(ctx, bvh, open, "wide_collapse_open");
  const std::size_t link_local = stage_local(ctx, bvh, link, "wide_collapse_link");
  const std::size_t scan = scan_local(ctx, bvh);
  const std::uint32_t leaves = bvh.info.leaves;
  const ContextImpl::Mark t0 = ctx.marker();
  tree.level_first.push_back(0);
  std::uint32_t first = 0;
  std::uint32_t count = 1;
  while (true) {
    const std::size_t end = std::size_t{first} + count;
    ctx.ensure(s.counts, count * sizeof(cl_uint), "wide level counts");
    ctx.ensure(s.offsets, count * sizeof(cl_uint), "wide level offsets");
    ctx.ensure(s.next, std::size_t{count} * width * sizeof(cl_uint), "wide pending nodes");
    const WideLevel level{width, first, count, static_cast<std::uint32_t>(end)};
    ContextImpl::set_args(open, level, bvh.info.root, bvh.info.root_count, s.pending, bin->nodes,
                          bvh.tris, ws.bounds.bounds, s.nodes, tree.leaf_tris, s.counts, s.costs,
                          s.root, s.status);
    launch_level(ctx, open, count, open_local);
    scan_uints(ctx, s.counts, s.offsets, count, scan, {s.partials, s.partial_offsets});
    ContextImpl::set_args(link, level, s.offsets, s.nodes, s.next, s.total);
    launch_level(ctx, link, count, link_local);
    cl_uint total = 0;
    ctx.read(s.total, &total, sizeof total, "wide level size");  // blocking: the level is done
    tree.level_first.push_back(static_cast<std::uint32_t>(end));
    if (total == 0) break;
    if (end + total > most) {
      throw Error("build: the wide collapse made more than " + std::to_string(most) +
                  " nodes of width " + std::to_string(width) + " from a binary tree of " +
                  std::to_string(bvh.info.inner_nodes) + " internal nodes (an internal error)");
    }
    first = static_cast<std::uint32_t>(end);
    count = total;
    std::swap(s.pending, s.next);
  }
  cl_uint status = 0;
  ctx.read(s.status, &status, sizeof status, "wide collapse status");
  if ((status & CLBVH_WIDE_STATUS_LEAF) != 0) {
    throw Error("build: a leaf of the binary tree holds more than " + std::to_string(width) +
                " triangles, the width of the wide tree (an internal error)");
  }
  store_nodes(ctx, s, ws.bounds, bvh, tree, compress);
  const ContextImpl::Mark t1 = ctx.marker();
  finish_info(ctx, s, bvh, tree, leaves);

  // The wide tree replaces the binary one: its buffers go back to the pool (not the order,
  // which traversal and refit need), the sorted triangles become scratch.
  Buffer tris = std::move(bvh.tris);
  Buffer order = std::move(bvh.order);
  bvh.buffers([&](Buffer& b) { ctx.pool()->give(b); });
  bvh.order = std::move(order);
  ctx.pool()->give(s.tris);
  s.tris = std::move(tris);
  bvh.tree.emplace<WideTree>(std::move(tree));
  return ContextImpl::elapsed_ms(t0, t1);
}

void refit_wide(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, WideTree& tree) {
  WideScratch& s = ws.wide;
  gather_triangles(ctx, ws.mesh, bvh.order, s.tris, bvh.local_size);
  const std::uint32_t nodes = tree.level_first.back();
  ctx.ensure(s.costs, nodes * sizeof(float), "wide SAH terms");
  ctx.ensure(s.root, 7 * sizeof(float), "wide root box");
  // A compressed tree is refit on full nodes in the scratch (its child words, empty boxes),
  // whose exact boxes are then compressed again: never a box from decoded ones.
  const bool compressed = tree.compressed;
  Buffer& full = compressed ? s.nodes : tree.nodes;
  if (compressed) {
    ctx.ensure(s.status, sizeof(cl_uint), "wide compression status");
    ctx.ensure(s.nodes, nodes * full_node_bytes(tree.width), "wide nodes");
    cl::Kernel& unpack = ctx.kernel(kFile, "wide_unpack_words");
    const WideLevel all{tree.width, 0, nodes, 0};
    ContextImpl::set_args(unpack, all, tree.nodes, s.nodes);
    launch_level(ctx, unpack, nodes, stage_local(ctx, bvh, unpack, "wide_unpack_words"));
  }
  cl::Kernel& kernel = ctx.kernel(kFile, "wide_refit");
  const std::size_t local = stage_local(ctx, bvh, kernel, "wide_refit");
  for (std::size_t l = tree.level_first.size() - 1; l-- > 0;) {
    const std::uint32_t first = tree.level_first[l];
    const std::uint32_t count = tree.level_first[l + 1] - first;
    const WideLevel level{tree.width, first, count, 0};
    ContextImpl::set_args(kernel, level, s.tris, ws.bounds.bounds, full, tree.leaf_tris, s.costs,
                          s.root);
    launch_level(ctx, kernel, count, local);
  }
  if (compressed) store_nodes(ctx, s, ws.bounds, bvh, tree, true);
  finish_info(ctx, s, bvh, tree, bvh.info.leaves);
}

}  // namespace clbvh::detail
