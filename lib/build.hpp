// The builders of build() and refit() (lib/build.cpp) as compositions of stages: Apetrei's
// hierarchy (lib/apetrei.cpp, which HLBVH reuses for its clusters) and HLBVH's clusters and top
// levels (lib/hlbvh.cpp), with the scratch each owns (HierarchyScratch, HlbvhScratch, members of
// the context's Workspace, lib/workspace.hpp). The implicit builder is lib/implicit.hpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "host/stages.hpp"

namespace clbvh::detail {

struct Workspace;

/// The tuning file's key for BuildOptions::width 0 (Auto): 2, 4 or 8 (`clbvh tune` measures it).
inline constexpr char kWidthTuningKey[] = "bvh_width";

/// The width BuildOptions::width 0 takes where the tuning file names none: 4 with the cpu kernel
/// shape, 2 with the gpu one (docs/DECISIONS.md).
inline std::uint32_t default_width(const ContextImpl& ctx) { return ctx.cpu_shape() ? 4u : 2u; }

/// The largest BuildOptions::hlbvh.top_bins.
inline constexpr unsigned kMaxTopBins = CLBVH_HLBVH_MAX_BINS;

/// `options` with each deprecated field (CHANGELOG.md) that differs from its default copied
/// into the field of its group that replaced it: what build() reads. Fields left at their
/// defaults leave the groups as they are; the deprecated fields are kept as given.
BuildOptions resolve_options(const BuildOptions& options);

/// Copies the grouped figures of `stats` into their deprecated flat fields (CHANGELOG.md), after
/// every change to them.
void mirror_deprecated(Bvh::Stats& stats);

/// validate()'s first check alone: at most 2^32 - 2 triangles (an Error naming `what`).
void validate_size(const Mesh& mesh, std::string_view what);
/// validate()'s vertex check alone: every coordinate finite (an Error naming `what` and the
/// first offending vertex).
void validate_vertices(std::span<const glm::vec3> vertices, std::string_view what);

/// The scratch of the hierarchy stage (apetrei_build; hlbvh_finish joins the HLBVH top levels
/// with the same handshake): the flags and mailboxes, which hold CLBVH_INVALID whenever no
/// build kernel runs (ensure_flags, ensure_mail), and the BuildInfo the kernels report into.
struct HierarchyScratch {
  Buffer flags;  // uint per leaf: "build flags"
  Buffer mail;   // the handshake mailboxes (ensure_mail): "build mailboxes"
  Buffer info;   // BuildInfo: "build info"
};

/// The build kernels' default work-group size on this device.
std::size_t default_build_local(const ContextImpl& ctx);

/// Fills `flags` with CLBVH_INVALID when it is (re)allocated for `count` words: what the build
/// kernels expect on entry and restore on exit.
void ensure_flags(ContextImpl& ctx, Buffer& flags, std::size_t count);
/// The same for the handshake mailboxes of `count` leaves (2 per internal node, CLBVH_MAIL_WORDS
/// words each; kernels/build/handshake.h, mail_put): every word CLBVH_INVALID when a build starts.
void ensure_mail(ContextImpl& ctx, Buffer& mail, std::size_t count);
/// ensure_flags and ensure_mail for `count` leaves, and the build info: what apetrei_build and
/// hlbvh_finish expect of the hierarchy scratch.
void ensure_hierarchy(ContextImpl& ctx, HierarchyScratch& s, std::size_t count);

/// Clusters for apetrei_build (HLBVH): no node merges across a position whose key differs from
/// the next one in key >> shift. count <= 1 builds the one tree over all primitives, as plain
/// Apetrei does (and then `first` and `records` are not used).
struct ApetreiClusters {
  std::uint32_t shift = 0;
  std::uint32_t count = 0;
  const Buffer* first = nullptr;  // uint[count + 1]: first sorted position of each cluster
  Buffer* records = nullptr;      // HlbvhCluster[count], written by the kernel
};

/// Sorted leaves per work-item of apetrei_build on CPU devices, where each work-item sweeps its
/// chunk and meets other work-items through atomic exchanges only at the chunk's edges
/// (kernels/build/apetrei.cl); 32 to 128 run alike (docs/DECISIONS.md).
inline constexpr std::size_t kApetreiChunk = 64;

/// The default work-group of apetrei_build on CPU devices (others: default_build_local). The
/// private stacks of a group's work-items lie side by side (8 KB each on PoCL), which small
/// groups likely keep in cache; 8 builds faster than 64 (docs/DECISIONS.md).
inline constexpr std::size_t kApetreiCpuLocal = 8;

/// The largest work-group of apetrei_build on devices other than GPUs (larger sizes, also
/// explicit ones, are lowered to it): see run_apetrei.
inline constexpr std::size_t kApetreiMaxLocal = 256;

/// An explicit BuildOptions::local_size `local` for a kernel whose contract lowers it
/// (apetrei_build, the HLBVH top-level kernels, the Stackless hash kernels): `local` lowered to
/// `max` and to ContextImpl::launch_limit, the lowered size recorded in
/// Stats::local_size_lowered (the least).
std::size_t lower_local(ContextImpl& ctx, BvhImpl& bvh, cl::Kernel& kernel, std::size_t local,
                        std::size_t max = SIZE_MAX);

/// The chunk apetrei_build runs with: 1 on GPUs; on CPU devices the tuning table's
/// "apetrei_chunk" entry (the suite sets it to check that every chunk gives the same tree),
/// else kApetreiChunk, at most CLBVH_APETREI_MAX_CHUNK.
std::uint32_t apetrei_chunk(ContextImpl& ctx, cl::Kernel& kernel);

/// The leaves and the hierarchy: gathers the sorted triangles (bvh.tris), then enqueues
/// apetrei_build over tree.keys (build, or refit keeping the collapse decisions of the build)
/// into tree.nodes and ws.hierarchy.info. Allocates the nodes on a build.
void run_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, BinaryTree& tree, bool refit,
                 const ApetreiClusters& clusters = {});

