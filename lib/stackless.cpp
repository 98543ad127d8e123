// The Binder-Keller stackless traversal (kernels/traverse_bk.cl): the key -> node perfect hash
// built at the end of build(), and the dispatch of its traversal kernels.
//
// Hash build, all on the context's in-order queue (kernels/traverse_bk.cl has the details):
//   1. the keys, by a top-down walk split over 2^L work-items, each hashed key put into its
//      bucket with atomic_inc; 2. a three-kernel scan of the bucket sizes and of their squares
//      (table bases), then one blocking read of the totals; 3. the keys scattered into bucket
//      order and one work-item per bucket searching its seed, then one blocking read of the
//      status. A failed attempt (a bucket above CLBVH_BK_MAX_BUCKET keys, a bucket without a
//      seed, a table above 4 slots per key; none is expected) starts again from the bucket pass
//      with the next bucket seed; after kAttempts failures, or when the walk does not reach
//      exactly the tree's internal nodes within its depth, the tree falls back to the stack
//      kernel.
#include "lib/stackless.hpp"

#include <algorithm>
#include <bit>
#include <limits>
#include <string>

#include "lib/build.hpp"
#include "lib/trace.hpp"

namespace clbvh::detail {
namespace {

const char* const kFile = "traverse_bk.cl";

// Buckets per work-item of the bucket scan: BK_SCAN_BLOCK in traverse_bk.cl.
constexpr std::size_t kScanBlock = 256;
// Bucket seeds tried before the fallback.
constexpr std::uint32_t kAttempts = 8;
// Status bits that no other bucket seed can cure.
constexpr cl_uint kFatal = CLBVH_STATUS_BK_TOO_DEEP;

// A wanted work-group size, lowered to what the kernel allows on this device.
std::size_t fit_local(ContextImpl& ctx, cl::Kernel& kernel, std::size_t local) {
  cl_int code = CL_SUCCESS;
  const std::size_t max = kernel.getWorkGroupInfo<CL_KERNEL_WORK_GROUP_SIZE>(ctx.device(), &code);
  check(code, "clGetKernelWorkGroupInfo", "reading the work-group limit of " + kernel_name(kernel));
  return std::max<std::size_t>(1, std::min(local, max));
}

// A hash-build kernel's size: BuildOptions::local_size when given, else the tuned one.
std::size_t hash_local(ContextImpl& ctx, const BvhImpl& bvh, cl::Kernel& kernel,
                       std::string_view key, std::size_t local) {
  const std::size_t fitted = fit_local(ctx, kernel, local);
  return bvh.local_size != 0 ? fitted : ctx.local_size(kernel, key, fitted, true);
}

void fill_invalid(ContextImpl& ctx, Buffer& buffer, std::size_t bytes, const char* what) {
  const cl_uint invalid = CLBVH_INVALID;
  check(ctx.queue().enqueueFillBuffer(buffer.mem, invalid, 0, bytes), "clEnqueueFillBuffer",
        std::string("initialising ") + what);
}

void fill_zero(ContextImpl& ctx, Buffer& buffer, std::size_t bytes, const char* what) {
  const cl_uint zero = 0;
  check(ctx.queue().enqueueFillBuffer(buffer.mem, zero, 0, bytes), "clEnqueueFillBuffer",
        std::string("initialising ") + what);
}

// The context's scratch buffers of the hash build.
struct HashScratch {
  Buffer& keys;          // ulong per node slot: its key if hashed, else 0
  Buffer& ranks;         // uint per node slot: a hashed node's rank in its bucket
  Buffer& counts;        // uint per bucket: keys in it
  Buffer& sums;          // ulong2 per block of buckets: keys and slots, then their prefix sums
  Buffer& offsets;       // uint per bucket: first position of its keys in bucket order
  Buffer& bucket_keys;   // ulong per key, in bucket order
  Buffer& bucket_nodes;  // uint per key, in bucket order
  Buffer& report;        // BkHashReport
};

HashScratch hash_scratch(ContextImpl& ctx) {
  return {ctx.scratch("bk keys"),           ctx.scratch("bk ranks"),
          ctx.scratch("bk bucket counts"),  ctx.scratch("bk bucket sums"),
          ctx.scratch("bk bucket offsets"), ctx.scratch("bk bucket keys"),
          ctx.scratch("bk bucket nodes"),   ctx.scratch("bk report")};
}

// Enqueues the scan of the bucket counts (heads, offsets and the report's totals) and reads
// the report (blocking).
BkHashReport scan_buckets(ContextImpl& ctx, BvhImpl& bvh, HashScratch& s, std::size_t local) {
  const std::uint32_t buckets = bvh.bk_buckets;
  const std::size_t blocks = (buckets + kScanBlock - 1) / kScanBlock;
  cl::Kernel& reduce = ctx.kernel(kFile, "traverse_bk_scan_reduce");
  ContextImpl::set_args(reduce, s.counts, cl_uint{buckets}, s.sums);
  ctx.launch(reduce, blocks, hash_local(ctx, bvh, reduce, "traverse_bk_scan_reduce", local));
  cl::Kernel& top = ctx.kernel(kFile, "traverse_bk_scan_top");
  const std::size_t top_local =
      ctx.local_size(top, "traverse_bk_scan_top", fit_local(ctx, top, 256));
  ContextImpl::set_args(top, s.sums, static_cast<cl_uint>(blocks), s.report,
                        cl::Local(top_local * 2 * sizeof(cl_ulong)));
  ctx.launch(top, top_local, top_local);
  cl::Kernel& apply = ctx.kernel(kFile, "traverse_bk_scan_apply");
  ContextImpl::set_args(apply, s.counts, cl_uint{buckets}, s.sums, bvh.bk_heads, s.offsets,
                        s.report);
  ctx.launch(apply, blocks, hash_local(ctx, bvh, apply, "traverse_bk_scan_apply", local));
  BkHashReport report{};
  ctx.read(s.report, &report, sizeof report, "perfect hash totals");
  return report;
}

// Resets the bucket counts and the report before an attempt.
void reset_buckets(ContextImpl& ctx, BvhImpl& bvh, HashScratch& s) {
  fill_zero(ctx, s.counts, std::size_t{bvh.bk_buckets} * sizeof(cl_uint), "bucket counts");
  fill_zero(ctx, s.report, sizeof(BkHashReport), "perfect hash report");
}

void set_fallback(BvhImpl& bvh) {
  bvh.stats.stackless_fallback = true;
  bvh.bk_buckets = 0;
  bvh.bk_table_size = 0;
  bvh.bk_heads = Buffer{};
  bvh.bk_table = Buffer{};
}

}  // namespace

std::size_t stack_state_bytes(std::uint32_t depth) {
  return 8 + 4 * std::size_t{stack_size_for_depth(depth)};
}

void build_stackless_hash(ContextImpl& ctx, BvhImpl& bvh, std::uint32_t failed_attempts) {
  bvh.stats.hash_ms = 0.0;
  bvh.stats.hash_bytes = 0;
  bvh.stats.stackless_fallback = false;
  bvh.bk_buckets = 0;
  bvh.bk_table_size = 0;
  bvh.bk_heads = Buffer{};
  bvh.bk_table = Buffer{};
  // No internal node: the kernel tests the leaf root directly and needs no hash.
  if (bvh.prim_count < 2 || bvh.info.root_count != 0 || bvh.info.root == CLBVH_INVALID) return;
  if (bvh.info.depth > kMaxStacklessDepth) {
    set_fallback(bvh);
    return;
  }
  const std::uint32_t node_count = bvh.prim_count - 1;
  const std::uint32_t inner = bvh.info.inner_nodes;
  const std::size_t local = bvh.local_size != 0 ? bvh.local_size : default_build_local(ctx);
  HashScratch s = hash_scratch(ctx);
  // At most (inner - 1) / 2 nodes have two internal children, so there are no more keys than
  // buckets: the expected table is below twice the keys.
  bvh.bk_buckets = std::max<std::uint32_t>(1, (inner + 1) / 2);
  const std::size_t blocks = (bvh.bk_buckets + kScanBlock - 1) / kScanBlock;
  const std::size_t max_keys = bvh.bk_buckets;
  ctx.ensure(s.keys, std::size_t{node_count} * 8, "perfect hash keys");
  ctx.ensure(s.ranks, std::size_t{node_count} * 4, "perfect hash ranks");
  ctx.ensure(s.counts, std::size_t{bvh.bk_buckets} * 4, "perfect hash bucket counts");
  ctx.ensure(s.sums, blocks * 16, "perfect hash bucket sums");
  ctx.ensure(s.offsets, std::size_t{bvh.bk_buckets} * 4, "perfect hash bucket offsets");
  ctx.ensure(s.bucket_keys, max_keys * 8, "perfect hash bucket keys");
  ctx.ensure(s.bucket_nodes, max_keys * 4, "perfect hash bucket nodes");
  ctx.ensure(s.report, sizeof(BkHashReport), "perfect hash report");
  ctx.ensure(bvh.bk_heads, std::size_t{bvh.bk_buckets} * 8, "perfect hash buckets");

  const cl::Event start = ctx.marker();
  // The keys and their buckets under bucket seed 0. Work-items of 64 to 128 internal nodes
  // on CPUs (each walks the top levels first: fewer items, less of that), 8 to 16 elsewhere
  // (GPUs want many threads).
  fill_zero(ctx, s.keys, std::size_t{node_count} * 8, "perfect hash keys");
  reset_buckets(ctx, bvh, s);
  const unsigned per_item_bits = ctx.type() == DeviceType::Cpu ? 7 : 4;
  const auto top_levels =
      std::min(16u, static_cast<unsigned>(std::bit_width(inner >> per_item_bits)));
  cl::Kernel& keys = ctx.kernel(kFile, "traverse_bk_keys");
  ContextImpl::set_args(keys, bvh.nodes, cl_uint{bvh.info.root}, cl_uint{top_levels},
                        cl_uint{bvh.info.depth - 1}, s.keys, cl_uint{0}, cl_uint{bvh.bk_buckets},
                        s.counts, s.ranks, s.report);
  ctx.launch(keys, std::size_t{1} << top_levels,
             hash_local(ctx, bvh, keys, "traverse_bk_keys", local));

  bool done = false;
  for (std::uint32_t attempt = 0; attempt < kAttempts && !done; ++attempt) {
    if (attempt > 0) {
      reset_buckets(ctx, bvh, s);
      cl::Kernel& bucket = ctx.kernel(kFile, "traverse_bk_bucket");
      ContextImpl::set_args(bucket, s.keys, cl_uint{node_count}, cl_uint{attempt},
                            cl_uint{bvh.bk_buckets}, s.counts, s.ranks);
      ctx.launch(bucket, node_count, hash_local(ctx, bvh, bucket, "traverse_bk_bucket", local));
    }
    const BkHashReport totals = scan_buckets(ctx, bvh, s, local);
    // The walk must reach exactly the tree's internal nodes within its depth (never expected
    // otherwise; it guards against a builder whose figures and nodes disagree).
    if (attempt == 0 && (totals.reachable != inner || (totals.status & kFatal) != 0)) break;
    const std::uint64_t slot_limit = 4 * std::uint64_t{totals.entries} + 64;
    if (totals.status != 0 || totals.table_size > slot_limit) continue;

    bvh.bk_bucket_seed = attempt;
    bvh.bk_table_size = totals.table_size;
    ctx.ensure(bvh.bk_table, std::size_t{totals.table_size} * 4, "perfect hash table");
    if (totals.table_size != 0) {
      fill_invalid(ctx, bvh.bk_table, std::size_t{totals.table_size} * 4, "perfect hash table");
    }
    cl::Kernel& scatter = ctx.kernel(kFile, "traverse_bk_scatter");
    ContextImpl::set_args(scatter, s.keys, s.ranks, cl_uint{node_count}, cl_uint{attempt},
                          cl_uint{bvh.bk_buckets}, s.offsets, s.bucket_keys, s.bucket_nodes);
    ctx.launch(scatter, node_count, hash_local(ctx, bvh, scatter, "traverse_bk_scatter", local));
    cl::Kernel& seeds = ctx.kernel(kFile, "traverse_bk_seeds");
    ContextImpl::set_args(seeds, bvh.bk_heads, s.offsets, s.bucket_keys, s.bucket_nodes,
                          cl_uint{bvh.bk_buckets}, bvh.bk_table, s.report);
    ctx.launch(seeds, bvh.bk_buckets, hash_local(ctx, bvh, seeds, "traverse_bk_seeds", local));
    BkHashReport report{};
    ctx.read(s.report, &report, sizeof report, "perfect hash status");  // blocking
    done = report.status == 0 && attempt >= failed_attempts;
  }
  const cl::Event end = ctx.marker();
  ctx.finish("building the perfect hash");
  bvh.stats.hash_ms = ContextImpl::elapsed_ms(start, end);
  if (!done) {
    set_fallback(bvh);
    return;
  }
  bvh.stats.hash_bytes = bvh.bk_heads.capacity + bvh.bk_table.capacity;
}

void run_stackless(ContextImpl& ctx, const BvhImpl& bvh, std::span<const Ray> rays,
                   const TraceOptions& options, bool any, const char* call, void* out,
                   std::size_t out_bytes) {
  const bool stats = options.counters != nullptr;
  cl::Kernel& kernel = ctx.kernel(kFile, any ? "traverse_bk_any" : "traverse_bk_closest",
                                  stats ? "-DCLBVH_STATS=1" : "");
  const std::size_t local =
      traversal_local(ctx, kernel, options, any ? "traverse_bk_any" : "traverse_bk_closest", call);

  const auto count = static_cast<cl_uint>(rays.size());
  Buffer& ray_buffer = ctx.scratch("trace rays");
  Buffer& out_buffer = ctx.scratch(any ? "trace occluded" : "trace hits");
  ctx.upload(ray_buffer, rays, "rays");
  ctx.ensure(out_buffer, out_bytes, any ? "occluded flags" : "hits");
  // A leaf root needs no hash: any buffer stands in for it.
  const bool hashed = bvh.bk_buckets != 0;
  const Buffer& heads = hashed ? bvh.bk_heads : bvh.nodes;
  const Buffer& table = hashed ? bvh.bk_table : bvh.nodes;
  const cl_uint root = bvh.info.root;
  const cl_uint root_count = bvh.info.root_count;
  const cl_uint buckets = bvh.bk_buckets;
  const cl_uint bucket_seed = bvh.bk_bucket_seed;
  if (stats) {
    Buffer& counters = ctx.scratch("trace counters");
    ctx.ensure(counters, rays.size() * sizeof(TraversalCounters), "traversal counters");
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.nodes, bvh.tris, bvh.order, root,
                          root_count, heads, table, buckets, bucket_seed, out_buffer, counters);
  } else {
    ContextImpl::set_args(kernel, ray_buffer, count, bvh.nodes, bvh.tris, bvh.order, root,
                          root_count, heads, table, buckets, bucket_seed, out_buffer);
  }
  ctx.launch(kernel, rays.size(), local);
  ctx.read(out_buffer, out, out_bytes, any ? "occluded flags" : "hits");  // blocking
  if (stats) {
    options.counters->resize(rays.size());
    ctx.read(ctx.scratch("trace counters"), options.counters->data(),
             rays.size() * sizeof(TraversalCounters), "traversal counters");
  }
}

std::vector<HashLookup> stackless_lookup(ContextImpl& ctx, const BvhImpl& bvh,
                                         std::span<const std::uint64_t> keys) {
  std::vector<HashLookup> found(keys.size());
  if (keys.empty()) return found;
  if (bvh.bk_buckets == 0) throw Error("stackless_lookup: this BVH has no perfect hash");
  Buffer key_buffer, out;
  ctx.upload(key_buffer, keys, "lookup keys");
  ctx.ensure(out, keys.size() * sizeof(HashLookup), "lookup results");
  cl::Kernel& kernel = ctx.kernel(kFile, "traverse_bk_lookup");
  ContextImpl::set_args(kernel, key_buffer, static_cast<cl_uint>(keys.size()), bvh.bk_heads,
                        bvh.bk_table, cl_uint{bvh.bk_buckets}, cl_uint{bvh.bk_bucket_seed}, out);
  ctx.launch(kernel, keys.size(), fit_local(ctx, kernel, 64));
  ctx.read(out, found.data(), found.size() * sizeof(HashLookup), "lookup results");
  return found;
}

}  // namespace clbvh::detail
