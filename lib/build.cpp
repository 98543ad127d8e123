// build() and refit(): the pipeline upload -> bounds -> Morton codes -> radix sort -> the choice
// of builder and code width -> the builder (Apetrei, lib/apetrei.cpp; HLBVH, lib/hlbvh.cpp;
// Implicit, lib/implicit.cpp) -> the stackless hash (lib/stackless.cpp) -> Stats, all enqueued
// on the context's in-order queue with one host synchronisation at the end (two when Auto
// Morton bits must count duplicates first; HLBVH adds one for the cluster count and one per
// batch of top levels). refit() is one dispatch over the tree kind (host/bvh_impl.hpp).
#include "lib/build.hpp"

#include <chrono>
#include <memory>
#include <sstream>
#include <string>
#include <utility>
#include <variant>

#include "host/bvh_impl.hpp"
#include "lib/workspace.hpp"

namespace clbvh {
namespace detail {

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

// Values outside an enum (a cast, memory from elsewhere) would take some default branch.
void check_enum(int value, int last, const char* name) {
  if (value < 0 || value > last) {
    throw Error(ErrorKind::InvalidArgument,
                std::string("build: BuildOptions::") + name + " " + std::to_string(value) +
                    " is not one of the enum's values",
                std::string("BuildOptions::") + name, std::to_string(value),
                "[0, " + std::to_string(last) + "]");
  }
}

// The checks of build() that need no device, before any work (the rest of validate() runs
// beside the upload).
void check_build_options(const Mesh& mesh, const BuildOptions& options) {
  validate_size(mesh, "build: mesh");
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
  const unsigned width = options.width;
  if (width != 0 && width != 2 && width != 4 && width != 8) {
    throw Error(
        ErrorKind::InvalidArgument,
        "build: BuildOptions::width must be 0 (Auto), 2, 4 or 8, not " + std::to_string(width),
        "BuildOptions::width", std::to_string(width), "0, 2, 4 or 8");
  }
  if (width > 2 && options.builder == Builder::Implicit) {
    throw Error(ErrorKind::InvalidArgument,
                "build: Builder::Implicit makes binary trees (its layout is the point): "
                "BuildOptions::width must be 0 or 2 with it, not " +
                    std::to_string(width),
                "BuildOptions::width", std::to_string(width), "0 or 2 with Builder::Implicit");
  }
  if (options.wide.compress && width != 0 && width != 8) {
    throw Error(ErrorKind::InvalidArgument,
                "build: BuildOptions::wide.compress stores 8-wide nodes: BuildOptions::width must "
                "be 0 or 8 with it, not " +
                    std::to_string(width),
                "BuildOptions::width", std::to_string(width), "0 or 8 with wide.compress");
  }
  if (options.wide.compress && options.builder == Builder::Implicit) {
    throw Error(ErrorKind::InvalidArgument,
                "build: BuildOptions::wide.compress needs a wide tree, which Builder::Implicit "
                "does not make",
                "BuildOptions::wide.compress", "true", "false with Builder::Implicit");
  }
  if (width > 2 && mesh.triangles.size() > CLBVH_WIDE_MAX_PRIMS) {
    throw Error(ErrorKind::InvalidArgument,
                "build: a wide tree (BuildOptions::width " + std::to_string(width) +
                    ") holds at most " + std::to_string(CLBVH_WIDE_MAX_PRIMS) + " triangles, not " +
                    std::to_string(mesh.triangles.size()) + "; build with width 2",
                "BuildOptions::width", std::to_string(width), "2 above that size");
  }
  if (options.wide.compress && mesh.triangles.size() > CLBVH_WIDE_MAX_PRIMS) {
    throw Error(ErrorKind::InvalidArgument,
                "build: BuildOptions::wide.compress needs an 8-wide tree, which holds at most " +
                    std::to_string(CLBVH_WIDE_MAX_PRIMS) + " triangles, not " +
                    std::to_string(mesh.triangles.size()),
                "BuildOptions::wide.compress", "true", "false above that size");
  }
  if (options.hlbvh.top_bins < 2 || options.hlbvh.top_bins > kMaxTopBins) {
    throw Error(ErrorKind::InvalidArgument,
                "build: BuildOptions::hlbvh.top_bins must lie in [2, " +
                    std::to_string(kMaxTopBins) + "], not " +
                    std::to_string(options.hlbvh.top_bins),
                "BuildOptions::hlbvh.top_bins", std::to_string(options.hlbvh.top_bins),
                "[2, " + std::to_string(kMaxTopBins) + "]");
  }
}

// The checks of build() against the device.
void check_build_device(const ContextImpl& ctx, const Mesh& mesh, const BuildOptions& options) {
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
}

// What every tree has, before any work.
void start_tree(const ContextImpl& ctx, const Mesh& mesh, const BuildOptions& options,
                BvhImpl& bvh) {
  bvh.owner_pool = ctx.pool();
  bvh.prim_count = static_cast<std::uint32_t>(mesh.triangles.size());
  bvh.vertex_count = static_cast<std::uint32_t>(mesh.vertices.size());
  bvh.max_leaf_size = std::max(1u, options.max_leaf_size);
  bvh.local_size = options.local_size;
  bvh.stats.triangles = bvh.prim_count;
  bvh.stats.builder = options.builder == Builder::Auto ? Builder::Apetrei : options.builder;
  bvh.stats.hlbvh.cluster_count = mesh.triangles.empty() ? 0 : 1;
  bvh.stats.morton_bits = options.morton_bits == MortonBits::Bits63 ? 63 : 30;
  bvh.info.root = CLBVH_INVALID;
  bvh.stats.width = options.width == 4 || options.width == 8 ? options.width : 2;
  // A wide tree has no Binder-Keller hash, an empty one too (build() returns before the hash).
  bvh.stats.stackless.fallback = bvh.stats.width > 2;
}

// The sorted Morton codes on their way to the builder; keys not moved into a tree (an
// exception before the builder took them) go back to the pool.
struct Codes {
  explicit Codes(std::shared_ptr<BufferPool> p) : pool(std::move(p)) {}
  Codes(const Codes&) = delete;
  Codes& operator=(const Codes&) = delete;
  ~Codes() { pool->give(keys); }