/// Builder::Apetrei (Apetrei 2014) after the sort: the radix tree over `keys` (moved into the
/// tree, which becomes bvh.tree) and bvh.info. Blocks until done; returns the device time (ms).
double build_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Buffer keys);

/// Refit of a radix tree: apetrei_build over the same keys. Blocks until done; fills bvh.info.
void refit_apetrei(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, RadixTree& tree);

/// The scratch of the HLBVH stages (lib/hlbvh.cpp): the cluster search and cut, the top levels'
/// work queues, the cluster_sah sweeps and the layout in the top tree's order.
struct HlbvhScratch {
  Buffer chunk_counts;  // uint per chunk of the boundary count, then its prefix sums
  Buffer header;      // uint[4]: HEADER_* in kernels/build/hlbvh.h (count, unchunked, bits, shift)
  Buffer first;       // uint[n + 1]: cluster starts as found, before the copy into the BVH
  Buffer histogram;   // uint[64]: cluster_sah's prefix histogram
  Buffer chunked;     // uint[]: cluster_sah's cluster starts cut into runs
  Buffer entries[2];  // TopEntry[C]: the cluster order, ping-pong between levels
  Buffer tasks[2];    // HlbvhTask[C / 2]: the work queues, ping-pong between levels
  Buffer level_counts;  // uint[(C + 3) kCountStride]: tasks per level of the top tree
  Buffer status;        // uint[2]: CLBVH_STATUS_HLBVH_* bits, the top tree's depth
  Buffer top_queue;     // uint[3]: the two-launch top levels' queue
  // cluster_sah's sweeps: the order within the units (also the layout's new order), boxes,
  // node lists and SAH slots per primitive.
  Buffer sah_order;
  Buffer sah_boxes;
  Buffer sah_list;
  Buffer sah_slots;
  // cluster_sah's layout in the top tree's order: each cluster's new place, the new cluster
  // starts and links, and the units' ends and links.
  Buffer layout_at;
  Buffer layout_first;
  Buffer layout_links;
  Buffer unit_ends;
  Buffer unit_links;
};

/// Device times (ms) of the HLBVH stages, read after the build has finished.
struct HlbvhTimes {
  double bottom_ms = 0;  // apetrei_build over the clusters
  double top_ms = 0;     // cluster scan, top-level levels, bottom-up finish
};

/// How the HLBVH top levels are launched, per context (ContextImpl::service): up to
/// top_group_max clusters in two launches (hlbvh_top_group, hlbvh_top_subtrees), above it one
/// launch per level (hlbvh_split). Unset: every count on a CPU (where the two launches win at
/// every cluster count, docs/DECISIONS.md), up to kGpuTopGroupMax elsewhere (a guess: a GPU's
/// levels are parallel where the two launches' subtrees are 128 serial walks). Tests set it to
/// force either path. A setting, not scratch: it stays per context.
struct HlbvhLaunch {
  static constexpr std::uint32_t kGpuTopGroupMax = 2048;
  std::optional<std::uint32_t> top_group_max;
};

/// Builder::Hlbvh after the Morton sort: finds the clusters (options.hlbvh.cluster_bits), builds
/// their subtrees with apetrei_build (or SAH sweeps) and the levels above by binned SAH
/// (kernels/build/hlbvh_*.cl). bvh.tree becomes an HlbvhTree, or with one cluster a RadixTree,
/// holding `keys`. Leaves bvh.info, stats.hlbvh.cluster_count and stats.hlbvh.top_depth filled in;
/// blocks until done.
HlbvhTimes build_hlbvh(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, Buffer keys,
                       const BuildOptions& options);

/// Refit of an HLBVH tree: the cluster subtrees (apetrei_build refit, or the sweeps' refit) and
/// then the top levels (hlbvh_finish), keeping the topology. Blocks until done; fills bvh.info.
void refit_hlbvh(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, HlbvhTree& tree);

}  // namespace clbvh::detail
