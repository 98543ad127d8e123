// Builder::Implicit (Chitalu, Dubach & Komura 2020): launches of kernels/build/oibvh.cl after the
// shared Morton sort. The levels bottom-up (the first launch also gathers the leaves' triangles),
// the choice of the leaf size by SAH cost, and the boxes stored quantised or exact, with their
// scratch (ImplicitScratch); refit runs the same levels at the chosen leaf size.
#include "lib/implicit.hpp"

#include <algorithm>
#include <bit>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "lib/workspace.hpp"

namespace clbvh::detail {
namespace {

const char* const kFile = "build/oibvh.cl";

// The most levels one work-item of oibvh_build finishes (OIBVH_SUBTREE_LEVELS in build/oibvh.cl).
constexpr std::uint32_t kSubtreeLevels = 6;

// The work-group size of a build kernel of this file: BuildOptions::local_size, else the tuned
// size (clbvh tune) or the build default; never NULL: the last launches are narrower than a
// group and take min(local, items). An explicit size above what the kernel runs is an Error
// (ContextImpl::check_local), on every mesh alike.
std::size_t build_local(ContextImpl& ctx, const BvhImpl& bvh, cl::Kernel& kernel, const char* key) {
  if (bvh.local_size == 0) return ctx.local_size(kernel, key, default_build_local(ctx), false);
  // Checked as asked, whatever the mesh: a small one launches only narrower groups.
  ctx.check_local(kernel, bvh.local_size);
  return bvh.local_size;
}

// Where oibvh_build writes the exact boxes: a scratch buffer when they are to be quantised (a
// step of the build), else the BVH's own (after a refit's fall back to full precision it
// already has the exact size).
Buffer& exact_boxes(Workspace& ws, ImplicitTree& tree) {
  return tree.quantize ? ws.implicit.exact_boxes : tree.boxes;
}

// All levels of `shape`, bottom-up; the root's OibvhCosts (SAH cost per candidate) come back.
OibvhCosts run_levels(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, const OibvhShape& shape,
                      unsigned candidates, Buffer& boxes) {
  cl::Kernel& kernel = ctx.kernel(kFile, "oibvh_build");
  const std::size_t local = build_local(ctx, bvh, kernel, "oibvh_build");
  Buffer* costs[2] = {&ws.implicit.costs[0], &ws.implicit.costs[1]};
  // The bottom launch gathers the triangles into sorted order (no separate gather pass).
  ctx.ensure(bvh.tris, std::size_t{shape.n} * sizeof(TriVerts), "sorted triangles");
  std::uint32_t bottom = shape.leaf_level;
  for (int launch = 0;; ++launch) {
    const std::uint32_t steps = std::min(kSubtreeLevels, bottom);
    const std::uint32_t top = bottom - steps;
    const std::uint32_t items = (oibvh_level_real(shape, bottom) + (1u << steps) - 1) >> steps;
    Buffer& out = *costs[launch % 2];
    // The first launch reads no costs: the build info stands in (any buffer would).
    const Buffer& in = launch == 0 ? ws.hierarchy.info : *costs[(launch + 1) % 2];
    ctx.ensure(out, std::size_t{items} * sizeof(OibvhCosts), "implicit tree SAH figures");
    const OibvhLaunch levels{bottom, steps, candidates};
    ContextImpl::set_args(kernel, shape, levels, ws.mesh.vertices, ws.mesh.triangles, bvh.order,
                          ws.bounds.bounds, in, bvh.tris, boxes, out);
    ctx.launch(kernel, items, std::min<std::size_t>(local, items));
    if (top == 0) {
      OibvhCosts root{};
      ctx.read(out, &root, sizeof root, "implicit tree SAH costs");  // blocking: the build is done
      return root;
    }
    bottom = top - 1;
  }
}

void fill_info(BvhImpl& bvh, const ImplicitTree& tree, const OibvhShape& shape, float sah_cost,
               const float root_box[6]) {
  BuildInfo& info = bvh.info;
  info = BuildInfo{};
  info.root = 0;
  info.root_count = shape.leaf_level == 0 ? shape.n : 0;
  info.depth = shape.leaf_level;
  info.leaves = shape.leaves;
  info.inner_nodes = shape.node_count - shape.leaves;
  info.sah_cost = sah_cost;
  for (int k = 0; k < 3; ++k) {
    info.root_lo[k] = root_box[k];
    info.root_hi[k] = root_box[3 + k];
  }
  bvh.stats.implicit.leaf_size = 1u << shape.leaf_shift;
  bvh.stats.implicit.quantized = tree.quantized;
}

// `buffer` of exactly `bytes` (a refit may switch between quantised and exact boxes, and
// Stats::bytes counts capacities).
void ensure_exact(ContextImpl& ctx, Buffer& buffer, std::size_t bytes, const char* what) {
  if (buffer.capacity != std::max<std::size_t>(bytes, 16)) ctx.pool()->give(buffer);
  ctx.ensure(buffer, bytes, what);
}

// Internal nodes per work-item of oibvh_quantize (one SAH partial each: 1/64 come back).
constexpr std::uint32_t kQuantizePerItem = 64;

// The quantised boxes of `shape` from the exact ones in `full` into tree.boxes and tree.frames
// (kernels/build/oibvh.cl). Blocks until done. Returns false, leaving tree.boxes and tree.frames
// empty, where some frame is too wide for the grid; else true and the SAH cost of the stored
// boxes in *sah (unchanged for a tree that is one leaf: it stores no box).
bool quantize(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, ImplicitTree& tree,
              const OibvhShape& shape, const Buffer& full, float* sah) {
  const OibvhFrames at = oibvh_frames(shape);
  const std::uint32_t internal = shape.node_count - shape.leaves;
  ensure_exact(ctx, tree.frames, std::size_t{at.count} * 4 * sizeof(cl_uint),
               "implicit tree frames");
  // A 12-byte slot per internal node: its children's boxes (kernels/types.h).
  ensure_exact(ctx, tree.boxes, std::size_t{internal} * 12, "implicit tree boxes");
  const std::uint32_t items = (internal + kQuantizePerItem - 1) / kQuantizePerItem;
  Buffer& status = ws.implicit.quantize_status;
  Buffer& parts = ws.implicit.quantize_sah;
  ctx.ensure(status, sizeof(cl_uint), "implicit quantize status");
  ctx.ensure(parts, (std::size_t{items} + 1) * sizeof(float), "implicit tree SAH figures");
  const cl_uint zero = 0;
  ctx.write(status, &zero, sizeof zero, "implicit quantize status");

  cl::Kernel& frames = ctx.kernel(kFile, "oibvh_frame_records");
  const std::size_t frames_local = build_local(ctx, bvh, frames, "oibvh_frame_records");
  ContextImpl::set_args(frames, shape, at, full, tree.frames, status);
  ctx.launch(frames, at.count, std::min<std::size_t>(frames_local, at.count));
  if (items > 0) {
    cl::Kernel& kernel = ctx.kernel(kFile, "oibvh_quantize");
    const std::size_t local = build_local(ctx, bvh, kernel, "oibvh_quantize");
    ContextImpl::set_args(kernel, shape, at, cl_uint{kQuantizePerItem}, full, tree.frames,
                          ws.bounds.bounds, tree.boxes, parts);
    ctx.launch(kernel, items, std::min<std::size_t>(local, items));
  }

  cl_uint flags = 0;
  ctx.read(status, &flags, sizeof flags, "implicit quantize status");
  if ((flags & CLBVH_STATUS_OIBVH_UNQUANTIZABLE) != 0) {
    ctx.pool()->give(tree.boxes);
    ctx.pool()->give(tree.frames);
    return false;
  }
  if (items == 0) return true;
  std::vector<float> terms(std::size_t{items} + 1);
  ctx.read(parts, terms.data(), terms.size() * sizeof(float), "implicit tree SAH figures");
  double sum = 0.0;
  for (std::uint32_t w = 0; w < items; ++w) sum += terms[w];
  const double root_area = terms[items];
  *sah = static_cast<float>(root_area > 0.0 ? sum / root_area : static_cast<double>(shape.leaves));
  return true;
}

// The boxes of `shape` (exact in `full`, a prefix of which is this shape's tree) as the BVH
// keeps them: quantised where asked and possible, else full precision (copied unless `full` is
// tree.boxes). *sah becomes the stored boxes' SAH cost when quantised. Blocks until done.
void store_boxes(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, ImplicitTree& tree,
                 const OibvhShape& shape, Buffer& full, float* sah) {
  tree.quantized = tree.quantize && quantize(ctx, ws, bvh, tree, shape, full, sah);
  if (tree.quantized || &full == &tree.boxes) return;
  ctx.pool()->give(tree.frames);
  const std::size_t bytes = std::size_t{shape.node_count} * 6 * sizeof(float);
  ensure_exact(ctx, tree.boxes, bytes, "implicit tree boxes");
  check(ctx.queue().enqueueCopyBuffer(full.mem, tree.boxes.mem, 0, 0, bytes), "clEnqueueCopyBuffer",
        "keeping the implicit tree's exact boxes");
  ctx.finish("keeping the implicit tree's exact boxes");
}

// The exact box of the root (memory index 0 of `full`).
void read_root_box(ContextImpl& ctx, const Buffer& full, float root_box[6]) {
  ctx.read(full, root_box, 6 * sizeof(float), "implicit tree root box");
}

}  // namespace

void check_implicit_options(unsigned leaf_size, std::size_t prim_count, const char* call) {
  if (leaf_size != 0 &&
      (!std::has_single_bit(leaf_size) || leaf_size > (1u << CLBVH_OIBVH_MAX_SHIFT))) {
    throw Error(ErrorKind::InvalidArgument,
                std::string(call) + ": BuildOptions::implicit.leaf_size must be 0 (auto) or a " +
                    "power of two up to " + std::to_string(1u << CLBVH_OIBVH_MAX_SHIFT) + ", not " +
                    std::to_string(leaf_size),
                "BuildOptions::implicit.leaf_size", std::to_string(leaf_size),
                std::to_string(1u << CLBVH_OIBVH_MAX_SHIFT));
  }
  if (prim_count > kMaxImplicitPrims) {
    throw Error(ErrorKind::InvalidArgument,
                std::string(call) + ": Builder::Implicit takes at most " +
                    std::to_string(kMaxImplicitPrims) +
                    " triangles (32-bit implicit indices), not " + std::to_string(prim_count),
                "BuildOptions::builder", std::to_string(prim_count),
                std::to_string(kMaxImplicitPrims));
  }
}

double build_implicit(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh,
                      const BuildOptions::Implicit& options) {
  const std::uint32_t n = bvh.prim_count;
  const unsigned leaf_size = options.leaf_size;
  ImplicitTree& tree = bvh.tree.emplace<ImplicitTree>();
  tree.quantize = options.quantize;
  const bool pick = leaf_size == 0;
  const auto shift = pick ? 0u : static_cast<std::uint32_t>(std::countr_zero(leaf_size));
  const unsigned candidates = pick ? CLBVH_OIBVH_AUTO_CANDIDATES : 1u;
  const OibvhShape built = oibvh_shape(n, shift);
  Buffer& full = exact_boxes(ws, tree);
  ctx.ensure(full, std::size_t{built.node_count} * 6 * sizeof(float), "implicit tree boxes");
  ctx.ensure(bvh.tris, std::size_t{n} * sizeof(TriVerts), "sorted triangles");
  ctx.ensure(ws.hierarchy.info, sizeof(BuildInfo), "build info");

  const ContextImpl::Mark t0 = ctx.marker();
  const OibvhCosts costs = run_levels(ctx, ws, bvh, built, candidates, full);
  // The lowest SAH cost; a tie keeps the smaller leaves.
  unsigned best = 0;
  for (unsigned c = 1; c < candidates; ++c) {
    if (costs.c[c] < costs.c[best]) best = c;
  }
  // The tree with larger leaves is the first node_count boxes of the one built.
  const OibvhShape chosen = oibvh_shape(n, shift + best);
  float sah = costs.c[best];
  float root_box[6];
  read_root_box(ctx, full, root_box);
  // Kept in full precision, the chosen tree's boxes are the first node_count of the built
  // tree's: a smaller tree moves them out of the way for store_boxes to copy its prefix.
  Buffer built_boxes;
  Buffer* source = &full;
  if (&full == &tree.boxes && chosen.node_count != built.node_count) {
    built_boxes = std::move(tree.boxes);
    tree.boxes = Buffer{};
    source = &built_boxes;
  }
  store_boxes(ctx, ws, bvh, tree, chosen, *source, &sah);
  ctx.pool()->give(built_boxes);
  const ContextImpl::Mark t1 = ctx.marker();
  ctx.finish("building the implicit tree");
  tree.shift = chosen.leaf_shift;
  fill_info(bvh, tree, chosen, sah, root_box);
  return ContextImpl::elapsed_ms(t0, t1);
}

void refit_implicit(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, ImplicitTree& tree) {
  const OibvhShape shape = oibvh_shape(bvh.prim_count, tree.shift);
  ctx.ensure(ws.hierarchy.info, sizeof(BuildInfo), "build info");
  Buffer& full = exact_boxes(ws, tree);
  ctx.ensure(full, std::size_t{shape.node_count} * 6 * sizeof(float), "implicit tree boxes");
  const OibvhCosts costs = run_levels(ctx, ws, bvh, shape, 1, full);
  float sah = costs.c[0];
  float root_box[6];
  read_root_box(ctx, full, root_box);
  store_boxes(ctx, ws, bvh, tree, shape, full, &sah);
  fill_info(bvh, tree, shape, sah, root_box);
}

}  // namespace clbvh::detail
