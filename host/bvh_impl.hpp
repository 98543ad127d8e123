// What a clbvh::Bvh holds: its device buffers and the figures of its build.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"
#include "kernels/types.h"

namespace clbvh::detail {

class BvhImpl {
 public:
  BvhImpl() = default;
  BvhImpl(const BvhImpl&) = delete;
  BvhImpl& operator=(const BvhImpl&) = delete;
  /// Gives the device buffers to the context's pool, for the next build of the same size.
  ~BvhImpl();

  // The pool of the context whose device holds the buffers. It also identifies that context:
  // the BVH keeps it alive, so no later context can have a pool at the same address (the
  // context itself may be gone).
  std::shared_ptr<BufferPool> owner_pool;
  Bvh::Stats stats;
  BuildInfo info{};  // as the build kernel reported it
  std::uint32_t prim_count = 0;
  std::uint32_t vertex_count = 0;
  unsigned max_leaf_size = 1;
  std::size_t local_size = 0;  // of the build kernel, 0: default

  // Device data used by traversal.
  Buffer nodes;  // BvhNode[prim_count - 1]; node info.root is the root when info.root_count == 0
  Buffer tris;   // TriVerts[prim_count]: triangle vertices in sorted order
  Buffer order;  // uint[prim_count]: the caller's triangle index at each sorted position
  // Kept for refit: the sorted Morton codes decide the parent of every node.
  Buffer keys;                        // uint or ulong [prim_count] (morton_bits 30 / 63)
  std::vector<glm::uvec3> triangles;  // host copy of the caller's triangles, for refit

  // HLBVH with two or more clusters (kept for refit; cluster_count <= 1 is a plain Apetrei tree).
  std::uint32_t cluster_count = 0;
  std::uint32_t cluster_shift = 0;  // cluster prefix = key >> cluster_shift
  Buffer cluster_first;  // uint[cluster_count + 1]: first sorted position of each cluster, then n
  Buffer clusters;       // HlbvhCluster[cluster_count]: each cluster's subtree root and figures
  Buffer cluster_link;   // uint2[cluster_count]: (parent split, side) of each cluster
  Buffer top_link;       // uint2[cluster_count - 1]: (parent split, side) of each top-level split
  // BuildOptions::hlbvh.cluster_sah: the cluster subtrees are SAH sweeps (hlbvh_cluster_sah), not
  // radix trees, so refit walks their reachable internal nodes, listed from each cluster's first
  // position, parents first (the keys then no longer give the topology).
  // With more than 32 primitives the clusters are laid out in the top tree's order first
  // (cluster_first and cluster_link are then by that order) and the units that the sweeps
  // rebuild are the maximal top-level subtrees of at most 32 primitives and the larger
  // clusters (kernels/build/hlbvh_layout.cl, hlbvh_units); otherwise the units are the clusters.
  bool cluster_sah = false;
  Buffer cluster_nodes;  // uint[prim_count] with cluster_sah
  std::uint32_t unit_count = 0;
  Buffer unit_first;  // uint[unit_count + 1]: first position of each unit, then prim_count
  Buffer unit_link;   // uint2[unit_count]: (parent split, side) of each unit

  // Binder-Keller stackless traversal (lib/stackless.cpp): the key -> node perfect hash of the
  // internal nodes with two internal children, built at the end of build() or by the first
  // Stackless query (bk_pending); refit keeps it (same topology).
  Buffer bk_heads;  // uint2[bk_buckets]: (table base, size | seed << 8), or (node, 1)
  Buffer bk_table;  // uint[bk_table_size]: the node of each used slot, CLBVH_INVALID elsewhere
  std::uint32_t bk_buckets = 0;      // 0: no hash (no internal node, or the stack fallback)
  std::uint32_t bk_bucket_seed = 0;  // seed of the bucket function h1
  std::uint32_t bk_table_size = 0;   // slots
  // The hash is still to be made: build() left it to the first Stackless query
  // (plan_stackless_hash in lib/stackless.cpp).
  bool bk_pending = false;

  // Builder::Implicit (lib/implicit.cpp): the boxes of the ostensibly-implicit tree, nothing
  // else; `nodes` and `keys` stay empty (refit needs only the order).
  bool implicit = false;
  std::uint32_t implicit_shift = 0;  // log2 of the primitives per leaf
  bool implicit_quantize = false;    // BuildOptions::implicit.quantize (refit keeps asking)
  bool implicit_quantized = false;   // the boxes are quantised (else full precision)
  // Full precision: float[6] per real node (lo.xyz, hi.xyz), memory order (kernels/types.h).
  // Quantised: uchar[12] per internal node, its children's boxes on their frame's grid.
  Buffer boxes;
  Buffer frames;  // quantised: uint4 per frame record (kernels/types.h, OibvhFrames)

  /// Throws Error unless `ctx` is the context this BVH was built on (and still alive).
  void check_owner(const ContextImpl& ctx, std::string_view call) const {
    if (!owner_pool || owner_pool != ctx.pool()) {
      throw Error(std::string(call) + ": this Bvh was built on another Context (or is empty " +
                  "by default construction); use the Context that built it");
    }
  }

  /// Every device buffer the BVH owns (a new buffer must be listed here).
  auto buffers() {
    return std::array{&nodes,     &tris,         &order,    &keys,          &cluster_first,
                      &clusters,  &cluster_link, &top_link, &cluster_nodes, &unit_first,
                      &unit_link, &bk_heads,     &bk_table, &boxes,         &frames};
  }

  /// The device bytes of the BVH: its buffers (nodes, sorted triangles, order, keys, HLBVH
  /// clusters, the stackless traversal's hash, the implicit tree's boxes and frames) and the build
  /// info.
  std::size_t device_bytes() const;
};

inline BvhImpl::~BvhImpl() {
  if (!owner_pool) return;
  for (Buffer* buffer : buffers()) owner_pool->give(*buffer);
}

inline std::size_t BvhImpl::device_bytes() const {
  std::size_t bytes = sizeof(BuildInfo);
  for (const Buffer* buffer : const_cast<BvhImpl*>(this)->buffers()) bytes += buffer->capacity;
  return bytes;
}

}  // namespace clbvh::detail
