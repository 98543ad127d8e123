// build() and refit(): the pipeline bounds -> Morton codes -> radix sort -> Apetrei build (or
// HLBVH: Apetrei over clusters and binned-SAH levels above them, lib/hlbvh.cpp), all enqueued
// on the context's in-order queue with one host synchronisation at the end (two when Auto
// Morton bits must count duplicates first; HLBVH adds one for the cluster count and one per
// batch of top levels).
#include "lib/build.hpp"

#include <chrono>
#include <initializer_list>
#include <sstream>
#include <string>
#include <utility>

#include "host/bvh_impl.hpp"
#include "host/radix_sort.hpp"
#include "host/stages.hpp"
#include "lib/implicit.hpp"
#include "lib/stackless.hpp"
#include "lib/trace.hpp"

namespace clbvh {
namespace detail {

struct MeshSlot {
  DeviceMesh mesh;
};

BuildScratch build_scratch(ContextImpl& ctx) {
  return {ctx.scratch("bounds partials"),   ctx.scratch("scene bounds"),
          ctx.scratch("primitive indices"), ctx.scratch("build flags"),
          ctx.scratch("build mailboxes"),   ctx.scratch("build info"),
          ctx.scratch("duplicate counter"), ctx.service<MeshSlot>().mesh};
}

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

// Counts sorted keys equal to their successor into *dups: at once (one host round trip), or
// with `deferred` by a copy that only enqueues, which a later blocking read waits for (dups
// must outlive the queue's run of it).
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

}  // namespace

// The flags must hold CLBVH_INVALID when the build kernel starts; the kernel restores them, so
// they are filled only when (re)allocated.
void ensure_flags(ContextImpl& ctx, Buffer& flags, std::size_t count) {
  const std::size_t before = flags.capacity;
  ctx.ensure(flags, count * sizeof(cl_uint), "build flags");
  if (flags.capacity != before) {
    ctx.fill(flags, CLBVH_INVALID, flags.capacity / sizeof(cl_uint) * sizeof(cl_uint),
             "build flags");
  }
}

// The mailboxes must hold CLBVH_INVALID in every word when a build kernel starts; the kernels
// empty them again, so they are filled only when (re)allocated.
void ensure_mail(ContextImpl& ctx, Buffer& mail, std::size_t count) {
  const std::size_t before = mail.capacity;
  ctx.ensure(mail, 2 * count * CLBVH_MAIL_WORDS * sizeof(cl_uint), "build mailboxes");
  if (mail.capacity != before) {
    ctx.fill(mail, CLBVH_INVALID, mail.capacity / sizeof(cl_uint) * sizeof(cl_uint),
             "build mailboxes");
  }
}

std::uint32_t apetrei_chunk(ContextImpl& ctx, cl::Kernel& kernel) {
  // GPUs want a work-item per leaf (and kernels/build/apetrei.cl gives them a stack of one).
  if (!ctx.cpu_shape()) return 1;
  return static_cast<std::uint32_t>(std::min<std::size_t>(
      ctx.local_size(kernel, "apetrei_chunk", kApetreiChunk), CLBVH_APETREI_MAX_CHUNK));
}

void run_apetrei(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, bool refit,
                 const ApetreiClusters& clusters) {
  const std::uint32_t n = bvh.prim_count;
  const bool wide = bvh.stats.morton_bits == 63;
  ensure_flags(ctx, s.flags, n);
  ensure_mail(ctx, s.aux, n);
  ctx.ensure(s.info, sizeof(BuildInfo), "build info");
  if (!refit) {
    ctx.ensure(bvh.nodes, (n - 1) * sizeof(BvhNode), "BVH nodes");
  } else if (clusters.count <= 1) {
    ctx.write(s.info, &bvh.info, sizeof(BuildInfo), "build info");
  }
  // Without clusters the cluster arguments are unused; any buffer stands in for them.
  const Buffer& first = clusters.count > 1 ? *clusters.first : s.info;
  const Buffer& records = clusters.count > 1 ? *clusters.records : s.info;
  cl::Kernel& kernel = ctx.kernel("build/apetrei.cl", "apetrei_build");
  // The sorted triangles first (a refit's moved vertices too); 0: the tuned or default size.
  gather_triangles(ctx, s.mesh, bvh.order, bvh.tris, bvh.local_size);
  const std::uint32_t chunk = apetrei_chunk(ctx, kernel);
  const ApetreiParams params{
      wide ? 1u : 0u, n, bvh.max_leaf_size, refit ? 1u : 0u, clusters.shift, clusters.count, chunk};
  ContextImpl::set_args(kernel, params, bvh.keys, bvh.tris, bvh.nodes, s.flags, s.aux, s.info,
                        s.bounds, first, records);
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

// The one place that reads and writes the deprecated fields.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
BuildOptions resolve_options(const BuildOptions& options) {
  const BuildOptions defaults{};
  BuildOptions r = options;
  const auto take = [](auto old, auto old_default, auto& now) {
    if (old != old_default) now = old;
  };
  take(options.implicit_leaf_size, defaults.implicit_leaf_size, r.implicit.leaf_size);
  take(options.implicit_quantize, defaults.implicit_quantize, r.implicit.quantize);
  take(options.cluster_bits, defaults.cluster_bits, r.hlbvh.cluster_bits);
  take(options.cluster_bits_max, defaults.cluster_bits_max, r.hlbvh.cluster_bits_max);
  take(options.top_bins, defaults.top_bins, r.hlbvh.top_bins);
  take(options.cluster_sah, defaults.cluster_sah, r.hlbvh.cluster_sah);
  take(options.stackless_hash, defaults.stackless_hash, r.stackless.hash_at_build);
  return r;
}

void mirror_deprecated(Bvh::Stats& stats) {
  stats.implicit_leaf_size = stats.implicit.leaf_size;
  stats.implicit_quantized = stats.implicit.quantized;
  stats.cluster_count = stats.hlbvh.cluster_count;
  stats.cluster_bits = stats.hlbvh.cluster_bits;
  stats.top_depth = stats.hlbvh.top_depth;
  stats.hash_ms = stats.stackless.hash_ms;
  stats.hash_bytes = stats.stackless.hash_bytes;
  stats.stackless_fallback = stats.stackless.fallback;
}
#pragma GCC diagnostic pop

namespace {

void finish_stats(BvhImpl& bvh) {
  bvh.stats.nodes = bvh.info.inner_nodes;
  bvh.stats.leaves = bvh.info.leaves;
  bvh.stats.depth = bvh.info.depth;
  bvh.stats.sah_cost = bvh.info.sah_cost;
  bvh.stats.bytes = bvh.device_bytes();
  mirror_deprecated(bvh.stats);
}

}  // namespace
}  // namespace detail

Bvh::Bvh() : impl_(std::make_unique<detail::BvhImpl>()) {}
Bvh::~Bvh() = default;
Bvh::Bvh(Bvh&&) noexcept = default;
Bvh& Bvh::operator=(Bvh&&) noexcept = default;
const Bvh::Stats& Bvh::stats() const {
  static const Stats empty{};
  return impl_ ? impl_->stats : empty;
}

detail::BvhImpl& Bvh::impl() {
  if (!impl_) throw Error("clbvh::Bvh: this object was moved from; assign it a build() first");
  return *impl_;
}

const detail::BvhImpl& Bvh::impl() const { return const_cast<Bvh*>(this)->impl(); }

Bvh build(Context& context, const Mesh& mesh, const BuildOptions& given) {
  using namespace detail;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const BuildOptions options = resolve_options(given);
  validate_size(mesh, "build: mesh");  // the rest of validate() runs beside the upload
  // Values outside an enum (a cast, memory from elsewhere) would take some default branch.
  const auto check_enum = [](int value, int last, const char* name) {
    if (value < 0 || value > last) {
      throw Error(ErrorKind::InvalidArgument,
                  std::string("build: BuildOptions::") + name + " " + std::to_string(value) +
                      " is not one of the enum's values",
                  std::string("BuildOptions::") + name, std::to_string(value),
                  "[0, " + std::to_string(last) + "]");
    }
  };
  check_enum(static_cast<int>(options.builder), static_cast<int>(Builder::Implicit), "builder");
  check_enum(static_cast<int>(options.morton_bits), static_cast<int>(MortonBits::Bits63),
             "morton_bits");
  if (options.builder == Builder::Implicit) {
    check_implicit_options(options.implicit.leaf_size, mesh.triangles.size(), "build");
  }
  for (const auto& [value, name] :
       {std::pair{options.duplicate_threshold, "duplicate_threshold"},
        std::pair{options.wide_codes_threshold, "wide_codes_threshold"}}) {
    if (!(value >= 0.0 && value <= 1.0)) {  // NaN fails too
      std::ostringstream text;
      text << value;
      throw Error(
          ErrorKind::InvalidArgument,
          std::string("build: BuildOptions::") + name + " must lie in [0, 1], not " + text.str(),
          std::string("BuildOptions::") + name, text.str(), "[0, 1]");
    }
  }
  if (options.hlbvh.top_bins < 2 || options.hlbvh.top_bins > kMaxTopBins) {
    throw Error(ErrorKind::InvalidArgument,
                "build: BuildOptions::hlbvh.top_bins must lie in [2, " +
                    std::to_string(kMaxTopBins) + "], not " +
                    std::to_string(options.hlbvh.top_bins),
                "BuildOptions::hlbvh.top_bins", std::to_string(options.hlbvh.top_bins),
                "[2, " + std::to_string(kMaxTopBins) + "]");
  }

  ContextImpl& ctx = context.impl();
  check_explicit_local(ctx, options.local_size, "build", "BuildOptions::local_size");
  // Where the device cuts loops short (Mesa llvmpipe), a work-item's serial loops grow with the
  // scene (chunks, subtrees, a ray's node visits up to twice the triangles): larger scenes are
  // refused there rather than built or traced wrong.
  if (ctx.loop_limit() != SIZE_MAX && mesh.triangles.size() > ctx.loop_limit() / 2) {
    throw Error("build: " + std::to_string(mesh.triangles.size()) + " triangles on " +
                    ctx.device_name() + ", which leaves every loop of a work-group after " +
                    std::to_string(ctx.loop_limit()) + " iterations (Mesa llvmpipe): at most " +
                    std::to_string(ctx.loop_limit() / 2) + " triangles there",
                ErrorKind::DeviceLimit);
  }
  const ExplicitLocal named(ctx, "BuildOptions::local_size", options.local_size);
  Bvh result;
  BvhImpl& bvh = result.impl();
  bvh.owner_pool = ctx.pool();
  bvh.prim_count = static_cast<std::uint32_t>(mesh.triangles.size());
  bvh.vertex_count = static_cast<std::uint32_t>(mesh.vertices.size());
  bvh.max_leaf_size = std::max(1u, options.max_leaf_size);
  bvh.local_size = options.local_size;
  bvh.stats.triangles = bvh.prim_count;
  bvh.stats.builder = options.builder == Builder::Auto ? Builder::Apetrei : options.builder;
  bvh.stats.hlbvh.cluster_count = mesh.triangles.empty() ? 0 : 1;
  bvh.info.root = CLBVH_INVALID;
  const std::uint32_t n = bvh.prim_count;
  if (n == 0) {
    validate(mesh, "build: mesh");
    bvh.stats.morton_bits = options.morton_bits == MortonBits::Bits63 ? 63 : 30;
    bvh.stats.bytes = bvh.device_bytes();
    mirror_deprecated(bvh.stats);
    bvh.stats.build_ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
    return result;
  }

  BuildScratch s = build_scratch(ctx);
  auto& sorter = ctx.service<RadixSorter>();
  // The device copies the mesh while the host validates it (and copies the triangles below,
  // docs/DECISIONS.md): no kernel is enqueued before
  // validate() returns, and an exception from here on waits for the queue, so that the copies
  // never read a mesh the caller has freed (nor write a count into a stack slot left).
  cl_uint duplicates = 0;
  const DrainOnUnwind drain(ctx);
  const ContextImpl::Mark t0 = ctx.marker();
  upload_mesh(ctx, mesh.vertices, mesh.triangles, s.mesh);
  const ContextImpl::Mark t1 = ctx.marker();
  validate(mesh, "build: mesh");
  compute_bounds(ctx, s.mesh, s.partials, s.bounds);
  const ContextImpl::Mark t2 = ctx.marker();

  unsigned bits = options.morton_bits == MortonBits::Bits63 ? 63 : 30;
  compute_morton(ctx, s.mesh, s.bounds, bits, bvh.keys, bvh.order, options.local_size);
  const ContextImpl::Mark t3 = ctx.marker();
  sorter.sort(ctx, bvh.keys, bvh.order, n, bits == 63 ? 64 : 32, bits);
  const ContextImpl::Mark t4 = ctx.marker();
  bvh.triangles = mesh.triangles;  // for refit, while the device sorts
  double extra_codes_ms = 0, extra_sort_ms = 0;
  bool crowded = false;  // more than duplicate_threshold of the 30-bit codes repeat
  // A tree for few rays: Implicit's cheaper build outweighs its slower trace.
  const bool few_rays = options.rays_per_build != 0 && options.rays_per_build <= n / 8;
  // HLBVH with cluster_sah uses the codes only for its clusters (their top cluster_bits bits,
  // the same cells at either width) and for the order in which it cuts a large cluster into
  // runs: its subtrees come from the SAH sweeps, so it keeps the 30-bit codes and skips the
  // second code and sort pass.
  const bool codes_for_clusters_only =
      options.hlbvh.cluster_sah && options.hlbvh.cluster_bits <= 30 &&
      (options.builder == Builder::Hlbvh || options.builder == Builder::Auto);
  // Where neither the builder nor the code width depends on it, the duplicate count only
  // feeds Stats: it arrives with the builder's last read, one round trip fewer.
  const bool choose_builder = options.builder == Builder::Auto && !few_rays;
  const bool choose_bits = options.morton_bits == MortonBits::Auto && !codes_for_clusters_only;
  const bool counted_now = choose_builder || choose_bits;
  if (bits == 30) count_duplicates(ctx, bvh.keys, false, n, s.counter, !counted_now, &duplicates);
  if (bits == 30 && counted_now) {
    const double fraction = static_cast<double>(duplicates) / n;
    crowded = fraction > options.duplicate_threshold;
    const bool widen = fraction > options.wide_codes_threshold;
    if (choose_bits && widen) {
      // Nearly all primitives share cells: 63-bit codes separate them (Stats reports it). Their
      // order follows from the 30-bit one by sorting each run of equal 30-bit codes
      // (host/stages.hpp), else by a sort from scratch, which costs more (docs/DECISIONS.md).
      bits = 63;
      Buffer& wide = ctx.scratch("63-bit Morton codes");  // becomes bvh.keys: of exact size
      if (wide.capacity != std::max<std::size_t>(std::size_t{n} * sizeof(cl_ulong), 16)) {
        ctx.pool()->give(wide);
      }
      const Refine63 refined = refine_morton63(
          ctx, s.mesh, s.bounds, bvh.keys, wide, bvh.order,
          {ctx.scratch("63-bit Morton codes by triangle"), s.values_unsorted, s.counter},
          options.local_size);
      extra_codes_ms = refined.codes_ms;
      extra_sort_ms = refined.sort_ms;
      if (refined.ok) {
        std::swap(bvh.keys, wide);
      } else {
        const ContextImpl::Mark r0 = ctx.marker();
        compute_morton(ctx, s.mesh, s.bounds, bits, bvh.keys, bvh.order, options.local_size);
        const ContextImpl::Mark r1 = ctx.marker();
        sorter.sort(ctx, bvh.keys, bvh.order, n, 64, bits);
        const ContextImpl::Mark r2 = ctx.marker();
        ctx.finish("re-sorting with 63-bit Morton codes");
        extra_codes_ms += ContextImpl::elapsed_ms(r0, r1);
        extra_sort_ms += ContextImpl::elapsed_ms(r1, r2);
      }
    }
  }
  bvh.stats.morton_bits = bits;

  // Builder::Auto (the rule: clbvh.hpp; its measurements: docs/DECISIONS.md): HLBVH for
  // scenes whose primitives crowd into few cells of the 30-bit grid (detail concentrated in a
  // large box), Apetrei for the evenly spread ones. Forced 63-bit codes measure nothing.
  const Builder builder = options.builder != Builder::Auto ? options.builder
                          : few_rays                       ? Builder::Implicit
                          : crowded                        ? Builder::Hlbvh
                                                           : Builder::Apetrei;
  bvh.stats.builder = builder;

  if (builder == Builder::Implicit) {
    bvh.implicit_quantize = options.implicit.quantize;
    bvh.stats.stages.build_ms = build_implicit(ctx, bvh, s, options.implicit.leaf_size);
    ctx.pool()->give(bvh.keys);  // the implicit tree's refit needs only the order
  } else if (builder == Builder::Hlbvh) {
    const HlbvhTimes times = build_hlbvh(ctx, bvh, s, options);  // blocking: the build is done
    bvh.stats.stages.build_ms = times.bottom_ms;
    bvh.stats.stages.top_ms = times.top_ms;
  } else {
    const ContextImpl::Mark t5 = ctx.marker();
    run_apetrei(ctx, bvh, s, false);
    const ContextImpl::Mark t6 = ctx.marker();
    ctx.read(s.info, &bvh.info, sizeof(BuildInfo), "build info");  // blocking: the build is done
    bvh.stats.stages.build_ms = ContextImpl::elapsed_ms(t5, t6);
  }

  // Every builder ends with a blocking read, after which a deferred count is in too.
  bvh.stats.duplicate_codes = duplicates;
  bvh.stats.stages.upload_ms = ContextImpl::elapsed_ms(t0, t1);
  bvh.stats.stages.bounds_ms = ContextImpl::elapsed_ms(t1, t2);
  bvh.stats.stages.codes_ms = ContextImpl::elapsed_ms(t2, t3) + extra_codes_ms;
  bvh.stats.stages.sort_ms = ContextImpl::elapsed_ms(t3, t4) + extra_sort_ms;
  bvh.stats.stages.collapse_ms = 0.0;
  // lib/stackless.cpp: the key -> node hash of Traversal::Stackless (an implicit tree's keys
  // are its node indices: no hash), now where Stackless is the device's Auto traversal or the
  // caller asks, else on the first Stackless query.
  if (!bvh.implicit) {
    plan_stackless_hash(ctx, bvh,
                        options.stackless.hash_at_build ||
                            resolve_traversal(ctx, Traversal::Auto) == Traversal::Stackless);
  }
  finish_stats(bvh);
  bvh.stats.build_ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
  return result;
}

void refit(Context& context, Bvh& result, std::span<const glm::vec3> vertices) {
  using namespace detail;
  ContextImpl& ctx = context.impl();
  BvhImpl& bvh = result.impl();
  bvh.check_owner(ctx, "refit");
  const ExplicitLocal named(ctx, "BuildOptions::local_size", bvh.local_size);
  if (vertices.size() != bvh.vertex_count) {
    throw Error("refit: the BVH was built over " + std::to_string(bvh.vertex_count) +
                " vertices but " + std::to_string(vertices.size()) + " were given");
  }
  if (bvh.prim_count == 0) {
    validate_vertices(vertices, "refit");
    return;
  }
  // As in build(): the device copies while the host checks the vertices.
  const DrainOnUnwind drain(ctx);
  BuildScratch s = build_scratch(ctx);
  upload_mesh(ctx, vertices, bvh.triangles, s.mesh);
  validate_vertices(vertices, "refit");
  compute_bounds(ctx, s.mesh, s.partials, s.bounds);
  if (bvh.implicit) {
    refit_implicit(ctx, bvh, s);
  } else if (bvh.cluster_count > 1) {
    refit_hlbvh(ctx, bvh, s);
  } else {
    run_apetrei(ctx, bvh, s, true);
    ctx.read(s.info, &bvh.info, sizeof(BuildInfo), "build info");
  }
  finish_stats(bvh);
}

}  // namespace clbvh
