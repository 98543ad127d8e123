// The Binder-Keller stackless traversal (Binder & Keller 2016, "Efficient Stackless Hierarchy
// Traversal on GPUs with Backtracking in Constant Time"; kernels/trace/stackless.cl): the key ->
// node perfect hash of a binary tree (StacklessHash, host/bvh_impl.hpp), built at the end of
// build() or by the first Stackless query, with its scratch (HashScratch). The traversal's launch
// plan is in lib/trace.cpp.
//
// Hash build, all on the context's in-order queue (kernels/build/bk_hash.cl has the details), one
// attempt per bucket seed 0, 1, ...: 1. the keys, by a top-down walk split over 2^L
// work-items, each hashed key counted into its bucket with atomic_inc and kept in the bucket's
// stash (or its group's pool); 2. the scan of the bucket sizes and of their squares (the table
// bases), whose last kernel also searches each bucket's seed and writes the bucket's part of
// a scratch table sized from the node count (table_capacity); 3. one blocking read of the
// report (totals and status), and the used part of the scratch table copied into the BVH's
// exact-size table. A failed attempt (a bucket above CLBVH_BK_MAX_BUCKET keys, a full pool, a
// bucket without a seed, a table above 4 slots per key + 64 or above the scratch capacity;
// none is expected) starts again with the next bucket seed; after kAttempts failures, or when
// the walk does not reach exactly the tree's internal nodes within its depth, the tree falls
// back to the stack kernel.
#include "lib/stackless.hpp"

#include <algorithm>
#include <bit>
#include <limits>
#include <string>

#include "lib/build.hpp"
#include "lib/trace.hpp"
#include "lib/workspace.hpp"

