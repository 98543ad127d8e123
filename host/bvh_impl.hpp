// What a clbvh::Bvh holds: what every tree has (the owner pool, Stats, counts, the sorted
// triangles and their order, the host copy of the triangles for refit, the build info), and
// the tree kind as a type with exactly the device buffers of that kind (TreeKind). No flag
// says what kind a tree is; buffers() and device_bytes() follow from the kind.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <type_traits>
#include <variant>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"
#include "kernels/types.h"

namespace clbvh::detail {

/// The key -> node perfect hash of Binder-Keller stackless traversal (lib/stackless.cpp) over
/// a binary tree's internal nodes with two internal children: built at the end of build() or
/// by the first Stackless query (`pending`); refit keeps it (same topology).
struct StacklessHash {
  Buffer heads;  // uint2[buckets]: (table base, size | seed << 8), or (node, 1)
  Buffer table;  // uint[table_size]: the node of each used slot, CLBVH_INVALID elsewhere
  std::uint32_t buckets = 0;      // 0: no hash (no internal node, or the stack fallback)
  std::uint32_t bucket_seed = 0;  // seed of the bucket function h1
  std::uint32_t table_size = 0;   // slots
  // Still to be made: build() left it to the first Stackless query (plan_stackless_hash).
  bool pending = false;
};

/// What every binary tree (BvhNode records) has: the nodes, the sorted Morton codes kept for
/// refit (they decide the parent of every node), and the stackless traversal's hash.
struct BinaryTree {
  Buffer nodes;  // BvhNode[prim_count - 1]; info.root is the root when info.root_count == 0
  Buffer keys;   // uint or ulong [prim_count] (morton_bits 30 / 63)
  StacklessHash hash;
};

/// A binary radix tree over all primitives: Builder::Apetrei (Apetrei 2014), or HLBVH when the
/// codes give one cluster.
struct RadixTree : BinaryTree {};

/// BuildOptions::hlbvh.cluster_sah: the cluster subtrees are SAH sweeps (hlbvh_cluster_sah),
/// not radix trees, so refit walks their reachable internal nodes, listed from each cluster's
/// first position, parents first (the keys then no longer give the topology). With more than
/// 32 primitives the clusters are laid out in the top tree's order first (cluster_first and
/// cluster_link are then by that order) and the units that the sweeps rebuild are the maximal
/// top-level subtrees of at most 32 primitives and the larger clusters
/// (kernels/build/hlbvh_layout.cl, hlbvh_units); otherwise the units are the clusters (unit_count
/// 0).
struct SahUnits {
  Buffer cluster_nodes;  // uint[prim_count]
  std::uint32_t unit_count = 0;
  Buffer unit_first;  // uint[unit_count + 1]: first position of each unit, then prim_count
  Buffer unit_link;   // uint2[unit_count]: (parent split, side) of each unit
};

/// An HLBVH tree of two or more clusters (Pantaleoni & Luebke 2010): cluster subtrees under
/// binned-SAH top levels, the cluster records and links kept for refit.
struct HlbvhTree : BinaryTree {
  std::uint32_t cluster_count = 0;  // >= 2
  std::uint32_t cluster_shift = 0;  // cluster prefix = key >> cluster_shift
  Buffer cluster_first;  // uint[cluster_count + 1]: first sorted position of each cluster, then n
  Buffer clusters;       // HlbvhCluster[cluster_count]: each cluster's subtree root and figures
  Buffer cluster_link;   // uint2[cluster_count]: (parent split, side) of each cluster
  Buffer top_link;       // uint2[cluster_count - 1]: (parent split, side) of each top-level split
  std::optional<SahUnits> sah;  // with BuildOptions::hlbvh.cluster_sah
};

/// Builder::Implicit (Chitalu, Dubach & Komura 2020): the boxes of the ostensibly-implicit
/// tree, nothing else (refit needs only the order).
struct ImplicitTree {
  std::uint32_t shift = 0;  // log2 of the primitives per leaf
  bool quantize = false;    // BuildOptions::implicit.quantize (refit keeps asking)
  bool quantized = false;   // the boxes are quantised (else full precision)
  // Full precision: float[6] per real node (lo.xyz, hi.xyz), memory order (kernels/types.h).
  // Quantised: uchar[12] per internal node, its children's boxes on their frame's grid.
  Buffer boxes;
  Buffer frames;  // quantised: uint4 per frame record (kernels/types.h, OibvhFrames)
};

/// BuildOptions::width 4 or 8: the binary tree of Apetrei or Hlbvh collapsed into wide nodes
/// (kernels/types.h, "Wide BVHs"; build/wide.cl), its leaves' triangles lane-wise. The binary
/// nodes and the Morton codes are not kept: refit recomputes the boxes level by level, from the
/// deepest, over the same topology. BvhImpl::tris is empty (the sorted triangles are scratch).
struct WideTree {
  std::uint32_t width = 4;  // 4 or 8
  bool compressed = false;  // BuildOptions::wide.compress: CLBVH_WIDE_COMPRESSED_WORDS per node
  Buffer nodes;             // 7 width 32-bit words per node (or compressed), level by level
  Buffer leaf_tris;         // float[9 prim_count + CLBVH_WIDE_LEAF_PAD], leaf-major and lane-wise
  // The first node of each level from the root, then the node count: level l holds the nodes
  // [level_first[l], level_first[l + 1]).
  std::vector<std::uint32_t> level_first;
};

/// A tree of no triangles (or a Bvh not built yet): no device buffer.
struct EmptyTree {};

using TreeKind = std::variant<EmptyTree, RadixTree, HlbvhTree, ImplicitTree, WideTree>;

/// Visits a variant with one lambda per alternative (std::visit(Overloaded{...}, v)).
template <class... F>
struct Overloaded : F... {
  using F::operator()...;
};
template <class... F>
Overloaded(F...) -> Overloaded<F...>;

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
  // Triangles one leaf test takes at once, for the builders' SAH collapse (leaf_sah_cost in
  // kernels/build/shared.h): 1, or the width of a wide tree.
  unsigned leaf_lanes = 1;
  std::size_t local_size = 0;  // of the build kernel, 0: default

