// What the HLBVH programs share (build/hlbvh_clusters.cl, build/hlbvh_top.cl,
// build/hlbvh_finish.cl, build/hlbvh_cluster_sah.cl, build/hlbvh_layout.cl): the numbering of
// the top tree, its tasks and entries, the binning, and the words of the HLBVH header.
#ifndef CLBVH_BUILD_HLBVH_H
#define CLBVH_BUILD_HLBVH_H

// Numbering: cluster j covers sorted positions [first[j], first[j + 1]) (first[C] = n). The top
// tree over the C clusters has C - 1 internal nodes. Each is a split of a range of the final
// cluster order: the node whose children hold cluster positions [b, b + nl) and [b + nl, e) is
// split s = b + nl - 1, and distinct nodes have distinct splits in [0, C - 2]. Split s is stored
// in node slot first[s + 1] - 1, the last position of cluster s: a position that ends a
// cluster, which no bottom-level tree uses (build/apetrei.cl), so the C - 1 top nodes fill exactly
// the C - 1 free slots of the same BvhNode array.

// Task counts per level, one per 64-byte line: the counter that the launch raises and the
// count that all its work-items read stay on different lines.
#define LEVEL_COUNT(counts, level) ((counts)[16 * (level)])

// One task of the work queue: a range of the cluster order that becomes one top-level node.
typedef struct HlbvhTask {
  uint begin;   // first position of the range in the cluster order
  uint end;     // one past the last; end - begin >= 2
  uint parent;  // the parent's split, or CLBVH_INVALID for the root
  uint side;    // 0: the parent's left child, 1: its right child
  float lo[3];  // box of the range's cluster centroids (the binning range)
  float hi[3];
} HlbvhTask;

// A cluster in the top-level order: its box and index, moved along with the partitions so
// that each level reads its clusters in sequence.
typedef struct TopEntry {
  float lo[3];  // the cluster's box
  uint id;      // the cluster's index (Morton order)
  float hi[3];
  uint unused;
} TopEntry;

// The centroid by which a cluster is binned: the centre of its box (halves first, so that no
// finite box overflows; hlbvh_init computes the same).
inline float3 entry_center(__global const TopEntry* e) {
  return vload3(0, e->lo) * 0.5f + vload3(0, e->hi) * 0.5f;
}

// One child's figures, as ChildAux in build/apetrei.cl.
typedef struct TopAux {
  float cost;
  uint height;
  uint inner;
  uint leaves;
} TopAux;

// A top-level child's words in its mailbox at the parent (build/handshake.h, mail_put; the scratch
// of apetrei_build, used here only at the top-level slots): box, SAH cost, figures and the
// top-level height below it.
#define TOP_MAIL_WORDS 11u

inline float axis_of(float3 v, uint axis) { return axis == 0 ? v.x : (axis == 1 ? v.y : v.z); }

// The bin of coordinate x over [lo, lo + bins / scale): one function for binning and for
// partitioning, so both put every cluster on the same side (Embree issue 489 is the bug a
// float plane test next to an integer bin mapping makes).
inline uint bin_of(float x, float lo, float scale, uint bins) {
  return min(convert_uint_sat_rtz((x - lo) * scale), bins - 1);
}

// The words of the HLBVH header (lib/hlbvh.cpp): the cluster (or unit) count, the cluster
// count before hlbvh_chunk_clusters, the cluster bits and the shift (prefix = key >> shift).
#define HEADER_COUNT 0
#define HEADER_UNCHUNKED 1
#define HEADER_BITS 2
#define HEADER_SHIFT 3

#endif  // CLBVH_BUILD_HLBVH_H
