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
// build info. Stages, in build_hlbvh's order: clusters (find_cluster_count), the cluster_sah
// layout (build_sah_layout), the subtrees (run_apetrei or run_cluster_sah), the top levels
// (build_top), their bottom-up boxes (run_finish); the scratch is HlbvhScratch (lib/build.hpp).
#include <algorithm>
#include <bit>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "lib/build.hpp"
#include "lib/workspace.hpp"

namespace clbvh::detail {
namespace {

constexpr std::size_t kTaskBytes = 40;     // sizeof(HlbvhTask) in kernels/build/hlbvh.h
constexpr std::size_t kEntryBytes = 32;    // sizeof(TopEntry) in kernels/build/hlbvh.h
constexpr std::size_t kLinkBytes = 8;      // uint2 (parent split, side)
constexpr std::size_t kCountStride = 16;   // uints from one level's task count to the next's
constexpr std::size_t kSahSlotBytes = 32;  // sizeof(SahSlot) in kernels/build/hlbvh_cluster_sah.cl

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
void find_clusters(ContextImpl& ctx, BvhImpl& bvh, const Buffer& keys, HlbvhScratch& s) {
  const std::uint32_t n = bvh.prim_count;
  const cl_uint wide = bvh.stats.morton_bits == 63 ? 1u : 0u;
  const PositionChunks c = position_chunks(n);
  const auto chunks = static_cast<cl_uint>(c.chunks);
  ctx.ensure(s.chunk_counts, c.chunks * sizeof(cl_uint), "hlbvh chunk counts");
  ctx.ensure(s.first, (std::size_t{n} + 1) * sizeof(cl_uint), "hlbvh cluster starts");

  cl::Kernel& count = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_count_boundaries");
  ContextImpl::set_args(count, keys, wide, s.header, cl_uint{n}, c.per_item, chunks,
                        s.chunk_counts);
  launch_chunks(ctx, bvh, count, "hlbvh_count_boundaries", c);
  cl::Kernel& scan = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_scan_counts");
  const std::size_t scan_local =
      ctx.local_size(scan, "hlbvh_scan_counts", fit_local(ctx, scan, 64));
  ContextImpl::set_args(scan, s.chunk_counts, chunks, cl_uint{n}, s.header, s.first,
                        cl::Local(scan_local * sizeof(cl_uint)));
  ctx.launch(scan, scan_local, scan_local);
  cl::Kernel& write = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_write_firsts");
  ContextImpl::set_args(write, keys, wide, s.header, cl_uint{n}, c.per_item, chunks, s.chunk_counts,
                        s.first);
  launch_chunks(ctx, bvh, write, "hlbvh_write_firsts", c);
}

// cluster_sah's cluster bits (BuildOptions::hlbvh.cluster_bits_max), enqueued: the fewest in
// [min_bits, max_bits] that give at least one cluster per kSahPrimsPerCluster primitives, else
// max_bits, into s.header (bits and shift) by hlbvh_choose_bits; the counts of every prefix
// length come from one histogram of the highest differing bit of neighbouring sorted keys.
// n >= 2, 1 <= min_bits < max_bits <= code bits.
constexpr std::uint32_t kSahPrimsPerCluster = 8;

void choose_cluster_bits(ContextImpl& ctx, BvhImpl& bvh, const Buffer& keys, HlbvhScratch& s,
                         unsigned code_bits, unsigned min_bits, unsigned max_bits) {
  const std::uint32_t n = bvh.prim_count;
  const cl_uint wide = code_bits == 63 ? 1u : 0u;
  const PositionChunks c = position_chunks(n);
  Buffer& histogram = s.histogram;
  ctx.ensure(histogram, 64 * sizeof(cl_uint), "hlbvh prefix histogram");
  ctx.fill(histogram, 0u, 64 * sizeof(cl_uint), "the HLBVH prefix histogram");
  cl::Kernel& kernel = ctx.kernel("build/hlbvh_clusters.cl", "hlbvh_prefix_histogram");
  ContextImpl::set_args(kernel, keys, wide, cl_uint{n}, c.per_item, static_cast<cl_uint>(c.chunks),
                        histogram);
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

Units units_of(HlbvhTree& tree) {
  if (tree.sah && tree.sah->unit_count > 0) {
    return {tree.sah->unit_count, &tree.sah->unit_first, &tree.sah->unit_link};
  }
  return {tree.cluster_count, &tree.cluster_first, &tree.cluster_link};
}

// Enqueues hlbvh_cluster_sah: each unit's subtree by an SAH sweep, the primitives reordered
// within their units (bvh.order, bvh.tris), the unit records (tree.clusters) and
// the cluster node lists (tree.sah).
void run_cluster_sah(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree) {
  const Units units = units_of(tree);
  HlbvhScratch& hs = ws.hlbvh;
  Buffer& cluster_nodes = tree.sah->cluster_nodes;
  const std::uint32_t n = bvh.prim_count;
  const std::size_t words = n;
  ctx.ensure(tree.nodes, (words - 1) * sizeof(BvhNode), "BVH nodes");
  ctx.ensure(bvh.tris, words * sizeof(TriVerts), "sorted triangles");
  ctx.ensure(cluster_nodes, words * sizeof(cl_uint), "HLBVH cluster node lists");
  Buffer& order_out = hs.sah_order;
  Buffer& boxes = hs.sah_boxes;
  Buffer& list = hs.sah_list;
  Buffer& slots = hs.sah_slots;
  ctx.ensure(order_out, words * sizeof(cl_uint), "hlbvh sah order");
  ctx.ensure(boxes, words * 6 * sizeof(float), "hlbvh sah boxes");
  ctx.ensure(list, words * sizeof(cl_uint), "hlbvh sah list");
  ctx.ensure(slots, words * kSahSlotBytes, "hlbvh sah slots");
  cl::Kernel& kernel = ctx.kernel("build/hlbvh_cluster_sah.cl", "hlbvh_cluster_sah");
  ContextImpl::set_args(kernel, *units.ranges, cl_uint{units.count}, bvh.order, ws.mesh.vertices,
                        ws.mesh.triangles, cl_uint{bvh.max_leaf_size}, cl_uint{bvh.leaf_lanes},
                        ws.bounds.bounds, order_out, bvh.tris, tree.nodes, tree.clusters,
                        cluster_nodes, boxes, list, slots);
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
  Buffer& cut = s.chunked;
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

// Enqueues hlbvh_finish: the top levels' boxes and figures into tree.nodes and the build info,
// their depth into hlbvh.status[1].
void run_finish(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree) {
  // The slots of the top-level splits come from the cluster starts; the records joined are
  // the units'.
  const Units units = units_of(tree);
  HierarchyScratch& s = ws.hierarchy;
  cl::Kernel& finish = ctx.kernel("build/hlbvh_finish.cl", "hlbvh_finish");
  ContextImpl::set_args(finish, cl_uint{units.count}, tree.cluster_first, tree.clusters,
                        *units.links, tree.top_link, tree.nodes, s.flags, s.mail, s.info,
                        ws.bounds.bounds, ws.hlbvh.status);
  ctx.launch(finish, units.count,
             bvh.local_size != 0
                 ? bvh.local_size
                 : ctx.local_size(finish, "hlbvh_finish", build_local(ctx, bvh), true));
}

void build_top(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree, unsigned bins);

// cluster_sah over more than kSahUnit primitives: the clusters' boxes, the top tree over them,
// the clusters moved into the top tree's order (tree.cluster_first, tree.cluster_link and
// bvh.order by that order), then the units (tree.sah; one blocking read of their count).
void build_sah_layout(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree,
                      unsigned bins) {
  const std::uint32_t n = bvh.prim_count;
  const std::uint32_t count = tree.cluster_count;
  HlbvhScratch& hs = ws.hlbvh;
  SahUnits& sah = *tree.sah;
  cl::Kernel& boxes = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_cluster_boxes");
  ContextImpl::set_args(boxes, tree.cluster_first, cl_uint{count}, bvh.order, ws.mesh.vertices,
                        ws.mesh.triangles, tree.clusters);
  ctx.launch(boxes, count, auto_local(ctx, bvh, boxes));
  build_top(ctx, ws, bvh, tree, bins);

  Buffer& at = hs.layout_at;
  Buffer& new_first = hs.layout_first;
  Buffer& new_link = hs.layout_links;
  Buffer& new_order = hs.sah_order;
  Buffer& unit_end = hs.unit_ends;
  Buffer& unit_link_at = hs.unit_links;
  ctx.ensure(at, count * sizeof(cl_uint), "hlbvh layout at");
  ctx.ensure(new_first, (std::size_t{count} + 1) * sizeof(cl_uint), "hlbvh layout first");
  ctx.ensure(new_link, count * kLinkBytes, "hlbvh layout links");
  ctx.ensure(new_order, std::size_t{n} * sizeof(cl_uint), "hlbvh sah order");
  ctx.ensure(unit_end, count * sizeof(cl_uint), "hlbvh unit ends");
  ctx.ensure(unit_link_at, count * kLinkBytes, "hlbvh unit links");
  cl::Kernel& layout = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_layout");
  ContextImpl::set_args(layout, tree.cluster_first, cl_uint{count}, tree.cluster_link, at,
                        new_first, new_link);
  ctx.launch(layout, 1, 1);
  cl::Kernel& permute = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_permute");
  ContextImpl::set_args(permute, tree.cluster_first, new_first, at, cl_uint{count}, bvh.order,
                        new_order);
  ctx.launch(permute, count, auto_local(ctx, bvh, permute));
  const std::size_t first_bytes = (std::size_t{count} + 1) * sizeof(cl_uint);
  check(ctx.queue().enqueueCopyBuffer(new_first.mem, tree.cluster_first.mem, 0, 0, first_bytes),
        "clEnqueueCopyBuffer", "copying the HLBVH cluster starts in top-level order");
  check(
      ctx.queue().enqueueCopyBuffer(new_link.mem, tree.cluster_link.mem, 0, 0, count * kLinkBytes),
      "clEnqueueCopyBuffer", "copying the HLBVH cluster links in top-level order");
  check(ctx.queue().enqueueCopyBuffer(new_order.mem, bvh.order.mem, 0, 0,
                                      std::size_t{n} * sizeof(cl_uint)),
        "clEnqueueCopyBuffer", "copying the HLBVH order in top-level order");

  ensure_flags(ctx, ws.hierarchy.flags, n);
  ctx.fill(unit_end, 0u, count * sizeof(cl_uint), "the HLBVH unit ends");
  cl::Kernel& units = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_units");
  ContextImpl::set_args(units, cl_uint{count}, tree.cluster_first, tree.cluster_link, tree.top_link,
                        ws.hierarchy.flags, unit_end, unit_link_at);
  ctx.launch(units, count, auto_local(ctx, bvh, units));
  ctx.ensure(sah.unit_first, first_bytes, "HLBVH unit starts");
  ctx.ensure(sah.unit_link, count * kLinkBytes, "HLBVH unit links");
  cl::Kernel& list = ctx.kernel("build/hlbvh_layout.cl", "hlbvh_unit_list");
  ContextImpl::set_args(list, cl_uint{count}, tree.cluster_first, unit_end, unit_link_at, hs.header,
                        sah.unit_first, sah.unit_link);
  ctx.launch(list, 1, 1);
  cl_uint unit_count = 0;
  ctx.read(hs.header, &unit_count, sizeof unit_count, "the HLBVH unit count");
  if (unit_count < 2 || unit_count > count) {
    throw Error("HLBVH: " + std::to_string(unit_count) + " SAH units over " +
                std::to_string(count) + " clusters (an internal error)");
  }
  sah.unit_count = unit_count;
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
void build_top_two_launches(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree,
                            unsigned bins) {
  const std::uint32_t count = tree.cluster_count;
  HlbvhScratch& s = ws.hlbvh;
  const Buffer& bounds = ws.bounds.bounds;
  const bool cpu = serial_top(ctx);
  const std::size_t units = std::max<std::uint32_t>(1, ctx.limits().compute_units);
  const auto spread = static_cast<cl_uint>(cpu ? 4 * units : 64);
  Buffer& queue = s.top_queue;
  ctx.ensure(queue, 3 * sizeof(cl_uint), "hlbvh top queue");
  cl::Kernel& group = ctx.kernel("build/hlbvh_top.cl", "hlbvh_top_group");
  const std::size_t local = top_local(ctx, bvh, group, "hlbvh_top_group");
  ContextImpl::set_args(group, tree.clusters, cl_uint{count}, cl_uint{bins}, spread, s.entries[0],
                        s.entries[1], s.tasks[0], s.tasks[1], tree.cluster_link, tree.top_link,
                        bounds, s.status, queue, cl::Local(local * 6 * sizeof(float)));
  ctx.launch(group, local, local);
  cl::Kernel& subtrees = ctx.kernel("build/hlbvh_top.cl", "hlbvh_top_subtrees");
  ContextImpl::set_args(subtrees, cl_uint{bins}, s.entries[0], s.entries[1], s.tasks[0], s.tasks[1],
                        tree.cluster_link, tree.top_link, bounds, s.status, queue);
  const std::size_t sub_local = top_local(ctx, bvh, subtrees, "hlbvh_top_subtrees");
  // On a CPU one work-group per core whatever its size (a group runs on one core).
  ctx.launch(subtrees, cpu ? units * sub_local : 2 * std::size_t{spread}, sub_local);
}

// Enqueues the top levels over tree.cluster_count >= 2 clusters: in two launches (above), or
// level by level until no task is left. A level's launch covers at most min(2^level, C /
// (CLBVH_HLBVH_SMALL_RANGE + 1)) tasks (below the root each holds more than
// CLBVH_HLBVH_SMALL_RANGE clusters); the host reads the task counts once per batch of levels,
// the first sized so that it usually suffices.
void build_top(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree, unsigned bins) {
  const std::uint32_t count = tree.cluster_count;
  HlbvhScratch& s = ws.hlbvh;
  const Buffer& bounds = ws.bounds.bounds;
  const std::size_t max_tasks = count / 2;
  const std::size_t max_later_tasks =
      std::max<std::size_t>(1, count / (CLBVH_HLBVH_SMALL_RANGE + 1));
  for (Buffer& entries : s.entries) ctx.ensure(entries, count * kEntryBytes, "hlbvh entries");
  for (Buffer& tasks : s.tasks) ctx.ensure(tasks, max_tasks * kTaskBytes, "hlbvh tasks");
  ctx.ensure(s.status, 2 * sizeof(cl_uint), "hlbvh status");
  if (top_in_two_launches(ctx, count)) {
    build_top_two_launches(ctx, ws, bvh, tree, bins);
    return;
  }
  ctx.ensure(s.level_counts, (std::size_t{count} + 3) * kCountStride * sizeof(cl_uint),
             "hlbvh level counts");

  cl::Kernel& init = ctx.kernel("build/hlbvh_top.cl", "hlbvh_init");
  const std::size_t init_local = ctx.local_size(init, "hlbvh_init", fit_local(ctx, init, 64));
  ContextImpl::set_args(init, tree.clusters, cl_uint{count}, s.entries[0], s.tasks[0],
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
      ContextImpl::set_args(split, static_cast<cl_uint>(l), cl_uint{bins}, s.entries[l & 1],
                            s.entries[(l + 1) & 1], s.tasks[l & 1], s.tasks[(l + 1) & 1],
                            s.level_counts, tree.cluster_link, tree.top_link, bounds, s.status,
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

// The clusters stage: the clusters of the sorted keys (with cluster_sah cut into runs) into
// hs.first after one read of their count, which it returns (1: one cluster); the cluster bits
// into *bits.
std::uint32_t find_cluster_count(ContextImpl& ctx, HlbvhScratch& hs, BvhImpl& bvh,
                                 const Buffer& keys, const BuildOptions& options, unsigned* bits) {
  const std::uint32_t n = bvh.prim_count;
  const unsigned code_bits = bvh.stats.morton_bits;
  unsigned prefix = std::min(options.hlbvh.cluster_bits, code_bits);
  const unsigned prefix_max = std::min(options.hlbvh.cluster_bits_max, code_bits);
  std::uint32_t count = 1;
  if (prefix > 0 && n >= 2) {
    ctx.ensure(hs.header, kHeaderWords * sizeof(cl_uint), "hlbvh header");
    if (options.hlbvh.cluster_sah && prefix_max > prefix) {
      choose_cluster_bits(ctx, bvh, keys, hs, code_bits, prefix, prefix_max);
    } else {
      const cl_uint2 words = {{prefix, code_bits - prefix}};
      ctx.fill(hs.header, &words, sizeof words, kHeaderBits * sizeof(cl_uint), sizeof words,
               "the HLBVH cluster shift");
    }
    find_clusters(ctx, bvh, keys, hs);
    if (options.hlbvh.cluster_sah) {
      count = chunk_clusters(ctx, hs, n, &prefix);
    } else {
      ctx.read(hs.header, &count, sizeof count, "the HLBVH cluster count");
    }
  }
  *bits = prefix;
  return count;
}

// The tree of `count` >= 2 clusters as bvh.tree: its keys, cluster figures and buffers, the
// cluster starts copied in from hs.first.
HlbvhTree& start_tree(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Buffer keys,
                      std::uint32_t count, std::uint32_t shift, bool cluster_sah) {
  HlbvhTree& tree = bvh.tree.emplace<HlbvhTree>();
  tree.keys = std::move(keys);
  tree.cluster_count = count;
  tree.cluster_shift = shift;
  ctx.ensure(tree.cluster_first, (std::size_t{count} + 1) * sizeof(cl_uint),
             "HLBVH cluster starts");
  ctx.ensure(tree.clusters, count * sizeof(HlbvhCluster), "HLBVH clusters");
  ctx.ensure(tree.cluster_link, count * kLinkBytes, "HLBVH cluster links");
  ctx.ensure(tree.top_link, (count - 1) * kLinkBytes, "HLBVH top-level links");
  check(ctx.queue().enqueueCopyBuffer(ws.hlbvh.first.mem, tree.cluster_first.mem, 0, 0,
                                      (std::size_t{count} + 1) * sizeof(cl_uint)),
        "clEnqueueCopyBuffer", "copying the HLBVH cluster starts");
  if (cluster_sah) tree.sah.emplace();
  return tree;
}

}  // namespace

HlbvhTimes build_hlbvh(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Buffer keys,
                       const BuildOptions& options) {
  const std::uint32_t n = bvh.prim_count;
  HlbvhTimes times;
  const ContextImpl::Mark t0 = ctx.marker();
  unsigned prefix = 0;
  const std::uint32_t count = find_cluster_count(ctx, ws.hlbvh, bvh, keys, options, &prefix);
  bvh.stats.hlbvh.cluster_bits = prefix;
  bvh.stats.hlbvh.cluster_count = count;
  bvh.stats.hlbvh.top_depth = 0;
  const ContextImpl::Mark t1 = ctx.marker();
  if (count <= 1) {
    // One cluster: the Apetrei tree, nothing above it.
    times.bottom_ms = build_apetrei(ctx, ws, bvh, std::move(keys));  // blocking: done
    times.top_ms = ContextImpl::elapsed_ms(t0, t1);
    return times;
  }

  const auto shift = static_cast<std::uint32_t>(bvh.stats.morton_bits - prefix);
  HlbvhTree& tree =
      start_tree(ctx, ws, bvh, std::move(keys), count, shift, options.hlbvh.cluster_sah);
  const bool layout = tree.sah && n > kSahUnit;
  // hlbvh_finish expects the flags and figures of apetrei_build's scratch.
  if (tree.sah) ensure_hierarchy(ctx, ws.hierarchy, n);
  // The top levels first with the layout; the subtrees below (the units' by SAH sweeps, the
  // clusters' by the Apetrei kernel stopping at the cluster ends), then the levels above them
  // without it; then their boxes and figures bottom-up.
  if (layout) build_sah_layout(ctx, ws, bvh, tree, options.hlbvh.top_bins);
  const ContextImpl::Mark t2 = ctx.marker();
  if (tree.sah) {
    run_cluster_sah(ctx, ws, bvh, tree);
  } else {
    run_apetrei(ctx, ws, bvh, tree, false, {shift, count, &tree.cluster_first, &tree.clusters});
  }
  const ContextImpl::Mark t3 = ctx.marker();
  if (!layout) build_top(ctx, ws, bvh, tree, options.hlbvh.top_bins);
  run_finish(ctx, ws, bvh, tree);
  const ContextImpl::Mark t4 = ctx.marker();
  cl_uint status[2] = {0, 0};
  ctx.read_async(ws.hlbvh.status, status, sizeof status, "the HLBVH top-level depth");
  // In order: both are done.
  ctx.read(ws.hierarchy.info, &bvh.info, sizeof(BuildInfo), "build info");
  bvh.stats.hlbvh.top_depth = status[1];
  check_status(bvh.info);
  times.top_ms = ContextImpl::elapsed_ms(t0, t1) + ContextImpl::elapsed_ms(t1, t2) +
                 ContextImpl::elapsed_ms(t3, t4);
  times.bottom_ms = ContextImpl::elapsed_ms(t2, t3);
  return times;
}

void refit_hlbvh(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree) {
  HlbvhScratch& hs = ws.hlbvh;
  ctx.ensure(hs.status, 2 * sizeof(cl_uint), "hlbvh status");
  const cl_uint zero = 0;
  ctx.write(hs.status, &zero, sizeof zero, "hlbvh status");
  if (tree.sah) {
    ensure_hierarchy(ctx, ws.hierarchy, bvh.prim_count);
    const Units units = units_of(tree);
    cl::Kernel& kernel = ctx.kernel("build/hlbvh_cluster_sah.cl", "hlbvh_cluster_sah_refit");
    ContextImpl::set_args(kernel, *units.ranges, cl_uint{units.count}, bvh.order, ws.mesh.vertices,
                          ws.mesh.triangles, tree.sah->cluster_nodes, ws.bounds.bounds, bvh.tris,
                          tree.nodes, tree.clusters);
    ctx.launch(kernel, units.count, auto_local(ctx, bvh, kernel));
  } else {
    ApetreiClusters clusters{tree.cluster_shift, tree.cluster_count, &tree.cluster_first,
                             &tree.clusters};
    run_apetrei(ctx, ws, bvh, tree, true, clusters);
  }
  run_finish(ctx, ws, bvh, tree);
  ctx.read(ws.hierarchy.info, &bvh.info, sizeof(BuildInfo), "build info");
  check_status(bvh.info);
}

}  // namespace clbvh::detail
