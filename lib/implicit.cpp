// Builder::Implicit: launches of kernels/oibvh.cl after the shared Morton sort, the choice of
// the leaf size by SAH cost, and the traversal dispatch over the implicit layout.
#include "lib/implicit.hpp"

#include <algorithm>
#include <bit>
#include <cstdint>
#include <string>
#include <utility>

#include "lib/stackless.hpp"
#include "lib/trace.hpp"

namespace clbvh::detail {
namespace {

const char* const kFile = "oibvh.cl";

// The most levels one work-item of oibvh_build finishes (OIBVH_SUBTREE_LEVELS in oibvh.cl).
constexpr std::uint32_t kSubtreeLevels = 5;

// All levels of `shape`, bottom-up; the root's OibvhCosts (SAH cost per candidate) come back.
OibvhCosts run_levels(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, const OibvhShape& shape,
                      unsigned candidates) {
  cl::Kernel& kernel = ctx.kernel(kFile, "oibvh_build");
  // The tuned size (clbvh tune) or the build default; never NULL: the last launches are
  // narrower than a group and take min(local, items).
  const std::size_t local =
      bvh.local_size != 0 ? bvh.local_size
                          : ctx.local_size(kernel, "oibvh_build", default_build_local(ctx), false);
  Buffer* costs[2] = {&ctx.scratch("implicit costs a"), &ctx.scratch("implicit costs b")};
  // All the random reads of the build: the triangles into sorted order (host/stages.hpp).
  gather_triangles(ctx, s.mesh, bvh.order, bvh.tris, bvh.local_size);
  std::uint32_t bottom = shape.leaf_level;
  for (int launch = 0;; ++launch) {
    const std::uint32_t steps = std::min(kSubtreeLevels, bottom);
    const std::uint32_t top = bottom - steps;
    const std::uint32_t items = (oibvh_level_real(shape, bottom) + (1u << steps) - 1) >> steps;
    Buffer& out = *costs[launch % 2];
    const Buffer& in = launch == 0 ? s.info : *costs[(launch + 1) % 2];
    ctx.ensure(out, std::size_t{items} * sizeof(OibvhCosts), "implicit tree SAH figures");
    ContextImpl::set_args(kernel, shape, cl_uint{bottom}, cl_uint{steps}, cl_uint{candidates},
                          bvh.tris, s.bounds, in, bvh.boxes, out);
    ctx.launch(kernel, items, std::min<std::size_t>(local, items));
    if (top == 0) {
      OibvhCosts root{};
      ctx.read(out, &root, sizeof root, "implicit tree SAH costs");  // blocking: the build is done
      return root;
    }
    bottom = top - 1;
  }
}

void fill_info(BvhImpl& bvh, const OibvhShape& shape, float sah_cost) {
  BuildInfo& info = bvh.info;
  info = BuildInfo{};
  info.root = 0;
  info.root_count = shape.leaf_level == 0 ? shape.n : 0;
  info.depth = shape.leaf_level;
  info.leaves = shape.leaves;
  info.inner_nodes = shape.node_count - shape.leaves;
  info.sah_cost = sah_cost;
  bvh.stats.implicit_leaf_size = 1u << shape.leaf_shift;
}

}  // namespace

void check_implicit_options(unsigned leaf_size, std::size_t prim_count, const char* call) {
  if (leaf_size != 0 &&
      (!std::has_single_bit(leaf_size) || leaf_size > (1u << CLBVH_OIBVH_MAX_SHIFT))) {
    throw Error(std::string(call) + ": BuildOptions::implicit_leaf_size must be 0 (auto) or a " +
                "power of two up to " + std::to_string(1u << CLBVH_OIBVH_MAX_SHIFT) + ", not " +
                std::to_string(leaf_size));
  }
  if (prim_count > kMaxImplicitPrims) {
    throw Error(std::string(call) + ": Builder::Implicit takes at most " +
                std::to_string(kMaxImplicitPrims) + " triangles (32-bit implicit indices), not " +
                std::to_string(prim_count));
  }
}

double build_implicit(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, unsigned leaf_size) {
  const std::uint32_t n = bvh.prim_count;
  const bool pick = leaf_size == 0;
  const auto shift = pick ? 0u : static_cast<std::uint32_t>(std::countr_zero(leaf_size));
  const unsigned candidates = pick ? CLBVH_OIBVH_AUTO_CANDIDATES : 1u;
  const OibvhShape built = oibvh_shape(n, shift);
  bvh.implicit = true;
  ctx.ensure(bvh.boxes, std::size_t{built.node_count} * 6 * sizeof(float), "implicit tree boxes");
  ctx.ensure(bvh.tris, std::size_t{n} * sizeof(TriVerts), "sorted triangles");
  ctx.ensure(s.info, sizeof(BuildInfo), "build info");

  const cl::Event t0 = ctx.marker();
  const OibvhCosts costs = run_levels(ctx, bvh, s, built, candidates);
  // The lowest SAH cost; a tie keeps the smaller leaves.
  unsigned best = 0;
  for (unsigned c = 1; c < candidates; ++c) {
    if (costs.c[c] < costs.c[best]) best = c;
  }
  const OibvhShape chosen = oibvh_shape(n, shift + best);
  if (chosen.node_count != built.node_count) {
    // The tree with larger leaves is the first node_count boxes of the one built.
    Buffer exact;
    const std::size_t bytes = std::size_t{chosen.node_count} * 6 * sizeof(float);
    ctx.ensure(exact, bytes, "implicit tree boxes");
    check(ctx.queue().enqueueCopyBuffer(bvh.boxes.mem, exact.mem, 0, 0, bytes),
          "clEnqueueCopyBuffer", "keeping the implicit tree of the chosen leaf size");
    bvh.boxes = std::move(exact);
  }
  const cl::Event t1 = ctx.marker();
  ctx.finish("building the implicit tree");
  bvh.implicit_shift = chosen.leaf_shift;
  fill_info(bvh, chosen, costs.c[best]);
  return ContextImpl::elapsed_ms(t0, t1);
}

void refit_implicit(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s) {
  const OibvhShape shape = oibvh_shape(bvh.prim_count, bvh.implicit_shift);
  ctx.ensure(s.info, sizeof(BuildInfo), "build info");
  const OibvhCosts costs = run_levels(ctx, bvh, s, shape, 1);
  fill_info(bvh, shape, costs.c[0]);
}

void run_implicit_traversal(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                            const TraceOptions& options, bool any, const char* call, void* out,
                            std::size_t out_bytes) {
  const bool stats = options.counters != nullptr;
  const bool stack = options.traversal == Traversal::Stack;
  // The stack kernel shares its program (and STACK_SIZE) with the explicit trees' kernels.
  std::string defines;
  if (stack) defines = "-DSTACK_SIZE=" + std::to_string(stack_size_for_depth(bvh.info.depth));
  if (stats) defines += std::string(defines.empty() ? "" : " ") + "-DCLBVH_STATS=1";
  const char* name = stack
                         ? (any ? "traverse_stack_implicit_any" : "traverse_stack_implicit_closest")
                         : (any ? "traverse_bk_implicit_any" : "traverse_bk_implicit_closest");
  cl::Kernel& kernel = ctx.kernel(stack ? "traverse_stack.cl" : "traverse_bk.cl", name, defines);
  const std::size_t local = traversal_local(ctx, kernel, options, name, call);

  const auto count = static_cast<cl_uint>(rays.size());
  const OibvhShape shape = oibvh_shape(bvh.prim_count, bvh.implicit_shift);
  Buffer& ray_buffer = ctx.scratch("trace rays");
  Buffer& out_buffer = ctx.scratch(any ? "trace occluded" : "trace hits");
  Buffer& status = ctx.scratch("trace status");
  ctx.upload(ray_buffer, rays, "rays");
  ctx.ensure(out_buffer, out_bytes, any ? "occluded flags" : "hits");
  const cl_uint zero = 0;
  if (stack) {
    ctx.ensure(status, sizeof zero, "traversal status");
    ctx.write(status, &zero, sizeof zero, "traversal status");
  }
  Buffer* counters = stats ? &ctx.scratch("trace counters") : nullptr;
  if (counters)
    ctx.ensure(*counters, rays.size() * sizeof(TraversalCounters), "traversal counters");
  if (stack && stats) {
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.boxes, bvh.tris, bvh.order, shape,
                          out_buffer, status, *counters);
  } else if (stack) {
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.boxes, bvh.tris, bvh.order, shape,
                          out_buffer, status);
  } else if (stats) {
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.boxes, bvh.tris, bvh.order, shape,
                          out_buffer, *counters);
  } else {
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.boxes, bvh.tris, bvh.order, shape,
                          out_buffer);
  }
  ctx.launch(kernel, rays.size(), local);
  if (stack) {
    cl_uint flags = 0;
    ctx.read(status, &flags, sizeof flags, "traversal status");
    if ((flags & CLBVH_STATUS_STACK_OVERFLOW) != 0) {
      throw Error(std::string(call) + ": the traversal stack overflowed on an implicit tree of " +
                  "depth " + std::to_string(bvh.info.depth) + " (an internal error)");
    }
  }
  ctx.read(out_buffer, out, out_bytes, any ? "occluded flags" : "hits");  // blocking
  if (stats) {
    options.counters->resize(rays.size());
    ctx.read(*counters, options.counters->data(), rays.size() * sizeof(TraversalCounters),
             "traversal counters");
  }
}

}  // namespace clbvh::detail