  std::shared_ptr<BufferPool> pool;
  Buffer keys;                // sorted; moved into the tree (given back by Implicit)
  unsigned bits = 30;         // 30 or 63
  cl_uint duplicates = 0;     // a deferred count lands here with the builder's last read
  bool crowded = false;       // more than duplicate_threshold of the 30-bit codes repeat
  double extra_codes_ms = 0;  // the 63-bit widening's codes
  double extra_sort_ms = 0;   // and its sort
};

// Nearly all primitives share cells: 63-bit codes separate them (Stats reports it). Their
// order follows from the 30-bit one by sorting each run of equal 30-bit codes
// (host/stages.hpp), else by a sort from scratch, which costs more (docs/DECISIONS.md).
void widen_codes(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, const BuildOptions& options,
                 Codes& codes) {
  const std::uint32_t n = bvh.prim_count;
  codes.bits = 63;
  Buffer& wide = ws.codes.wide;  // becomes the tree's keys: of exact size
  if (wide.capacity != std::max<std::size_t>(std::size_t{n} * sizeof(cl_ulong), 16)) {
    ctx.pool()->give(wide);
  }
  const Refine63 refined = refine_morton63(
      ctx, ws.mesh, ws.bounds.bounds, codes.keys, wide, bvh.order,
      {ws.codes.wide_by_triangle, ws.codes.values_unsorted, ws.codes.counter}, options.local_size);
  codes.extra_codes_ms = refined.codes_ms;
  codes.extra_sort_ms = refined.sort_ms;
  if (refined.ok) {
    std::swap(codes.keys, wide);
    return;
  }
  const ContextImpl::Mark r0 = ctx.marker();
  compute_morton(ctx, ws.mesh, ws.bounds.bounds, 63, codes.keys, bvh.order, options.local_size);
  const ContextImpl::Mark r1 = ctx.marker();
  ws.sorter.sort(ctx, codes.keys, bvh.order, n, 64, 63);
  const ContextImpl::Mark r2 = ctx.marker();
  ctx.finish("re-sorting with 63-bit Morton codes");
  codes.extra_codes_ms += ContextImpl::elapsed_ms(r0, r1);
  codes.extra_sort_ms += ContextImpl::elapsed_ms(r1, r2);
}

// The builder and the code width: counts the duplicate 30-bit codes (now where the choice
// depends on it, else deferred), widens the codes where Auto bits ask, and applies
// Builder::Auto's rule (clbvh.hpp; its measurements: docs/DECISIONS.md): Implicit for few rays
// per build (its cheaper build outweighs its slower trace), HLBVH for scenes whose primitives
// crowd into few cells of the 30-bit grid (detail concentrated in a large box), Apetrei for the
// evenly spread ones. Forced 63-bit codes measure nothing.
Builder choose_builder(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, const BuildOptions& options,
                       Codes& codes) {
  const std::uint32_t n = bvh.prim_count;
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
  const bool by_count = options.builder == Builder::Auto && !few_rays;
  const bool choose_bits = options.morton_bits == MortonBits::Auto && !codes_for_clusters_only;
  const bool counted_now = by_count || choose_bits;
  if (codes.bits == 30) {
    count_duplicates(ctx, codes.keys, false, n, ws.codes.counter, !counted_now, &codes.duplicates);
  }
  if (codes.bits == 30 && counted_now) {
    const double fraction = static_cast<double>(codes.duplicates) / n;
    codes.crowded = fraction > options.duplicate_threshold;
    if (choose_bits && fraction > options.wide_codes_threshold) {
      widen_codes(ctx, ws, bvh, options, codes);
    }
  }
  // An explicit wide tree needs an explicit builder's binary tree: Auto does not take Implicit.
  const bool binary_ok = (options.width == 0 || options.width == 2) && !options.wide.compress;
  return options.builder != Builder::Auto ? options.builder
         : few_rays && binary_ok          ? Builder::Implicit
         : codes.crowded                  ? Builder::Hlbvh
                                          : Builder::Apetrei;
}

// The builder over the sorted codes: bvh.tree, bvh.info and the builder's stage times. Every
// builder ends with a blocking read.
void run_builder(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Builder builder, Buffer keys,
                 const BuildOptions& options) {
  Bvh::Stats::Stages& stages = bvh.stats.stages;
  if (builder == Builder::Implicit) {
    stages.build_ms = build_implicit(ctx, ws, bvh, options.implicit);
    ctx.pool()->give(keys);  // the implicit tree's refit needs only the order
  } else if (builder == Builder::Hlbvh) {
    const HlbvhTimes times = build_hlbvh(ctx, ws, bvh, std::move(keys), options);
    stages.build_ms = times.bottom_ms;
    stages.top_ms = times.top_ms;
  } else {
    stages.build_ms = build_apetrei(ctx, ws, bvh, std::move(keys));
  }
}

// BuildOptions::width resolved for `builder`: Implicit trees are binary; Auto takes 8 for
// wide.compress, else the tuning file's "bvh_width" for the device, else default_width, and 2
// above the wide trees' size limit.
std::uint32_t resolve_width(const ContextImpl& ctx, const BuildOptions& options, Builder builder,
                            std::uint32_t n) {
  if (builder == Builder::Implicit) return 2;
  if (options.width != 0) return options.width;
  if (n > CLBVH_WIDE_MAX_PRIMS) return 2;
  if (options.wide.compress) return 8;
  // A caller who asks for the Binder-Keller hash at build will trace Stackless: binary.
  if (options.stackless.hash_at_build) return 2;
  // Mesa's llvmpipe (a loop limit; built for small scenes only) runs the collapse's many
  // launches and the wide kernels' compiles slowly: its default stays binary.
  if (ctx.loop_limit() != SIZE_MAX) return 2;
  const auto& sizes = ctx.tuning().sizes;
  if (const auto it = sizes.find(std::string_view(kWidthTuningKey)); it != sizes.end()) {
    return static_cast<std::uint32_t>(it->second);
  }
  return default_width(ctx);
}

void finish_stats(BvhImpl& bvh) {
  bvh.stats.nodes = bvh.info.inner_nodes;
  bvh.stats.leaves = bvh.info.leaves;
  bvh.stats.depth = bvh.info.depth;
  bvh.stats.sah_cost = bvh.info.sah_cost;
  const WideTree* wide = bvh.wide();
  bvh.stats.wide.compressed = wide != nullptr && wide->compressed;
  bvh.stats.bytes = bvh.device_bytes();
  mirror_deprecated(bvh.stats);
}

double ms_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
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
  const auto start = std::chrono::steady_clock::now();
  const BuildOptions options = resolve_options(given);
  check_build_options(mesh, options);
  ContextImpl& ctx = context.impl();
  check_build_device(ctx, mesh, options);
  const ExplicitLocal named(ctx, "BuildOptions::local_size", options.local_size);
  Bvh result;
  BvhImpl& bvh = result.impl();
  start_tree(ctx, mesh, options, bvh);
  const std::uint32_t n = bvh.prim_count;
  if (n == 0) {
    validate(mesh, "build: mesh");
    finish_stats(bvh);
    bvh.stats.build_ms = ms_since(start);
    return result;
  }

