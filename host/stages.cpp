// The shared stages of host/stages.hpp: launches of kernels/build/bounds.cl, morton.cl and
// gather.cl.
#include "host/stages.hpp"

#include <algorithm>

namespace clbvh::detail {
namespace {

constexpr std::size_t kPartialFloats = 12;

// A default local size, lowered to what the kernel allows on this device. Sizes the caller asks
// for are used as given, so a benchmark never measures a size it did not ask for (and an
// impossible one fails with the device's error).
std::size_t clamp_local(ContextImpl& ctx, cl::Kernel& kernel, std::size_t local) {
  return ctx.fit_local(kernel, local);
}

}  // namespace

void upload_mesh(ContextImpl& ctx, std::span<const glm::vec3> vertices,
                 std::span<const glm::uvec3> triangles, DeviceMesh& out) {
  static_assert(sizeof(glm::vec3) == 12 && sizeof(glm::uvec3) == 12);
  out.vertex_count = static_cast<std::uint32_t>(vertices.size());
  out.prim_count = static_cast<std::uint32_t>(triangles.size());
  ctx.upload_async(out.vertices, vertices, "mesh vertices");
  ctx.upload_async(out.triangles, triangles, "mesh triangles");
}

void compute_bounds(ContextImpl& ctx, DeviceMesh& mesh, Buffer& partials, Buffer& bounds,
                    const BoundsConfig& config) {
  const bool cpu = ctx.cpu_shape();
  cl::Kernel& partial = ctx.kernel("build/bounds.cl", "morton_bounds_partial");
  cl::Kernel& final = ctx.kernel("build/bounds.cl", "morton_bounds_final");
  const std::size_t local = config.local != 0
                                ? config.local
                                : ctx.local_size(partial, "morton_bounds_partial",
                                                 clamp_local(ctx, partial, cpu ? 16 : 256));
  const std::size_t final_local =
      config.local != 0
          ? config.local
          : ctx.local_size(final, "morton_bounds_final", clamp_local(ctx, final, local));
  // CPU: a few groups per core, each work-item sweeping one contiguous chunk. GPU: enough
  // groups to fill the device, strided for coalescing.
  std::size_t groups = config.groups != 0 ? config.groups
                                          : (cpu ? 4 * std::size_t{ctx.limits().compute_units}
                                                 : 8 * std::size_t{ctx.limits().compute_units});
  const std::size_t n = mesh.prim_count;
  groups = std::clamp<std::size_t>(groups, 1, std::max<std::size_t>(1, (n + local - 1) / local));
  const std::size_t items = groups * local;
  const bool chunked = config.chunked >= 0 ? config.chunked != 0 : cpu;
  const auto per_item = static_cast<cl_uint>((n + items - 1) / items);

  ctx.ensure(partials, groups * kPartialFloats * sizeof(float), "bounds partials");
  ctx.ensure(bounds, sizeof(SceneBounds), "scene bounds");
  ctx.ensure(mesh.centroids, 3 * n * sizeof(float), "triangle centroids");
  ContextImpl::set_args(partial, mesh.vertices, mesh.triangles, cl_uint{mesh.prim_count}, per_item,
                        cl_uint{chunked ? 1u : 0u}, partials,
                        cl::Local(local * kPartialFloats * sizeof(float)), mesh.centroids);
  ctx.launch(partial, items, local);
  ContextImpl::set_args(final, partials, static_cast<cl_uint>(groups), bounds,
                        cl::Local(final_local * kPartialFloats * sizeof(float)));
  ctx.launch(final, final_local, final_local);
}

void compute_morton(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& bounds,
                    unsigned code_bits, Buffer& keys, Buffer& values, std::size_t local,
                    MortonShape shape) {
  if (code_bits != 30 && code_bits != 63) {
    throw Error("Morton codes have 30 or 63 bits, not " + std::to_string(code_bits));
  }
  const bool wide = code_bits == 63;
  if (shape == MortonShape::Auto) {
    shape = ctx.cpu_shape() ? MortonShape::Lanes : MortonShape::PerTriangle;
  }
  const bool lanes = shape == MortonShape::Lanes;
  const char* name = lanes ? (wide ? "morton_codes63_lanes" : "morton_codes30_lanes")
                           : (wide ? "morton_codes63" : "morton_codes30");
  cl::Kernel& kernel = ctx.kernel("build/morton.cl", name);
  // One tuning key for both shapes (the device type picks the shape).
  const char* key = wide ? "morton_codes63" : "morton_codes30";
  if (local == 0) local = ctx.local_size(kernel, key, clamp_local(ctx, kernel, 256), true);
  const std::size_t n = mesh.prim_count;
  ctx.ensure(keys, n * (wide ? sizeof(cl_ulong) : sizeof(cl_uint)), "Morton codes");
  ctx.ensure(values, n * sizeof(cl_uint), "primitive indices");
  ContextImpl::set_args(kernel, mesh.centroids, cl_uint{mesh.prim_count}, bounds, keys, values);
  ctx.launch(kernel, lanes ? (n + kMortonPerItem - 1) / kMortonPerItem : n, local);
}

void count_duplicates(ContextImpl& ctx, const Buffer& keys, bool wide, std::uint32_t n,
                      Buffer& counter, bool deferred, cl_uint* dups) {
  *dups = 0;
  if (n < 2) return;
  cl::Kernel& kernel = ctx.kernel("build/morton.cl", "morton_count_duplicates");
  const std::size_t items = std::min<std::size_t>(n, 256);
  const auto per_item = static_cast<cl_uint>((n + items - 1) / items);
  ctx.ensure(counter, sizeof(cl_uint), "duplicate counter");
  ctx.fill(counter, 0u, sizeof(cl_uint), "the duplicate counter");
  ContextImpl::set_args(kernel, keys, cl_uint{wide ? 1u : 0u}, cl_uint{n}, per_item, counter);
  ctx.launch(
      kernel, items,
      ctx.local_size(kernel, "morton_count_duplicates", std::min<std::size_t>(items, 16), true));
  if (deferred) {
    ctx.read_async(counter, dups, sizeof *dups, "duplicate count");
  } else {
    ctx.read(counter, dups, sizeof *dups, "duplicate count");
  }
}

Refine63 refine_morton63(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& bounds,
                         const Buffer& keys30, Buffer& keys63, Buffer& order,
                         const Refine63Scratch& scratch, std::size_t local) {
  const cl_uint n = mesh.prim_count;
  cl::Kernel& codes = ctx.kernel("build/morton.cl", "morton_refine63_codes");
  cl::Kernel& runs = ctx.kernel("build/morton.cl", "morton_refine63_runs");
  const std::size_t codes_local = local != 0 ? local
                                             : ctx.local_size(codes, "morton_refine63_codes",
                                                              clamp_local(ctx, codes, 256), true);
  const std::size_t runs_local =
      local != 0 ? local
                 : ctx.local_size(runs, "morton_refine63_runs", clamp_local(ctx, runs, 256), true);
  ctx.ensure(keys63, std::size_t{n} * sizeof(cl_ulong), "Morton codes");
  ctx.ensure(scratch.status, sizeof(cl_uint), "Morton refinement status");
  const cl_uint zero = 0;
  ctx.write(scratch.status, &zero, sizeof zero, "Morton refinement status");
  const ContextImpl::Mark t0 = ctx.marker();
  compute_morton(ctx, mesh, bounds, 63, scratch.codes, scratch.values, local);
  ContextImpl::set_args(codes, scratch.codes, n, keys30, order, keys63, scratch.status);
  ctx.launch(codes, n, codes_local);
  const ContextImpl::Mark t1 = ctx.marker();
  ContextImpl::set_args(runs, keys30, n, cl_uint{kMaxRefineRun}, keys63, order, scratch.status);
  ctx.launch(runs, n, runs_local);
  const ContextImpl::Mark t2 = ctx.marker();
  cl_uint flags = 0;
  ctx.read(scratch.status, &flags, sizeof flags, "Morton refinement status");  // blocking
  return {flags == 0, ContextImpl::elapsed_ms(t0, t1), ContextImpl::elapsed_ms(t1, t2)};
}

void gather_triangles(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& order, Buffer& tris,
                      std::size_t local) {
  cl::Kernel& kernel = ctx.kernel("build/gather.cl", "morton_gather_triangles");
  if (local == 0) {
    local = ctx.local_size(kernel, "morton_gather_triangles", clamp_local(ctx, kernel, 256), true);
  }
  const std::size_t n = mesh.prim_count;
  ctx.ensure(tris, n * sizeof(TriVerts), "sorted triangles");
  ContextImpl::set_args(kernel, mesh.vertices, mesh.triangles, order, cl_uint{mesh.prim_count},
                        tris);
  ctx.launch(kernel, n, local);
}

}  // namespace clbvh::detail
