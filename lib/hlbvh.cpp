// HLBVH (Pantaleoni & Luebke 2010; the work-queue form of Garanzha, Pantaleoni & McAllister
// 2011) after the shared Morton sort: clusters from a prefix of the codes, their subtrees by
// the Apetrei kernel, the levels above them by binned SAH (kernels/build/hlbvh_*.cl): in two
// launches (a work-group's levels, then its tasks' subtrees), or on GPUs above kGpuTopGroupMax
// clusters one launch per level. BuildOptions::hlbvh.cluster_sah instead: the clusters (their bits
// chosen on the device, cut into runs of at most kSahChunk), their boxes, the top levels, the
// clusters laid out in the top tree's order, the units (maximal top subtrees of at most kSahUnit
// primitives, and the larger clusters) rebuilt by SAH sweeps, then the same bottom-up finish.
// Host round trips: the cluster count (with cluster_sah after the cut), with the layout the
// unit count, on the per-level path one read per batch of levels (usually one), then the
// build info.
#include <algorithm>
#include <bit>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "lib/build.hpp"

namespace clbvh::detail {
namespace {

constexpr std::size_t kTaskBytes = 40;     // sizeof(HlbvhTask) in kernels/build/hlbvh.h
constexpr std::size_t kEntryBytes = 32;    // sizeof(TopEntry) in kernels/build/hlbvh.h
constexpr std::size_t kLinkBytes = 8;      // uint2 (parent split, side)
constexpr std::size_t kCountStride = 16;   // uints from one level's task count to the next's
constexpr std::size_t kSahSlotBytes = 32;  // sizeof(SahSlot) in kernels/build/hlbvh_cluster_sah.cl

/// The context's HLBVH scratch buffers.
struct HlbvhScratch {
  Buffer& chunk_counts;  // uint per chunk of the boundary count, then its prefix sums
  Buffer& header;      // uint[4]: HEADER_* in kernels/build/hlbvh.h (count, unchunked, bits, shift)
  Buffer& first;       // uint[n + 1]: cluster starts as found, before the copy into the BVH
  Buffer* entries[2];  // TopEntry[C]: the cluster order, ping-pong between levels
  Buffer* tasks[2];    // HlbvhTask[C / 2]: the work queues, ping-pong between levels
  Buffer& level_counts;  // uint[(C + 3) kCountStride]: tasks per level of the top tree
  Buffer& status;        // uint[2]: CLBVH_STATUS_HLBVH_* bits, the top tree's depth
};

HlbvhScratch hlbvh_scratch(ContextImpl& ctx) {
  return {ctx.scratch("hlbvh chunk counts"),
          ctx.scratch("hlbvh header"),
          ctx.scratch("hlbvh cluster starts"),
          {&ctx.scratch("hlbvh entries 0"), &ctx.scratch("hlbvh entries 1")},
          {&ctx.scratch("hlbvh tasks 0"), &ctx.scratch("hlbvh tasks 1")},
          ctx.scratch("hlbvh level counts"),
          ctx.scratch("hlbvh status")};
}

// A wanted work-group size, lowered to what the kernel allows on this device.
std::size_t fit_local(ContextImpl& ctx, cl::Kernel& kernel, std::size_t local) {
  return ctx.fit_local(kernel, local);
}

std::size_t build_local(const ContextImpl& ctx, const BvhImpl& bvh) {
  return bvh.local_size != 0 ? bvh.local_size : default_build_local(ctx);
}

// BuildOptions::local_size as given (launch checks it), else the build default lowered to what
// `kernel` runs (Rusticl's llvmpipe runs hlbvh_cluster_boxes in groups of at most 32).
std::size_t auto_local(ContextImpl& ctx, const BvhImpl& bvh, cl::Kernel& kernel) {
  return bvh.local_size != 0 ? bvh.local_size : fit_local(ctx, kernel, default_build_local(ctx));
}

// The neighbour positions 0..n-2 of the sorted keys (where clusters end) in chunks of about
// 256, at most 4096 of them (hlbvh_scan_counts is one work-group): one work-item per chunk of
// per_item positions, for hlbvh_count_boundaries, hlbvh_write_firsts and
// hlbvh_prefix_histogram. n >= 2.
struct PositionChunks {
  std::size_t chunks;
  cl_uint per_item;
};

PositionChunks position_chunks(std::uint32_t n) {
  const std::size_t positions = std::size_t{n} - 1;
  const std::size_t chunks = std::clamp<std::size_t>((positions + 255) / 256, 1, 4096);
  return {chunks, static_cast<cl_uint>((positions + chunks - 1) / chunks)};
}

// Launches one of those kernels over the chunks: BuildOptions::local_size, else the tuned size
// (the build default if none).
void launch_chunks(ContextImpl& ctx, const BvhImpl& bvh, cl::Kernel& kernel, const char* name,
                   const PositionChunks& c) {
  ctx.launch(kernel, c.chunks,
             bvh.local_size != 0 ? bvh.local_size
                                 : ctx.local_size(kernel, name, build_local(ctx, bvh), true));
}

// The words of s.header (HEADER_* in kernels/build/hlbvh.h).
enum HeaderWord : std::size_t { kHeaderCount, kHeaderUnchunked, kHeaderBits, kHeaderShift };
constexpr std::size_t kHeaderWords = 4;
static_assert(kHeaderShift == kHeaderBits + 1, "build_hlbvh fills the bits and shift as one pair");

// Enqueues the search for the clusters of the sorted keys (the runs of equal key >> shift,
// the shift at s.header[kHeaderShift]): their starts into s.first, their count into
// s.header[kHeaderCount]. n >= 2.
void find_clusters(ContextImpl& ctx, BvhImpl& bvh, HlbvhScratch& s) {
  const std::uint32_t n = bvh.prim_count;
  const cl_uint wide = bvh.stats.morton_bits == 63 ? 1u : 0u;
  const PositionChunks c = position_chunks(n);
  const auto chunks = static_cast<cl_uint>(c.chunks);
  ctx.ensure(s.chunk_counts, c.chunks * sizeof(cl_uint), "hlbvh chunk counts");
  ctx.ensure(s.first, (std::size_t{n} + 1) * sizeof(cl_uint), "hlbvh cluster starts");

  cl::Kernel& count = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_count_boundaries");
  ContextImpl::set_args(count, bvh.keys, wide, s.header, cl_uint{n}, c.per_item, chunks,
                        s.chunk_counts);
  launch_chunks(ctx, bvh, count, "hlbvh_count_boundaries", c);
  cl::Kernel& scan = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_scan_counts");
  const std::size_t scan_local =
      ctx.local_size(scan, "hlbvh_scan_counts", fit_local(ctx, scan, 64));
  ContextImpl::set_args(scan, s.chunk_counts, chunks, cl_uint{n}, s.header, s.first,
                        cl::Local(scan_local * sizeof(cl_uint)));
  ctx.launch(scan, scan_local, scan_local);
  cl::Kernel& write = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_write_firsts");
  ContextImpl::set_args(write, bvh.keys, wide, s.header, cl_uint{n}, c.per_item, chunks,
                        s.chunk_counts, s.first);
  launch_chunks(ctx, bvh, write, "hlbvh_write_firsts", c);
}

// cluster_sah's cluster bits (BuildOptions::hlbvh.cluster_bits_max), enqueued: the fewest in
// [min_bits, max_bits] that give at least one cluster per kSahPrimsPerCluster primitives, else
// max_bits, into s.header (bits and shift) by hlbvh_choose_bits; the counts of every prefix
// length come from one histogram of the highest differing bit of neighbouring sorted keys.
// n >= 2, 1 <= min_bits < max_bits <= code bits.
constexpr std::uint32_t kSahPrimsPerCluster = 8;

void choose_cluster_bits(ContextImpl& ctx, BvhImpl& bvh, HlbvhScratch& s, unsigned code_bits,
                         unsigned min_bits, unsigned max_bits) {
  const std::uint32_t n = bvh.prim_count;
  const cl_uint wide = code_bits == 63 ? 1u : 0u;
  const PositionChunks c = position_chunks(n);
  Buffer& histogram = ctx.scratch("hlbvh prefix histogram");
  ctx.ensure(histogram, 64 * sizeof(cl_uint), "hlbvh prefix histogram");
  ctx.fill(histogram, 0u, 64 * sizeof(cl_uint), "the HLBVH prefix histogram");
  cl::Kernel& kernel = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_prefix_histogram");
  ContextImpl::set_args(kernel, bvh.keys, wide, cl_uint{n}, c.per_item,
                        static_cast<cl_uint>(c.chunks), histogram);
  launch_chunks(ctx, bvh, kernel, "hlbvh_prefix_histogram", c);
  cl::Kernel& choose = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_choose_bits");
  ContextImpl::set_args(choose, histogram, cl_uint{code_bits}, cl_uint{min_bits}, cl_uint{max_bits},
                        cl_uint{n}, cl_uint{kSahPrimsPerCluster}, s.header);
  ctx.launch(choose, 1, 1);
}

// Above this many primitives cluster_sah lays the clusters out in the top tree's order and
// rebuilds units of at most this many (SAH_UNIT in kernels/build/hlbvh_layout.cl).
constexpr std::uint32_t kSahUnit = 32;

// cluster_sah cuts clusters above this many primitives into runs of at most this many (one
// work-item builds each in private memory; hlbvh_chunk_clusters). SAH_SMALL in
// kernels/build/hlbvh_sweep.h: hlbvh_cluster_sah builds units of at most that many.
constexpr std::uint32_t kSahChunk = 64;
static_assert(kSahUnit <= kSahChunk, "a unit of the layout must fit hlbvh_cluster_sah");

// What hlbvh_cluster_sah builds and hlbvh_finish joins: the clusters, or with the layout of
// cluster_sah the units. The host reads the unit count before it launches them: launched
// over the cluster count instead, with the units' count read on the device, the units lay in
// the first work-groups, which PoCL hands to one core as one run (docs/DECISIONS.md).
struct Units {
  std::uint32_t count;
  Buffer* ranges;  // uint[count + 1]: first positions
  Buffer* links;   // uint2[count]: (parent split, side)
};

Units units_of(BvhImpl& bvh) {
  if (bvh.cluster_sah && bvh.unit_count > 0) {
    return {bvh.unit_count, &bvh.unit_first, &bvh.unit_link};
  }
  return {bvh.cluster_count, &bvh.cluster_first, &bvh.cluster_link};
}

// Enqueues hlbvh_cluster_sah: each unit's subtree by an SAH sweep, the primitives reordered
// within their units (bvh.order, bvh.tris), the unit records (bvh.clusters) and
// bvh.cluster_nodes.
void run_cluster_sah(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s) {
  const Units units = units_of(bvh);
  const std::uint32_t n = bvh.prim_count;
  const std::size_t words = n;
  ctx.ensure(bvh.nodes, (words - 1) * sizeof(BvhNode), "BVH nodes");
  ctx.ensure(bvh.tris, words * sizeof(TriVerts), "sorted triangles");
  ctx.ensure(bvh.cluster_nodes, words * sizeof(cl_uint), "HLBVH cluster node lists");
  Buffer& order_out = ctx.scratch("hlbvh sah order");
  Buffer& boxes = ctx.scratch("hlbvh sah boxes");
  Buffer& list = ctx.scratch("hlbvh sah list");
  Buffer& slots = ctx.scratch("hlbvh sah slots");
  ctx.ensure(order_out, words * sizeof(cl_uint), "hlbvh sah order");
  ctx.ensure(boxes, words * 6 * sizeof(float), "hlbvh sah boxes");
  ctx.ensure(list, words * sizeof(cl_uint), "hlbvh sah list");
  ctx.ensure(slots, words * kSahSlotBytes, "hlbvh sah slots");
  cl::Kernel& kernel = ctx.kernel("build/hlbvh_cluster_sah.cl", "hlbvh_cluster_sah");
  ContextImpl::set_args(kernel, *units.ranges, cl_uint{units.count}, bvh.order, s.mesh.vertices,
                        s.mesh.triangles, cl_uint{bvh.max_leaf_size}, s.bounds, order_out, bvh.tris,
                        bvh.nodes, bvh.clusters, bvh.cluster_nodes, boxes, list, slots);
  // One work-item per cluster, each a serial loop: small groups spread the uneven clusters
  // over a CPU's cores; a GPU needs fuller groups.
  const std::size_t local =
      bvh.local_size != 0 ? bvh.local_size : fit_local(ctx, kernel, ctx.cpu_shape() ? 8 : 64);
  ctx.launch(kernel, units.count, local);
  check(ctx.queue().enqueueCopyBuffer(order_out.mem, bvh.order.mem, 0, 0, words * sizeof(cl_uint)),
        "clEnqueueCopyBuffer", "copying the HLBVH SAH order");
}

// cluster_sah: cuts the clusters found in s.first (their count at s.header[kHeaderCount])
// into runs of at most kSahChunk primitives, in place. The host's one read of the cluster
// search: returns the new count (1: one cluster of at most kSahChunk primitives), and the
// cluster bits in *bits.
std::uint32_t chunk_clusters(ContextImpl& ctx, HlbvhScratch& s, std::uint32_t n, unsigned* bits) {
  Buffer& cut = ctx.scratch("hlbvh chunked starts");
  // At most n clusters, cut into at most n / kSahChunk + 1 more runs.
  const std::size_t most = std::size_t{n} + n / kSahChunk + 1;
  ctx.ensure(cut, (most + 1) * sizeof(cl_uint), "hlbvh chunked starts");
  cl::Kernel& kernel = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_chunk_clusters");
  ContextImpl::set_args(kernel, s.first, cl_uint{kSahChunk}, s.header, cut);
  ctx.launch(kernel, 1, 1);
  cl_uint header[kHeaderWords] = {};
  ctx.read(s.header, header, sizeof header, "the HLBVH cluster counts");
  const std::uint32_t chunked = header[kHeaderCount];
  const std::uint32_t count = header[kHeaderUnchunked];
  *bits = header[kHeaderBits];
  if (count < 1 || count > n || chunked < count || chunked > count + n / kSahChunk + 1) {
    throw Error("HLBVH: " + std::to_string(chunked) + " chunks of " + std::to_string(count) +
                " clusters (an internal error)");
  }
  if (chunked != count) {
    check(ctx.queue().enqueueCopyBuffer(cut.mem, s.first.mem, 0, 0,
                                        (std::size_t{chunked} + 1) * sizeof(cl_uint)),
          "clEnqueueCopyBuffer", "copying the HLBVH chunked cluster starts");
  }
  return chunked;
}

// Enqueues hlbvh_finish: the top levels' boxes and figures into bvh.nodes and s.info, their
// depth into hs.status[1].
void run_finish(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, HlbvhScratch& hs) {
  // The slots of the top-level splits come from the cluster starts; the records joined are
  // the units'.
  const Units units = units_of(bvh);
  cl::Kernel& finish = ctx.kernel("build/hlbvh_finish.cl", "hlbvh_finish");
  ContextImpl::set_args(finish, cl_uint{units.count}, bvh.cluster_first, bvh.clusters, *units.links,
                        bvh.top_link, bvh.nodes, s.flags, s.aux, s.info, s.bounds, hs.status);
  ctx.launch(finish, units.count,
             bvh.local_size != 0
                 ? bvh.local_size
                 : ctx.local_size(finish, "hlbvh_finish", build_local(ctx, bvh), true));
}

void build_top(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& b, HlbvhScratch& s, unsigned bins);

// cluster_sah over more than kSahUnit primitives: the clusters' boxes, the top tree over them,
// the clusters moved into the top tree's order (bvh.cluster_first, bvh.cluster_link and
// bvh.order by that order), then the units (bvh.unit_*; one blocking read of their count).
void build_sah_layout(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s, HlbvhScratch& hs,
                      unsigned bins) {
  const std::uint32_t n = bvh.prim_count;
  const std::uint32_t count = bvh.cluster_count;
  cl::Kernel& boxes = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_cluster_boxes");
  ContextImpl::set_args(boxes, bvh.cluster_first, cl_uint{count}, bvh.order, s.mesh.vertices,
                        s.mesh.triangles, bvh.clusters);
  ctx.launch(boxes, count, auto_local(ctx, bvh, boxes));
  build_top(ctx, bvh, s, hs, bins);

  Buffer& at = ctx.scratch("hlbvh layout at");
  Buffer& new_first = ctx.scratch("hlbvh layout first");
  Buffer& new_link = ctx.scratch("hlbvh layout links");
  Buffer& new_order = ctx.scratch("hlbvh sah order");
  Buffer& unit_end = ctx.scratch("hlbvh unit ends");
  Buffer& unit_link_at = ctx.scratch("hlbvh unit links");
  ctx.ensure(at, count * sizeof(cl_uint), "hlbvh layout at");
  ctx.ensure(new_first, (std::size_t{count} + 1) * sizeof(cl_uint), "hlbvh layout first");
  ctx.ensure(new_link, count * kLinkBytes, "hlbvh layout links");
  ctx.ensure(new_order, std::size_t{n} * sizeof(cl_uint), "hlbvh sah order");
  ctx.ensure(unit_end, count * sizeof(cl_uint), "hlbvh unit ends");
  ctx.ensure(unit_link_at, count * kLinkBytes, "hlbvh unit links");
  cl::Kernel& layout = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_layout");
  ContextImpl::set_args(layout, bvh.cluster_first, cl_uint{count}, bvh.cluster_link, at, new_first,
                        new_link);
  ctx.launch(layout, 1, 1);
  cl::Kernel& permute = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_permute");
  ContextImpl::set_args(permute, bvh.cluster_first, new_first, at, cl_uint{count}, bvh.order,
                        new_order);
  ctx.launch(permute, count, auto_local(ctx, bvh, permute));
  const std::size_t first_bytes = (std::size_t{count} + 1) * sizeof(cl_uint);
  check(ctx.queue().enqueueCopyBuffer(new_first.mem, bvh.cluster_first.mem, 0, 0, first_bytes),
        "clEnqueueCopyBuffer", "copying the HLBVH cluster starts in top-level order");
  check(ctx.queue().enqueueCopyBuffer(new_link.mem, bvh.cluster_link.mem, 0, 0, count * kLinkBytes),
        "clEnqueueCopyBuffer", "copying the HLBVH cluster links in top-level order");
  check(ctx.queue().enqueueCopyBuffer(new_order.mem, bvh.order.mem, 0, 0,
                                      std::size_t{n} * sizeof(cl_uint)),
        "clEnqueueCopyBuffer", "copying the HLBVH order in top-level order");

  ensure_flags(ctx, s.flags, n);
  ctx.fill(unit_end, 0u, count * sizeof(cl_uint), "the HLBVH unit ends");
  cl::Kernel& units = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_units");
  ContextImpl::set_args(units, cl_uint{count}, bvh.cluster_first, bvh.cluster_link, bvh.top_link,
                        s.flags, unit_end, unit_link_at);
  ctx.launch(units, count, auto_local(ctx, bvh, units));
  ctx.ensure(bvh.unit_first, first_bytes, "HLBVH unit starts");
  ctx.ensure(bvh.unit_link, count * kLinkBytes, "HLBVH unit links");
  cl::Kernel& list = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_unit_list");
  ContextImpl::set_args(list, cl_uint{count}, bvh.cluster_first, unit_end, unit_link_at, hs.header,
                        bvh.unit_first, bvh.unit_link);
  ctx.launch(list, 1, 1);
  cl_uint unit_count = 0;
  ctx.read(hs.header, &unit_count, sizeof unit_count, "the HLBVH unit count");
  if (unit_count < 2 || unit_count > count) {
    throw Error("HLBVH: " + std::to_string(unit_count) + " SAH units over " +
                std::to_string(count) + " clusters (an internal error)");
  }
  bvh.unit_count = unit_count;
}

// Whether the top levels are built as the cpu shape builds them: one work-item through the
// first levels, then one worker per core taking subtrees, each a long serial loop. Where the
// device cuts loops short (Mesa llvmpipe, ContextImpl::loop_limit) those loops pass the limit
// from a few hundred clusters on, so there the top levels take the gpu shape's launches.
bool serial_top(const ContextImpl& ctx) { return ctx.cpu_shape() && ctx.loop_limit() == SIZE_MAX; }

// The work-group size of a top-level kernel: BuildOptions::local_size, else the tuned size,
// else one work-item on a CPU (a group's work-items run in turn on one core) and 64 elsewhere;
// lowered to what the kernel allows.
std::size_t top_local(ContextImpl& ctx, BvhImpl& bvh, cl::Kernel& kernel, const char* key) {
  if (bvh.local_size != 0) return lower_local(ctx, bvh, kernel, bvh.local_size);
  return ctx.local_size(kernel, key, serial_top(ctx) ? 1 : fit_local(ctx, kernel, 64));
}

// Whether the top levels over `count` clusters take two launches (HlbvhLaunch).
bool top_in_two_launches(ContextImpl& ctx, std::uint32_t count) {
  const std::optional<std::uint32_t> most = ctx.service<HlbvhLaunch>().top_group_max;
  return count <= most.value_or(serial_top(ctx) ? std::numeric_limits<std::uint32_t>::max()
                                                : HlbvhLaunch::kGpuTopGroupMax);
}

// Enqueues the top levels in two launches and no read of the task counts: one work-group
// takes the levels until there are `spread` tasks, then workers take those tasks one by one,
// each finishing a subtree. On a CPU there is one worker per core, and 4 tasks per core even
// out their sizes (2 to 16 per core run alike).
void build_top_two_launches(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& b, HlbvhScratch& s,
                            unsigned bins) {
  const std::uint32_t count = bvh.cluster_count;
  const bool cpu = serial_top(ctx);
  const std::size_t units = std::max<std::uint32_t>(1, ctx.limits().compute_units);
  const auto spread = static_cast<cl_uint>(cpu ? 4 * units : 64);
  Buffer& queue = ctx.scratch("hlbvh top queue");
  ctx.ensure(queue, 3 * sizeof(cl_uint), "hlbvh top queue");
  cl::Kernel& group = ctx.kernel("build/hlbvh_top.cl", "hlbvh_top_group");
  const std::size_t local = top_local(ctx, bvh, group, "hlbvh_top_group");
  ContextImpl::set_args(group, bvh.clusters, cl_uint{count}, cl_uint{bins}, spread, *s.entries[0],
                        *s.entries[1], *s.tasks[0], *s.tasks[1], bvh.cluster_link, bvh.top_link,
                        b.bounds, s.status, queue, cl::Local(local * 6 * sizeof(float)));
  ctx.launch(group, local, local);
  cl::Kernel& subtrees = ctx.kernel("build/hlbvh_top.cl", "hlbvh_top_subtrees");
  ContextImpl::set_args(subtrees, cl_uint{bins}, *s.entries[0], *s.entries[1], *s.tasks[0],
                        *s.tasks[1], bvh.cluster_link, bvh.top_link, b.bounds, s.status, queue);
  const std::size_t sub_local = top_local(ctx, bvh, subtrees, "hlbvh_top_subtrees");
  // On a CPU one work-group per core whatever its size (a group runs on one core).
  ctx.launch(subtrees, cpu ? units * sub_local : 2 * std::size_t{spread}, sub_local);
}

// Enqueues the top levels over bvh.cluster_count >= 2 clusters: in two launches (above), or
// level by level until no task is left. A level's launch covers at most min(2^level, C /
// (CLBVH_HLBVH_SMALL_RANGE + 1)) tasks (below the root each holds more than
// CLBVH_HLBVH_SMALL_RANGE clusters); the host reads the task counts once per batch of levels,
// the first sized so that it usually suffices.
void build_top(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& b, HlbvhScratch& s, unsigned bins) {
  const std::uint32_t count = bvh.cluster_count;
  const std::size_t max_tasks = count / 2;
  const std::size_t max_later_tasks =
      std::max<std::size_t>(1, count / (CLBVH_HLBVH_SMALL_RANGE + 1));
  for (Buffer* entries : s.entries) ctx.ensure(*entries, count * kEntryBytes, "hlbvh entries");
  for (Buffer* tasks : s.tasks) ctx.ensure(*tasks, max_tasks * kTaskBytes, "hlbvh tasks");
  ctx.ensure(s.status, 2 * sizeof(cl_uint), "hlbvh status");
  if (top_in_two_launches(ctx, count)) {
    build_top_two_launches(ctx, bvh, b, s, bins);
    return;
  }
  ctx.ensure(s.level_counts, (std::size_t{count} + 3) * kCountStride * sizeof(cl_uint),
             "hlbvh level counts");

  cl::Kernel& init = ctx.kernel("build/hlbvh_top.cl", "hlbvh_init");
  const std::size_t init_local = ctx.local_size(init, "hlbvh_init", fit_local(ctx, init, 64));
  ContextImpl::set_args(init, bvh.clusters, cl_uint{count}, *s.entries[0], *s.tasks[0],
                        s.level_counts, s.status, cl::Local(init_local * 6 * sizeof(float)));
  ctx.launch(init, init_local, init_local);

  // One task is one work-item's serial loop. On a CPU, groups of one spread the tasks over the
  // cores, and groups of 32 keep very many tasks from contending for the queue counter (and
  // make launches past the last level cheap); a GPU needs full groups.
  cl::Kernel& split = ctx.kernel("build/hlbvh_top.cl", "hlbvh_split");
  const bool cpu = serial_top(ctx);
  // (A GPU may allow less than 64 for this kernel's large private arrays.)
  const std::size_t gpu_local = fit_local(ctx, split, 64);
  auto split_local = [&](std::size_t tasks) -> std::size_t {
    if (bvh.local_size != 0) return bvh.local_size;
    return cpu ? (tasks <= 512 ? 1 : ctx.local_size(split, "hlbvh_split", 32))
               : ctx.local_size(split, "hlbvh_split", gpu_local);
  };
  const std::size_t max_levels = count - 1;  // a chain is the deepest tree
  std::size_t level = 0;
  std::size_t batch = std::min<std::size_t>(max_levels, std::bit_width(count) + 1);
  std::vector<cl_uint> counts;
  while (true) {
    for (std::size_t l = level; l < level + batch; ++l) {
      const std::size_t tasks =
          l == 0 ? 1 : (l < 63 ? std::min(std::size_t{1} << l, max_later_tasks) : max_later_tasks);
      ContextImpl::set_args(split, static_cast<cl_uint>(l), cl_uint{bins}, *s.entries[l & 1],
                            *s.entries[(l + 1) & 1], *s.tasks[l & 1], *s.tasks[(l + 1) & 1],
                            s.level_counts, bvh.cluster_link, bvh.top_link, b.bounds, s.status,
                            cl::Local((split_local(tasks) + 1) * sizeof(cl_uint)));
      ctx.launch(split, tasks, split_local(tasks));
    }
    // The task counts of levels level .. level + batch (the last is the next level's), one
    // every kCountStride words.
    counts.assign(batch * kCountStride + 1, 0);
    check(ctx.queue().enqueueReadBuffer(s.level_counts.mem, CL_TRUE,
                                        level * kCountStride * sizeof(cl_uint),
                                        counts.size() * sizeof(cl_uint), counts.data()),
          "clEnqueueReadBuffer", "downloading the HLBVH task counts");
    for (std::size_t l = 0; l <= batch; ++l) {
      if (counts[l * kCountStride] == 0) return;
    }
    level += batch;
    if (level >= max_levels) {
      throw Error("HLBVH: the top-level build did not finish within " + std::to_string(max_levels) +
                  " levels (an internal error)");
    }
    batch = std::min<std::size_t>(max_levels - level, 16);
  }
}

void check_status(const BuildInfo& info) {
  if (info.status & CLBVH_STATUS_HLBVH_PARTITION) {
    throw Error(
        "HLBVH: a top-level partition disagreed with its bins (an internal error; the tree was "
        "completed with median splits)");
  }
  if (info.status & CLBVH_STATUS_HLBVH_PENDING) {
    throw Error(
        "HLBVH: a top-level subtree had more pending tasks than hlbvh_top_subtrees holds (an "
        "internal error)");
  }
}

}  // namespace

HlbvhTimes build_hlbvh(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s,
                       const BuildOptions& options) {
  const std::uint32_t n = bvh.prim_count;
  const unsigned code_bits = bvh.stats.morton_bits;
  HlbvhScratch hs = hlbvh_scratch(ctx);
  HlbvhTimes times;

  // The clusters (with cluster_sah cut into runs), after one read of their count.
  const ContextImpl::Mark t0 = ctx.marker();
  unsigned prefix = std::min(options.hlbvh.cluster_bits, code_bits);
  const unsigned prefix_max = std::min(options.hlbvh.cluster_bits_max, code_bits);
  std::uint32_t count = 1;
  if (prefix > 0 && n >= 2) {
    ctx.ensure(hs.header, kHeaderWords * sizeof(cl_uint), "hlbvh header");
    if (options.hlbvh.cluster_sah && prefix_max > prefix) {
      choose_cluster_bits(ctx, bvh, hs, code_bits, prefix, prefix_max);
    } else {
      const cl_uint2 words = {{prefix, code_bits - prefix}};
      ctx.fill(hs.header, &words, sizeof words, kHeaderBits * sizeof(cl_uint), sizeof words,
               "the HLBVH cluster shift");
    }
    find_clusters(ctx, bvh, hs);
    if (options.hlbvh.cluster_sah) {
      count = chunk_clusters(ctx, hs, n, &prefix);
    } else {
      ctx.read(hs.header, &count, sizeof count, "the HLBVH cluster count");
    }
  }
  bvh.stats.hlbvh.cluster_bits = prefix;
  const auto shift = static_cast<std::uint32_t>(code_bits - prefix);
  const ContextImpl::Mark t1 = ctx.marker();
  bvh.stats.hlbvh.cluster_count = count;
  bvh.stats.hlbvh.top_depth = 0;
  bvh.cluster_sah = false;
  if (count <= 1) {
    // One cluster: the Apetrei tree, nothing above it.
    bvh.cluster_count = 1;
    run_apetrei(ctx, bvh, s, false);
    const ContextImpl::Mark t2 = ctx.marker();
    ctx.read(s.info, &bvh.info, sizeof(BuildInfo), "build info");
    times.top_ms = ContextImpl::elapsed_ms(t0, t1);
    times.bottom_ms = ContextImpl::elapsed_ms(t1, t2);
    return times;
  }

  // Each cluster's subtree, by the Apetrei kernel stopping at the cluster ends.
  bvh.cluster_count = count;
  bvh.cluster_shift = shift;
  ctx.ensure(bvh.cluster_first, (std::size_t{count} + 1) * sizeof(cl_uint), "HLBVH cluster starts");
  ctx.ensure(bvh.clusters, count * sizeof(HlbvhCluster), "HLBVH clusters");
  ctx.ensure(bvh.cluster_link, count * kLinkBytes, "HLBVH cluster links");
  ctx.ensure(bvh.top_link, (count - 1) * kLinkBytes, "HLBVH top-level links");
  check(ctx.queue().enqueueCopyBuffer(hs.first.mem, bvh.cluster_first.mem, 0, 0,
                                      (std::size_t{count} + 1) * sizeof(cl_uint)),
        "clEnqueueCopyBuffer", "copying the HLBVH cluster starts");
  ApetreiClusters clusters{shift, count, &bvh.cluster_first, &bvh.clusters};
  bvh.cluster_sah = options.hlbvh.cluster_sah;
  bvh.unit_count = 0;
  const bool layout = bvh.cluster_sah && n > kSahUnit;
  if (bvh.cluster_sah) {
    // hlbvh_finish expects the flags and figures of apetrei_build's scratch.
    ensure_flags(ctx, s.flags, n);
    ensure_mail(ctx, s.aux, n);
    ctx.ensure(s.info, sizeof(BuildInfo), "build info");
  }
  // The top levels first with the layout; the subtrees below (the units', the clusters'),
  // then the levels above them without it; then their boxes and figures bottom-up.
  if (layout) build_sah_layout(ctx, bvh, s, hs, options.hlbvh.top_bins);
  const ContextImpl::Mark t2 = ctx.marker();
  if (bvh.cluster_sah) {
    run_cluster_sah(ctx, bvh, s);
  } else {
    run_apetrei(ctx, bvh, s, false, clusters);
  }
  const ContextImpl::Mark t3 = ctx.marker();
  if (!layout) build_top(ctx, bvh, s, hs, options.hlbvh.top_bins);
  run_finish(ctx, bvh, s, hs);
  const ContextImpl::Mark t4 = ctx.marker();
  cl_uint status[2] = {0, 0};
  ctx.read_async(hs.status, status, sizeof status, "the HLBVH top-level depth");
  ctx.read(s.info, &bvh.info, sizeof(BuildInfo), "build info");  // in order: both are done
  bvh.stats.hlbvh.top_depth = status[1];
  check_status(bvh.info);
  times.top_ms = ContextImpl::elapsed_ms(t0, t1) + ContextImpl::elapsed_ms(t1, t2) +
                 ContextImpl::elapsed_ms(t3, t4);
  times.bottom_ms = ContextImpl::elapsed_ms(t2, t3);
  return times;
}

void refit_hlbvh(ContextImpl& ctx, BvhImpl& bvh, BuildScratch& s) {
  HlbvhScratch hs = hlbvh_scratch(ctx);
  ctx.ensure(hs.status, 2 * sizeof(cl_uint), "hlbvh status");
  const cl_uint zero = 0;
  ctx.write(hs.status, &zero, sizeof zero, "hlbvh status");
  if (bvh.cluster_sah) {
    ensure_flags(ctx, s.flags, bvh.prim_count);
    ensure_mail(ctx, s.aux, bvh.prim_count);
    ctx.ensure(s.info, sizeof(BuildInfo), "build info");
    const Units units = units_of(bvh);
    cl::Kernel& kernel = ctx.kernel("build/hlbvh_cluster_sah.cl", "hlbvh_cluster_sah_refit");
    ContextImpl::set_args(kernel, *units.ranges, cl_uint{units.count}, bvh.order, s.mesh.vertices,
                          s.mesh.triangles, bvh.cluster_nodes, s.bounds, bvh.tris, bvh.nodes,
                          bvh.clusters);
    ctx.launch(kernel, units.count, auto_local(ctx, bvh, kernel));
  } else {
    ApetreiClusters clusters{bvh.cluster_shift, bvh.cluster_count, &bvh.cluster_first,
                             &bvh.clusters};
    run_apetrei(ctx, bvh, s, true, clusters);
  }
  run_finish(ctx, bvh, s, hs);
  ctx.read(s.info, &bvh.info, sizeof(BuildInfo), "build info");
  check_status(bvh.info);
}

}  // namespace clbvh::detail