  Workspace& ws = workspace(ctx);
  // The device copies the mesh while the host validates it (and copies the triangles below,
  // docs/DECISIONS.md): no kernel is enqueued before validate() returns, and an exception from
  // here on waits for the queue, so that the copies never read a mesh the caller has freed (nor
  // write a count into `codes`, declared first so that it outlives the wait).
  Codes codes(ctx.pool());
  const DrainOnUnwind drain(ctx);
  const ContextImpl::Mark t0 = ctx.marker();
  upload_mesh(ctx, mesh.vertices, mesh.triangles, ws.mesh);
  const ContextImpl::Mark t1 = ctx.marker();
  validate(mesh, "build: mesh");
  compute_bounds(ctx, ws.mesh, ws.bounds.partials, ws.bounds.bounds);
  const ContextImpl::Mark t2 = ctx.marker();
  codes.bits = bvh.stats.morton_bits;
  compute_morton(ctx, ws.mesh, ws.bounds.bounds, codes.bits, codes.keys, bvh.order,
                 options.local_size);
  const ContextImpl::Mark t3 = ctx.marker();
  ws.sorter.sort(ctx, codes.keys, bvh.order, n, codes.bits == 63 ? 64 : 32, codes.bits);
  const ContextImpl::Mark t4 = ctx.marker();
  bvh.triangles = mesh.triangles;  // for refit, while the device sorts
  const Builder builder = choose_builder(ctx, ws, bvh, options, codes);
  bvh.stats.morton_bits = codes.bits;
  bvh.stats.builder = builder;
  const std::uint32_t width = resolve_width(ctx, options, builder, n);
  bvh.stats.width = width;
  // The binary builder's SAH collapse makes the wide tree's leaves: at most `width` each.
  // Its leaves' triangles are tested `width` at a time (leaf_sah_cost, kernels/build/shared.h).
  if (width > 2) {
    bvh.max_leaf_size = std::min(bvh.max_leaf_size, width);
    bvh.leaf_lanes = width;
  }
  run_builder(ctx, ws, bvh, builder, std::move(codes.keys), options);
  const double collapse_ms =
      width > 2 ? build_wide(ctx, ws, bvh, width, options.wide.compress) : 0.0;
  // A wide tree has no Binder-Keller hash: Stackless runs its stack kernel (trace/wide.cl).
  bvh.stats.stackless.fallback = width > 2;