namespace clbvh::detail {
namespace {

const char* const kHashFile = "build/bk_hash.cl";

// Bucket seeds tried before the fallback.
constexpr std::uint32_t kAttempts = 8;
// Status bits that no other bucket seed can cure.
constexpr cl_uint kFatal = CLBVH_STATUS_BK_TOO_DEEP;

// A wanted work-group size, lowered to what the kernel allows on this device.
std::size_t fit_local(ContextImpl& ctx, cl::Kernel& kernel, std::size_t local) {
  return ctx.fit_local(kernel, local);
}

// A hash-build kernel's size: BuildOptions::local_size when given (lowered to the kernel's
// limit), else the tuned one.
std::size_t hash_local(ContextImpl& ctx, BvhImpl& bvh, cl::Kernel& kernel, std::string_view key,
                       std::size_t local) {
  if (bvh.local_size != 0) return lower_local(ctx, bvh, kernel, local);
  return ctx.local_size(kernel, key, fit_local(ctx, kernel, local), true);
}

void fill_zero(ContextImpl& ctx, Buffer& buffer, std::size_t bytes, const char* what) {
  ctx.fill(buffer, 0u, bytes, what);
}

// Buckets per work-item of the scan and of the seed search (traverse_bk_scan_reduce,
// traverse_bk_tables): a multiple of CLBVH_BK_POOL_BUCKETS. Long runs on CPUs (each work-item
// walks its buckets in order), short ones elsewhere (GPUs want many threads).
static_assert(256 % CLBVH_BK_POOL_BUCKETS == 0);
std::uint32_t scan_block(const ContextImpl& ctx) {
  return ctx.cpu_shape() ? 256 : 2 * CLBVH_BK_POOL_BUCKETS;
}

// The scratch table's slots for `buckets` buckets: 2 per bucket, plus 64. A bucket of s keys
// takes s^2 slots, or none for s = 1; with the keys spread over the buckets at random
// (Poisson, mean m = keys / buckets <= 1) that is m + m^2 - m e^-m <= 1.64 per bucket on
// average, and 0.94 at the suite's typical m = 0.74: a table beyond 2 per bucket is a failed
// attempt. Clamped below 2^32 - 1, where the kernels' table bases end.
std::uint32_t table_capacity(std::uint32_t buckets) {
  return static_cast<std::uint32_t>(
      std::min<std::uint64_t>(2 * std::uint64_t{buckets} + 64, 0xFFFFFFFEu));
}

void set_fallback(BvhImpl& bvh, StacklessHash& hash) {
  bvh.stats.stackless.fallback = true;
  hash.buckets = 0;
  hash.table_size = 0;
  hash.heads = Buffer{};
  hash.table = Buffer{};
}

// Clears the tree's hash and its figures, and says whether the tree needs one: not without an
// internal node (the kernel tests a leaf root directly), not beyond kMaxStacklessDepth (the
// fallback is set instead).
bool reset_hash(BvhImpl& bvh, StacklessHash& hash) {
  bvh.stats.stackless.hash_ms = 0.0;
  bvh.stats.stackless.hash_bytes = 0;
  bvh.stats.stackless.fallback = false;
  hash.buckets = 0;
  hash.table_size = 0;
  hash.heads = Buffer{};
  hash.table = Buffer{};
  if (bvh.prim_count < 2 || bvh.info.root_count != 0 || bvh.info.root == CLBVH_INVALID) {
    return false;
  }
  if (bvh.info.depth > kMaxStacklessDepth) {
    set_fallback(bvh, hash);
    return false;
  }
  return true;
}

}  // namespace

std::size_t stack_state_bytes(std::uint32_t depth, unsigned width) {
  if (width == 4) return 8 + 12 * std::size_t{stack_size_wide(depth)};
  return 8 + 4 * std::size_t{stack_size_for_depth(depth)};
}

void build_stackless_hash(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh,
                          const HashTestHooks& hooks) {
  BinaryTree& tree = *bvh.binary();
  StacklessHash& hash = tree.hash;
  hash.pending = false;
  if (!reset_hash(bvh, hash)) return;
  const std::uint32_t inner = bvh.info.inner_nodes;
  const std::size_t local = bvh.local_size != 0 ? bvh.local_size : default_build_local(ctx);
  HashScratch& s = ws.hash;
  // At most (inner - 1) / 2 nodes have two internal children, so there are no more keys than
  // buckets: the expected table is below twice the keys.
  const std::uint32_t buckets = std::max<std::uint32_t>(1, (inner + 1) / 2);
  hash.buckets = buckets;
  const std::uint32_t groups = (buckets + CLBVH_BK_POOL_BUCKETS - 1) / CLBVH_BK_POOL_BUCKETS;
  const std::uint32_t block = scan_block(ctx);
  const std::uint32_t blocks = (buckets + block - 1) / block;
  const std::uint32_t capacity =
      hooks.table_capacity != 0 ? hooks.table_capacity - 1 : table_capacity(buckets);
  const std::uint32_t pool_capacity = hooks.pool_capacity != 0
                                          ? std::min(hooks.pool_capacity - 1, CLBVH_BK_POOL_SIZE)
                                          : CLBVH_BK_POOL_SIZE;
  const std::size_t count_bytes = (std::size_t{buckets} + groups) * 4;
  ctx.ensure(s.counts, count_bytes, "perfect hash bucket counts");
  ctx.ensure(s.sums, std::size_t{blocks} * 16, "perfect hash bucket sums");
  ctx.ensure(s.stash_keys, std::size_t{buckets} * CLBVH_BK_STASH * 8, "perfect hash stash");
  ctx.ensure(s.stash_nodes, std::size_t{buckets} * CLBVH_BK_STASH * 4, "perfect hash stash");
  ctx.ensure(s.pool_keys, std::size_t{groups} * CLBVH_BK_POOL_SIZE * 8, "perfect hash pools");
  ctx.ensure(s.pool_nodes, std::size_t{groups} * CLBVH_BK_POOL_SIZE * 4, "perfect hash pools");
  ctx.ensure(s.table, std::size_t{capacity} * 4, "perfect hash scratch table");
  ctx.ensure(s.report, sizeof(BkHashReport), "perfect hash report");
  ctx.ensure(hash.heads, std::size_t{buckets} * 8, "perfect hash buckets");

  // Work-items of 64 to 128 internal nodes on CPUs (each walks the top levels first: fewer
  // items, less of that), 8 to 16 elsewhere (GPUs want many threads).
  const unsigned per_item_bits = ctx.cpu_shape() ? 7 : 4;
  const auto top_levels =
      std::min(16u, static_cast<unsigned>(std::bit_width(inner >> per_item_bits)));
  cl::Kernel& keys = ctx.kernel(kHashFile, "traverse_bk_keys");
  cl::Kernel& reduce = ctx.kernel(kHashFile, "traverse_bk_scan_reduce");
  cl::Kernel& top = ctx.kernel(kHashFile, "traverse_bk_scan_top");
  cl::Kernel& tables = ctx.kernel(kHashFile, "traverse_bk_tables");
  const std::size_t keys_local = hash_local(ctx, bvh, keys, "traverse_bk_keys", local);
  const std::size_t reduce_local = hash_local(ctx, bvh, reduce, "traverse_bk_scan_reduce", local);
  const std::size_t top_local =
      ctx.local_size(top, "traverse_bk_scan_top", fit_local(ctx, top, 256));
  const std::size_t tables_local = hash_local(ctx, bvh, tables, "traverse_bk_tables", local);

  const ContextImpl::Mark start = ctx.marker();
  bool done = false;
  BkHashReport report{};
  for (std::uint32_t attempt = 0; attempt < kAttempts && !done; ++attempt) {
    fill_zero(ctx, s.counts, count_bytes, "perfect hash bucket counts");
    fill_zero(ctx, s.report, sizeof(BkHashReport), "perfect hash report");
    const BkHashParams params{bvh.info.root, top_levels, bvh.info.depth - 1,
                              attempt,       buckets,    pool_capacity,
                              block,         capacity};
    ContextImpl::set_args(keys, params, tree.nodes, s.counts, s.stash_keys, s.stash_nodes,
                          s.pool_keys, s.pool_nodes, s.report);
    ctx.launch(keys, std::size_t{1} << top_levels, keys_local);
    ContextImpl::set_args(reduce, s.counts, cl_uint{buckets}, cl_uint{block}, s.sums);
    ctx.launch(reduce, blocks, reduce_local);
    ContextImpl::set_args(top, s.sums, cl_uint{blocks}, s.report,
                          cl::Local(top_local * 2 * sizeof(cl_ulong)), cl_uint{capacity});
    ctx.launch(top, top_local, top_local);
    ContextImpl::set_args(tables, params, s.counts, s.sums, s.stash_keys, s.stash_nodes,
                          s.pool_keys, s.pool_nodes, hash.heads, s.table, s.report);
    ctx.launch(tables, blocks, tables_local);
    ctx.read(s.report, &report, sizeof report, "perfect hash report");  // blocking
    // The walk must reach exactly the tree's internal nodes within its depth (never expected
    // otherwise; it guards against a builder whose figures and nodes disagree).
    if (report.reachable != inner || (report.status & kFatal) != 0) break;
    done = report.status == 0 && attempt >= hooks.failed_attempts;
    if (done) hash.bucket_seed = attempt;
  }
  if (done) {
    hash.table_size = report.table_size;
    ctx.ensure(hash.table, std::size_t{report.table_size} * 4, "perfect hash table");
    if (report.table_size != 0) {
      check(ctx.queue().enqueueCopyBuffer(s.table.mem, hash.table.mem, 0, 0,
                                          std::size_t{report.table_size} * 4),
            "clEnqueueCopyBuffer", "copying the perfect hash table");
    }
  }
  const ContextImpl::Mark end = ctx.marker();
  ctx.finish("building the perfect hash");
  bvh.stats.stackless.hash_ms = ContextImpl::elapsed_ms(start, end);
  if (!done) {
    set_fallback(bvh, hash);
    return;
  }
  bvh.stats.stackless.hash_bytes = hash.heads.capacity + hash.table.capacity;
}

void plan_stackless_hash(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, bool now) {
  if (now) {
    build_stackless_hash(ctx, ws, bvh);
  } else {
    StacklessHash& hash = bvh.binary()->hash;
    hash.pending = reset_hash(bvh, hash);
  }
}

void ensure_stackless_hash(ContextImpl& ctx, Workspace& ws, const BvhImpl& bvh) {
  // Only binary trees have a hash: an implicit tree's keys are its node indices.
  const BinaryTree* binary = bvh.binary();
  if (binary == nullptr || !binary->hash.pending) return;
  // The hash depends on the topology alone, which no query changes: building it here is a
  // cache fill, not a change to the tree (and a Context, hence its trees, serves one thread).
  auto& tree = const_cast<BvhImpl&>(bvh);
  build_stackless_hash(ctx, ws, tree);
  tree.stats.bytes = tree.device_bytes();
  mirror_deprecated(tree.stats);
}

std::vector<HashLookup> stackless_lookup(ContextImpl& ctx, const BvhImpl& bvh,
                                         std::span<const std::uint64_t> keys) {
  std::vector<HashLookup> found(keys.size());
  if (keys.empty()) return found;
  ensure_stackless_hash(ctx, workspace(ctx), bvh);
  const BinaryTree* binary = bvh.binary();
  if (binary == nullptr || binary->hash.buckets == 0) {
    throw Error("stackless_lookup: this BVH has no perfect hash");
  }
  const StacklessHash& hash = binary->hash;
  Buffer key_buffer, out;
  ctx.upload(key_buffer, keys, "lookup keys");
  ctx.ensure(out, keys.size() * sizeof(HashLookup), "lookup results");
  cl::Kernel& kernel = ctx.kernel(kHashFile, "traverse_bk_lookup");
  ContextImpl::set_args(kernel, key_buffer, static_cast<cl_uint>(keys.size()), hash.heads,
                        hash.table, cl_uint{hash.buckets}, cl_uint{hash.bucket_seed}, out);
  ctx.launch(kernel, keys.size(), fit_local(ctx, kernel, 64));
  ctx.read(out, found.data(), found.size() * sizeof(HashLookup), "lookup results");
  return found;
}

}  // namespace clbvh::detail
