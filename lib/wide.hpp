// The wide-tree stage of build() and refit() (BuildOptions::width 4 and 8): the binary tree of
// Apetrei or Hlbvh collapsed into a WideTree on the device (kernels/build/wide.cl), and its
// refit. The format: kernels/types.h, "Wide BVHs".
#pragma once

#include <cstdint>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"

namespace clbvh::detail {

struct Workspace;

/// The scratch of the collapse and the refit: the sorted triangles (a wide Bvh does not keep
/// them), each level's binary nodes and internal-child counts and their prefix sums, the wide
/// nodes while their count is unknown, the per-node SAH terms read back for Stats.
struct WideScratch {
  Buffer tris;              // TriVerts[prim_count]: the sorted triangles, input of the leaf layout
  Buffer pending;           // uint per node of a level: the binary node each wide node opens
  Buffer next;              // uint per node of the next level (at most W per node of this one)
  Buffer counts;            // uint per node of a level: its internal children
  Buffer offsets;           // their exclusive prefix sums
  Buffer partials;          // the prefix sums' segment sums (a level above one work-group's)
  Buffer partial_offsets;   // and their prefix sums
  Buffer nodes;             // the wide nodes while the node count is unknown (copied out exactly)
  Buffer costs;             // float per wide node: its SAH terms (kernels/build/wide.cl, wide_cost)
  Buffer compressed_costs;  // float per node: the terms of its decoded boxes (wide_compress)
  Buffer root;              // float[7]: the root's area, then its box (lo.xyz, hi.xyz)
  Buffer total;             // uint: the next level's node count
  Buffer status;            // uint: CLBVH_WIDE_STATUS_* of the collapse and the compression
};

/// Collapses the binary tree in bvh.tree (a RadixTree or HlbvhTree; bvh.tris holds its sorted
/// triangles) into a WideTree of `width` (4 or 8), which replaces it: the binary nodes and keys
/// go back to the pool, bvh.tris moves into the scratch. Fills bvh.info as a build does (root 0,
/// root_count 0, depth = levels, inner_nodes = wide nodes, leaves, sah_cost of the wide tree
/// with cT = cI = 1 over the same boxes, divided by the root area). `compress` (width 8 only):
/// the nodes stored compressed (kernels/types.h) where every node encodes, WideTree::compressed
/// says whether they are, and sah_cost is then that of the decoded boxes (the root box stays
/// exact). Requires every binary leaf to hold at most `width` primitives (build() builds with
/// max_leaf_size <= width) and at most CLBVH_WIDE_MAX_PRIMS primitives. Blocks until done;
/// returns the device time (ms).
double build_wide(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, std::uint32_t width,
                  bool compress);

/// Refit of a wide tree after upload_mesh put the moved vertices in ws.mesh: gathers the sorted
/// triangles, rewrites the leaf triangles and recomputes every box level by level from the
/// deepest (same topology), a compressed tree's on full nodes in the scratch, compressed again
/// after (where a node no longer encodes, the tree keeps the full nodes from then on:
/// WideTree::compressed false). Fills bvh.info's box and SAH figures. Blocks until done.
void refit_wide(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, WideTree& tree);

}  // namespace clbvh::detail