  // After the builder's blocking read a deferred duplicate count is in too.
  bvh.stats.duplicate_codes = codes.duplicates;
  Bvh::Stats::Stages& stages = bvh.stats.stages;
  stages.upload_ms = ContextImpl::elapsed_ms(t0, t1);
  stages.bounds_ms = ContextImpl::elapsed_ms(t1, t2);
  stages.codes_ms = ContextImpl::elapsed_ms(t2, t3) + codes.extra_codes_ms;
  stages.sort_ms = ContextImpl::elapsed_ms(t3, t4) + codes.extra_sort_ms;
  stages.collapse_ms = collapse_ms;
  // The key -> node hash of Traversal::Stackless (an implicit tree's keys are its node indices:
  // no hash), now where Stackless is the device's Auto traversal or the caller asks, else on
  // the first Stackless query.
  if (bvh.binary() != nullptr) {
    plan_stackless_hash(ctx, ws, bvh,
                        options.stackless.hash_at_build ||
                            resolve_traversal(ctx, Traversal::Auto) == Traversal::Stackless);
  }
  finish_stats(bvh);
  bvh.stats.build_ms = ms_since(start);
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
  Workspace& ws = workspace(ctx);
  upload_mesh(ctx, vertices, bvh.triangles, ws.mesh);
  validate_vertices(vertices, "refit");
  compute_bounds(ctx, ws.mesh, ws.bounds.partials, ws.bounds.bounds);
  std::visit(Overloaded{[](EmptyTree&) {},  // no triangles: returned above
                        [&](RadixTree& tree) { refit_apetrei(ctx, ws, bvh, tree); },
                        [&](HlbvhTree& tree) { refit_hlbvh(ctx, ws, bvh, tree); },
                        [&](ImplicitTree& tree) { refit_implicit(ctx, ws, bvh, tree); },
                        [&](WideTree& tree) { refit_wide(ctx, ws, bvh, tree); }},
             bvh.tree);
  finish_stats(bvh);
}

}  // namespace clbvh