  // Device data every tree kind has, used by traversal.
  Buffer tris;   // TriVerts[prim_count]: triangle vertices in sorted order
  Buffer order;  // uint[prim_count]: the caller's triangle index at each sorted position
  std::vector<glm::uvec3> triangles;  // host copy of the caller's triangles, for refit

  TreeKind tree;

  /// The binary tree (RadixTree or HlbvhTree), or null for an implicit, wide or empty tree.
  BinaryTree* binary() {
    return std::visit(
        [](auto& t) -> BinaryTree* {
          if constexpr (std::is_base_of_v<BinaryTree, std::remove_reference_t<decltype(t)>>) {
            return &t;
          } else {
            return nullptr;
          }
        },
        tree);
  }
  const BinaryTree* binary() const { return const_cast<BvhImpl*>(this)->binary(); }
  /// The wide tree, or null.
  WideTree* wide() { return std::get_if<WideTree>(&tree); }
  const WideTree* wide() const { return std::get_if<WideTree>(&tree); }
  /// The implicit tree, or null.
  ImplicitTree* implicit() { return std::get_if<ImplicitTree>(&tree); }
  const ImplicitTree* implicit() const { return std::get_if<ImplicitTree>(&tree); }

  /// Throws Error unless `ctx` is the context this BVH was built on (and still alive).
  void check_owner(const ContextImpl& ctx, std::string_view call) const {
    if (!owner_pool || owner_pool != ctx.pool()) {
      throw Error(std::string(call) + ": this Bvh was built on another Context (or is empty " +
                  "by default construction); use the Context that built it");
    }
  }

  /// Calls f(Buffer&) on every device buffer the BVH owns: the nodes, the sorted triangles and
  /// order, then those of its kind (a new buffer of a kind must be listed here).
  template <class F>
  void buffers(F&& f);

  /// The device bytes of the BVH: its buffers (buffers()) and the build info.
  std::size_t device_bytes() const;
};

template <class F>
void BvhImpl::buffers(F&& f) {
  BinaryTree* bin = binary();
  if (bin) f(bin->nodes);
  f(tris);
  f(order);
  std::visit(
      Overloaded{
          [&](EmptyTree&) {}, [&](RadixTree& t) { f(t.keys); },
          [&](HlbvhTree& t) {
            for (Buffer* b :
                 {&t.keys, &t.cluster_first, &t.clusters, &t.cluster_link, &t.top_link}) {
              f(*b);
            }
            if (t.sah) {
              for (Buffer* b : {&t.sah->cluster_nodes, &t.sah->unit_first, &t.sah->unit_link}) {
                f(*b);
              }
            }
          },
          [&](ImplicitTree& t) {
            f(t.boxes);
            f(t.frames);
          },
          [&](WideTree& t) {
            f(t.nodes);
            f(t.leaf_tris);
          }},
      tree);
  if (bin) {
    f(bin->hash.heads);
    f(bin->hash.table);
  }
}

inline BvhImpl::~BvhImpl() {
  if (!owner_pool) return;
  buffers([&](Buffer& buffer) { owner_pool->give(buffer); });
}

inline std::size_t BvhImpl::device_bytes() const {
  std::size_t bytes = sizeof(BuildInfo);
  const_cast<BvhImpl*>(this)->buffers([&](const Buffer& buffer) { bytes += buffer.capacity; });
  return bytes;
}

}  // namespace clbvh::detail
