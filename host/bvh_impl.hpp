// What a clbvh::Bvh holds: its device buffers and the figures of its build.
#pragma once

#include <cstdint>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"
#include "kernels/types.h"

namespace clbvh::detail {

class BvhImpl {
 public:
  const ContextImpl* owner = nullptr;  // the context whose device holds the buffers
  Bvh::Stats stats;
  BuildInfo info{};                    // as the build kernel reported it
  std::uint32_t prim_count = 0;
  std::uint32_t vertex_count = 0;
  unsigned max_leaf_size = 1;
  std::size_t local_size = 0;  // of the build kernel, 0: default

  // Device data used by traversal.
  Buffer nodes;  // BvhNode[prim_count - 1]; node info.root is the root when info.root_count == 0
  Buffer tris;   // TriVerts[prim_count]: triangle vertices in sorted order
  Buffer order;  // uint[prim_count]: the caller's triangle index at each sorted position
  // Kept for refit: the sorted Morton codes decide the parent of every node.
  Buffer keys;   // uint or ulong [prim_count] (morton_bits 30 / 63)
  std::vector<glm::uvec3> triangles;  // host copy of the caller's triangles, for refit

  /// Throws Error unless `ctx` is the context this BVH was built on.
  void check_owner(const ContextImpl& ctx, std::string_view call) const {
    if (owner != &ctx) {
      throw Error(std::string(call) + ": this Bvh was built on another Context (or is empty " +
                  "by default construction); use the Context that built it");
    }
  }

  /// The device bytes of the BVH: nodes, sorted triangles, order, keys, info.
  std::size_t device_bytes() const {
    return nodes.capacity + tris.capacity + order.capacity + keys.capacity + sizeof(BuildInfo);
  }
};

}  // namespace clbvh::detail
