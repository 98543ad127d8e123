// trace() and occluded(): one launch path (run_traversal) for every traversal of every tree
// kind. Each traversal only provides a launch plan (TraversalPlan): the stack kernel over a
// binary tree (binary or 4-wide visit, kernels/trace/stack.cl; ray packets,
// kernels/trace/packet.cl), the Binder-Keller stackless kernel with the tree's hash
// (kernels/trace/stackless.cl, lib/stackless.cpp), and the stack and stackless kernels of the
// implicit tree (kernels/trace/implicit_stack.cl, implicit_stackless.cl). The path: one upload
// of the rays, one launch, one read of the status word (kernels with a stack) and one of the
// results (and of the counters); every buffer is the workspace's (TraceScratch), reused across
// calls.
#include "lib/trace.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <limits>
#include <string>
#include <utility>
#include <variant>

#include "host/bvh_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/workspace.hpp"

namespace clbvh {
namespace detail {
namespace {

static_assert(sizeof(Hit) == 16 && offsetof(Hit, t) == 0 && offsetof(Hit, u) == 4 &&
                  offsetof(Hit, v) == 8 && offsetof(Hit, prim) == 12,
              "the kernels write Hit as float4 (t, u, v, prim bits)");
static_assert(sizeof(Ray) == 32 && offsetof(Ray, tmin) == 12 && offsetof(Ray, dir) == 16 &&
                  offsetof(Ray, tmax) == 28,
              "the kernels read Ray as float8 (origin, tmin, dir, tmax)");
static_assert(sizeof(TraversalCounters) == 8, "the kernels write counters as uint2");

// Work-group size when TraceOptions::local_size is 0. PoCL runs a group's work-items as one
// loop, so traversal does not care much there; 64 is two warps / one wavefront on GPUs.
constexpr std::size_t kDefaultLocal = 64;

const char* const kFile = "trace/stack.cl";
const char* const kPacketFile = "trace/packet.cl";

struct Query {
  const char* call;  // "trace" or "occluded", for messages
  bool any;          // any hit (occluded) or closest hit (trace)
};

// The buffers of one query that every traversal kernel takes besides the tree's.
struct QueryBuffers {
  const Buffer& rays;
  cl_uint count;
  const Buffer& out;       // Hit per ray, or uint8_t (occluded) per ray
  const Buffer& status;    // uint: CLBVH_STATUS_STACK_OVERFLOW (kernels with a status word)
  const Buffer* counters;  // TraversalCounters per ray, or null
};

// What a traversal provides to the one launch path (run_traversal): the kernel (looked up by
// the plan) and its name (the tuning key), the work-items, the function that sets every
// argument of the kernel (the query's buffers around the tree's), and for kernels with a stack
// its size and the status word's overflow message (null: the kernel has no status word).
struct TraversalPlan {
  cl::Kernel* kernel = nullptr;
  const char* name = nullptr;
  std::size_t items = 0;
  void (*set_args)(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) = nullptr;
  unsigned stack_size = 0;
  std::string (*overflow)(std::string_view call, const BvhImpl& bvh, unsigned stack_size) = nullptr;
};

// Sets a traversal kernel's arguments `args`, then the per-ray counters where the query asks
// for them: the last argument, which only the kernels' CLBVH_STATS build has.
template <class... Args>
void set_query_args(cl::Kernel& kernel, const QueryBuffers& q, const Args&... args) {
  if (q.counters != nullptr) {
    ContextImpl::set_args(kernel, args..., *q.counters);
  } else {
    ContextImpl::set_args(kernel, args...);
  }
}

std::string with_define(std::string defines, const char* define) {
  if (!defines.empty()) defines += ' ';
  return defines += define;
}

// The stack traversal of a binary tree: the binary visit or the 4-wide visit
// (TraceOptions::stack_width 4) of kernels/trace/stack.cl, or packets of kPacketRays rays
// (use_packets) of kernels/trace/packet.cl.
void set_stack_args(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) {
  const BinaryTree& tree = *bvh.binary();
  const TraceLaunch launch{q.count, bvh.info.root, bvh.info.root_count};
  set_query_args(kernel, q, launch, q.rays, tree.nodes, bvh.tris, bvh.order, q.out, q.status);
}

std::string stack_overflow(std::string_view call, const BvhImpl& bvh, unsigned stack_size) {
  return std::string(call) + ": the traversal stack (" + std::to_string(stack_size) +
         " entries) overflowed on a BVH of depth " + std::to_string(bvh.info.depth) +
         " (an internal error: the stack is sized from the depth)";
}

TraversalPlan plan_stack(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                         const TraceOptions& options, const Query& query, unsigned width) {
  const bool stats = options.counters != nullptr;
  const bool packets = use_packets(ctx, bvh, rays, options);
  // Packets visit as the binary visit does, one push per visit at most.
  const unsigned stack_size = width == 4 && !packets ? stack_size_wide(bvh.info.depth)
                                                     : stack_size_for_depth(bvh.info.depth);
  std::string defines = "-DSTACK_SIZE=" + std::to_string(stack_size);
  const char* name = nullptr;
  if (packets) {
    name = query.any ? "traverse_packet_any" : "traverse_packet_closest";
  } else {
    if (width == 4) defines += " -DCLBVH_STACK_WIDE=1";
    if (stats) defines += " -DCLBVH_STATS=1";
    name = query.any ? "traverse_stack_any" : "traverse_stack_closest";
  }
  cl::Kernel& kernel = ctx.kernel(packets ? kPacketFile : kFile, name, defines);
  return {&kernel,
          name,
          packets ? (rays.size() + kPacketRays - 1) / kPacketRays : rays.size(),
          set_stack_args,
          stack_size,
          stack_overflow};
}

// The stackless traversal of a binary tree with its hash (kernels/trace/stackless.cl,
// lib/stackless.cpp), with the visit of TraceOptions::stack_width as the stack kernel's.
void set_stackless_args(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) {
  const BinaryTree& tree = *bvh.binary();
  const StacklessHash& hash = tree.hash;
  // A leaf root needs no hash: any buffer stands in for it.
  const bool hashed = hash.buckets != 0;
  const Buffer& heads = hashed ? hash.heads : tree.nodes;
  const Buffer& table = hashed ? hash.table : tree.nodes;
  const TraceLaunch launch{q.count, bvh.info.root, bvh.info.root_count};
  const cl_uint buckets = hash.buckets;
  const cl_uint bucket_seed = hash.bucket_seed;
  set_query_args(kernel, q, launch, q.rays, tree.nodes, bvh.tris, bvh.order, heads, table, buckets,
                 bucket_seed, q.out);
}

TraversalPlan plan_stackless(ContextImpl& ctx, std::span<const Ray> rays,
                             const TraceOptions& options, const Query& query) {
  const bool stats = options.counters != nullptr;
  const char* name = query.any ? "traverse_bk_any" : "traverse_bk_closest";
  std::string defines = stats ? "-DCLBVH_STATS=1" : "";
  if (stack_width(ctx, options, query.call) == 4) defines += " -DCLBVH_STACKLESS_WIDE=1";
  cl::Kernel& kernel = ctx.kernel("trace/stackless.cl", name, defines);
  return {&kernel, name, rays.size(), set_stackless_args, 0, nullptr};
}

// The traversals of an implicit tree (lib/implicit.cpp): the stack kernel
// (kernels/trace/implicit_stack.cl, with the binary trees' STACK_SIZE) or the stackless one
// (kernels/trace/implicit_stackless.cl, the node indices as keys: no hash).
// The implicit tree's arguments: its boxes and, where quantised, frames (full precision, the
// kernels never read the frames: any valid buffer will do).
struct ImplicitArgs {
  const Buffer& boxes;
  OibvhShape shape;
  const Buffer& frames;
  OibvhFrames at;
};

ImplicitArgs implicit_args(const BvhImpl& bvh) {
  const ImplicitTree& tree = *bvh.implicit();
  const OibvhShape shape = oibvh_shape(bvh.prim_count, tree.shift);
  return {tree.boxes, shape, tree.quantized ? tree.frames : tree.boxes, oibvh_frames(shape)};
}

void set_implicit_stack_args(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) {
  const ImplicitArgs t = implicit_args(bvh);
  set_query_args(kernel, q, q.rays, q.count, t.boxes, bvh.tris, bvh.order, t.shape, t.frames, t.at,
                 q.out, q.status);
}

void set_implicit_stackless_args(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) {
  const ImplicitArgs t = implicit_args(bvh);
  set_query_args(kernel, q, q.rays, q.count, t.boxes, bvh.tris, bvh.order, t.shape, t.frames, t.at,
                 q.out);
}

std::string implicit_overflow(std::string_view call, const BvhImpl& bvh, unsigned) {
  return std::string(call) + ": the traversal stack overflowed on an implicit tree of depth " +
         std::to_string(bvh.info.depth) + " (an internal error)";
}

TraversalPlan plan_implicit(ContextImpl& ctx, const BvhImpl& bvh, const ImplicitTree& tree,
                            std::span<const Ray> rays, const TraceOptions& options,
                            const Query& query) {
  const bool stats = options.counters != nullptr;
  const bool stack = resolve_traversal(ctx, options.traversal) == Traversal::Stack;
  const unsigned stack_size = stack ? stack_size_for_depth(bvh.info.depth) : 0;
  std::string defines;
  if (stack) defines = "-DSTACK_SIZE=" + std::to_string(stack_size);
  if (stats) defines = with_define(std::move(defines), "-DCLBVH_STATS=1");
  if (tree.quantized) defines = with_define(std::move(defines), "-DCLBVH_OIBVH_QUANTIZED=1");
  const char* name =
      stack ? (query.any ? "traverse_stack_implicit_any" : "traverse_stack_implicit_closest")
            : (query.any ? "traverse_bk_implicit_any" : "traverse_bk_implicit_closest");
  cl::Kernel& kernel =
      ctx.kernel(stack ? "trace/implicit_stack.cl" : "trace/implicit_stackless.cl", name, defines);
  if (stack) {
    return {&kernel, name, rays.size(), set_implicit_stack_args, stack_size, implicit_overflow};
  }
  return {&kernel, name, rays.size(), set_implicit_stackless_args, 0, nullptr};
}

// The traversals of a wide tree, for every Traversal (a wide tree has no Binder-Keller hash:
// Stats::stackless.fallback): one ray per work-item (kernels/trace/wide.cl) or packets of
// kPacketRays rays (kernels/trace/wide_packet.cl) where use_packets says so.
void set_wide_args(cl::Kernel& kernel, const BvhImpl& bvh, const QueryBuffers& q) {
  const WideTree& tree = *bvh.wide();
  const TraceLaunch launch{q.count, 0, 0};
  set_query_args(kernel, q, launch, q.rays, tree.nodes, tree.leaf_tris, bvh.order, q.out, q.status);
}

TraversalPlan plan_wide(ContextImpl& ctx, const BvhImpl& bvh, const WideTree& tree,
                        std::span<const Ray> rays, const TraceOptions& options,
                        const Query& query) {
  const bool packets = use_packets(ctx, bvh, rays, options);
  const unsigned stack_size = stack_size_wide_tree(bvh.info.depth, tree.width);
  std::string defines =
      "-DCLBVH_WIDTH=" + std::to_string(tree.width) + " -DSTACK_SIZE=" + std::to_string(stack_size);
  if (options.counters != nullptr) defines += " -DCLBVH_STATS=1";
  if (tree.compressed) defines += " -DCLBVH_WIDE_COMPRESSED=1";
  const char* name = packets
                         ? (query.any ? "traverse_wide_packet_any" : "traverse_wide_packet_closest")
                         : (query.any ? "traverse_wide_any" : "traverse_wide_closest");
  cl::Kernel& kernel =
      ctx.kernel(packets ? "trace/wide_packet.cl" : "trace/wide.cl", name, defines);
  return {&kernel,
          name,
          packets ? (rays.size() + kPacketRays - 1) / kPacketRays : rays.size(),
          set_wide_args,
          stack_size,
          stack_overflow};
}

// The traversal of the query over the tree's kind: every kernel's plan.
TraversalPlan plan_traversal(ContextImpl& ctx, Workspace& ws, const BvhImpl& bvh,
                             std::span<const Ray> rays, const TraceOptions& options,
                             const Query& query, unsigned width) {
  return std::visit(
      Overloaded{
          [&](const ImplicitTree& tree) {
            return plan_implicit(ctx, bvh, tree, rays, options, query);
          },
          [&](const BinaryTree&) {
            if (resolve_traversal(ctx, options.traversal) == Traversal::Stackless) {
              ensure_stackless_hash(ctx, ws, bvh);
              if (stackless_available(bvh)) return plan_stackless(ctx, rays, options, query);
            }
            return plan_stack(ctx, bvh, rays, options, query, width);
          },
          [&](const WideTree& tree) { return plan_wide(ctx, bvh, tree, rays, options, query); },
          [&](const EmptyTree&) -> TraversalPlan {
            throw Error(std::string(query.call) + ": an empty tree has nothing to traverse " +
                        "(an internal error)");
          }},
      bvh.tree);
}

// The one launch path of every query: the plan of the tree's traversal, one upload of the
// rays, one launch, one read of the status word (kernels with a stack) and one of the results
// (and of the counters where asked). `bvh` is non-empty and `rays` is not; `out_bytes` of
// results go to `out`.
void run_traversal(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                   const TraceOptions& options, const Query& query, void* out,
                   std::size_t out_bytes) {
  const ExplicitLocal named(ctx, "TraceOptions::local_size", options.local_size);
  const unsigned width = stack_width(ctx, options, query.call);  // validated for every tree
  Workspace& ws = workspace(ctx);
  const TraversalPlan plan = plan_traversal(ctx, ws, bvh, rays, options, query, width);
  cl::Kernel& kernel = *plan.kernel;
  const std::size_t local = traversal_local(ctx, kernel, options, plan.name, query.call);

  TraceScratch& s = ws.trace;
  Buffer& out_buffer = query.any ? s.occluded : s.hits;
  const char* out_name = query.any ? "occluded flags" : "hits";
  const bool stats = options.counters != nullptr;
  upload_rays(ctx, s.rays, rays);
  ctx.ensure(out_buffer, out_bytes, out_name);
  const cl_uint zero = 0;
  if (plan.overflow != nullptr) {
    ctx.ensure(s.status, sizeof zero, "traversal status");
    ctx.write(s.status, &zero, sizeof zero, "traversal status");
  }
  if (stats) ctx.ensure(s.counters, rays.size() * sizeof(TraversalCounters), "traversal counters");
  plan.set_args(kernel, bvh,
                {s.rays, static_cast<cl_uint>(rays.size()), out_buffer, s.status,
                 stats ? &s.counters : nullptr});
  ctx.launch(kernel, plan.items, local);

  if (plan.overflow != nullptr) {
    cl_uint flags = 0;
    ctx.read(s.status, &flags, sizeof flags, "traversal status");  // blocking: the kernel is done
    if ((flags & CLBVH_STATUS_STACK_OVERFLOW) != 0) {
      throw Error(plan.overflow(query.call, bvh, plan.stack_size));
    }
  }
  ctx.read(out_buffer, out, out_bytes, out_name);  // blocking where no status read came first
  if (stats) {
    options.counters->resize(rays.size());
    ctx.read(s.counters, options.counters->data(), rays.size() * sizeof(TraversalCounters),
             "traversal counters");
  }
}

// The checks every query makes before any work. Returns false when there is nothing to launch
// (no rays, or an empty BVH); the caller's result is then already right.
bool prepare(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
             const TraceOptions& options, const Query& query) {
  bvh.check_owner(ctx, query.call);
  // Values outside an enum (a cast, memory from elsewhere) would take some default branch.
  const auto check_enum = [&](int value, int last, const char* name) {
    if (value < 0 || value > last) {
      throw Error(ErrorKind::InvalidArgument,
                  std::string(query.call) + ": TraceOptions::" + name + " " +
                      std::to_string(value) + " is not one of the enum's values",
                  std::string("TraceOptions::") + name, std::to_string(value),
                  "[0, " + std::to_string(last) + "]");
    }
  };
  check_enum(static_cast<int>(options.traversal), static_cast<int>(Traversal::Stackless),
             "traversal");
  check_enum(static_cast<int>(options.packets), static_cast<int>(Packets::On), "packets");
  stack_width(ctx, options, query.call);
  check_explicit_local(ctx, options.local_size, query.call, "TraceOptions::local_size");
  if (rays.size() > std::numeric_limits<cl_uint>::max()) {
    throw Error(std::string(query.call) + ": " + std::to_string(rays.size()) +
                " rays exceed the 2^32 - 1 one call can trace; split them");
  }
  if (rays.empty() || bvh.prim_count == 0) {
    if (options.counters != nullptr) options.counters->assign(rays.size(), TraversalCounters{});
    return false;
  }
  return true;
}

// The output span of trace_into / occluded_into holds one entry per ray.
void check_output(const Query& query, std::size_t rays, std::size_t out) {
  if (rays != out) {
    throw Error(std::string(query.call) + "_into: " + std::to_string(rays) + " rays but room for " +
                std::to_string(out) + " results; the output must hold one per ray");
  }
}

}  // namespace

std::size_t traversal_local(ContextImpl& ctx, cl::Kernel& kernel, const TraceOptions& options,
                            std::string_view key, std::string_view call) {
  const ContextImpl::LaunchLimit& limit = ctx.launch_limit(kernel);
  const std::size_t max = limit.max_local;
  if (options.local_size == 0) {
    return ctx.local_size(kernel, key, std::max<std::size_t>(1, std::min(kDefaultLocal, max)),
                          true);
  }
  if (options.local_size > max) {
    throw Error(
        ErrorKind::DeviceLimit,
        std::string(call) + ": TraceOptions::local_size " + std::to_string(options.local_size) +
            " exceeds the largest work-group " + kernel_name(kernel) + " allows on " +
            ctx.device_name() + " (" + std::to_string(max) + ", " + limit.reason + ")",
        "TraceOptions::local_size", std::to_string(options.local_size), std::to_string(max));
  }
  return options.local_size;
}

unsigned stack_size_for_depth(std::uint32_t depth) {
  return depth < 64 ? 64u : static_cast<unsigned>(round_up(depth, 32));
}

unsigned stack_size_wide(std::uint32_t depth) {
  const std::uint64_t bound = 3 * ((std::uint64_t{depth} + 1) / 2);
  return bound <= 64 ? 64u : static_cast<unsigned>(round_up(bound, 32));
}

unsigned stack_size_wide_tree(std::uint32_t depth, std::uint32_t width) {
  const std::uint64_t bound = std::uint64_t{width - 1} * depth;
  return bound <= 64 ? 64u : static_cast<unsigned>(round_up(bound, 32));
}

bool coherent_rays(std::span<const Ray> rays, double diagonal) {
  const std::size_t packets = (rays.size() + kPacketRays - 1) / kPacketRays;
  const std::size_t samples = std::min<std::size_t>(packets, 256);
  std::size_t considered = 0;
  std::size_t coherent = 0;
  for (std::size_t k = 0; k < samples; ++k) {
    // Packets at golden-ratio steps through the query: an even stride could fall on the same
    // image column every time (the first pixels of each row of camera rays, say).
    const double at = std::fmod(0.5 + 0.6180339887498949 * static_cast<double>(k), 1.0);
    const std::size_t packet =
        std::min(packets - 1, static_cast<std::size_t>(at * static_cast<double>(packets)));
    const std::size_t first = packet * kPacketRays;
    const std::size_t last = std::min(first + kPacketRays, rays.size());
    glm::dvec3 origin_lo(std::numeric_limits<double>::infinity()), origin_hi(-origin_lo);
    glm::dvec3 end_lo = origin_lo, end_hi = origin_hi;
    std::size_t valid = 0;
    for (std::size_t i = first; i < last; ++i) {
      const Ray& ray = rays[i];
      if (ref::is_degenerate(ray)) continue;
      const glm::dvec3 o(ray.origin);
      const glm::dvec3 d(ray.dir);
      // In double: a scene of extent 1e30 has a diagonal near FLT_MAX, its rays' ends too.
      const glm::dvec3 end = o + d * (std::min<double>(ray.tmax, diagonal) / glm::length(d));
      origin_lo = glm::min(origin_lo, o);
      origin_hi = glm::max(origin_hi, o);
      end_lo = glm::min(end_lo, end);
      end_hi = glm::max(end_hi, end);
      ++valid;
    }
    // A packet of fewer than two valid rays (e.g. shadow or diffuse rays of camera rays that
    // missed) says nothing either way.
    if (valid < 2) continue;
    ++considered;
    coherent += glm::length(origin_hi - origin_lo) <= diagonal / 16 &&
                glm::length(end_hi - end_lo) <= diagonal / 4;
  }
  return 2 * coherent >= considered;
}

bool use_packets(const ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                 const TraceOptions& options) {
  if (options.counters != nullptr || bvh.implicit() != nullptr) return false;
  switch (options.packets) {
    case Packets::Off:
      return false;
    case Packets::On:
      return true;
    case Packets::Auto:
      break;
  }
  if (!ctx.cpu_shape()) return false;
  const glm::dvec3 extent =
      glm::dvec3(bvh.info.root_hi[0], bvh.info.root_hi[1], bvh.info.root_hi[2]) -
      glm::dvec3(bvh.info.root_lo[0], bvh.info.root_lo[1], bvh.info.root_lo[2]);
  return coherent_rays(rays, glm::length(extent));
}

std::vector<Ray> effective_rays(std::span<const Ray> rays, bool denormals) {
  std::vector<Ray> out(rays.begin(), rays.end());
  if (denormals) return out;
  auto flush = [](float& x) {
    if (std::fpclassify(x) == FP_SUBNORMAL) x = std::copysign(0.0f, x);
  };
  for (Ray& r : out) {
    for (int a = 0; a < 3; ++a) flush(r.origin[a]), flush(r.dir[a]);
    flush(r.tmin);
    flush(r.tmax);
  }
  return out;
}

void upload_rays(ContextImpl& ctx, Buffer& buffer, std::span<const Ray> rays) {
  if (ctx.limits().denormals) {
    ctx.upload(buffer, rays, "rays");
    return;
  }
  const std::vector<Ray> flushed = effective_rays(rays, false);
  ctx.upload(buffer, std::span<const Ray>(flushed), "rays");
}

Traversal resolve_traversal(const ContextImpl& ctx, Traversal traversal) {
  if (traversal != Traversal::Auto) return traversal;
  return ctx.cpu_shape() ? Traversal::Stack : Traversal::Stackless;
}

unsigned stack_width(const ContextImpl& ctx, const TraceOptions& options, std::string_view call) {
  if (options.stack_width == 0) return ctx.cpu_shape() ? 4u : 2u;
  if (options.stack_width != 2 && options.stack_width != 4) {
    throw Error(ErrorKind::InvalidArgument,
                std::string(call) + ": TraceOptions::stack_width " +
                    std::to_string(options.stack_width) + " is not 0, 2 or 4",
                "TraceOptions::stack_width", std::to_string(options.stack_width), "0, 2 or 4");
  }
  return options.stack_width;
}

}  // namespace detail

void trace_into(Context& context, const Bvh& bvh, std::span<const Ray> rays, std::span<Hit> out,
                const TraceOptions& options) {
  using namespace detail;
  const Query query{"trace", false};
  check_output(query, rays.size(), out.size());
  ContextImpl& ctx = context.impl();
  // An empty BVH misses everything: the oracle's miss record for every ray.
  std::fill(out.begin(), out.end(), ref::kNoHit);
  if (!prepare(ctx, bvh.impl(), rays, options, query)) return;
  run_traversal(ctx, bvh.impl(), rays, options, query, out.data(), out.size_bytes());
}

void occluded_into(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                   std::span<std::uint8_t> out, const TraceOptions& options) {
  using namespace detail;
  const Query query{"occluded", true};
  check_output(query, rays.size(), out.size());
  ContextImpl& ctx = context.impl();
  std::fill(out.begin(), out.end(), std::uint8_t{0});
  if (!prepare(ctx, bvh.impl(), rays, options, query)) return;
  run_traversal(ctx, bvh.impl(), rays, options, query, out.data(), out.size_bytes());
}

std::vector<Hit> trace(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                       const TraceOptions& options) {
  std::vector<Hit> hits(rays.size());
  trace_into(context, bvh, rays, hits, options);
  return hits;
}

std::vector<std::uint8_t> occluded(Context& context, const Bvh& bvh, std::span<const Ray> rays,
                                   const TraceOptions& options) {
  std::vector<std::uint8_t> result(rays.size());
  occluded_into(context, bvh, rays, result, options);
  return result;
}

}  // namespace clbvh
