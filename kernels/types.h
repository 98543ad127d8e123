// Structs that cross between host and device. This file compiles as OpenCL C (prepended to
// every program) and as C++ (included by host code), so the layouts cannot drift; the C++ side
// checks sizes and offsets with static_assert.
#ifndef CLBVH_TYPES_H
#define CLBVH_TYPES_H

#ifdef __OPENCL_C_VERSION__
#define CLBVH_NAMESPACE_BEGIN
#define CLBVH_NAMESPACE_END
#else
#include <cstddef>
#include <cstdint>
#define CLBVH_NAMESPACE_BEGIN namespace clbvh::detail {
#define CLBVH_NAMESPACE_END }
#endif

CLBVH_NAMESPACE_BEGIN

#ifndef __OPENCL_C_VERSION__
using uint = std::uint32_t;
#endif

/// The reduction result of the bounds stage: the box of all triangles and the box of their
/// centroids, each as lower and upper corner. Empty boxes are (+inf, -inf).
typedef struct SceneBounds {
  float scene_lo[3];     // 12 bytes
  float scene_hi[3];     // 12 bytes
  float centroid_lo[3];  // 12 bytes
  float centroid_hi[3];  // 12 bytes
} SceneBounds;

/// A child reference that points nowhere (the missing second child of a one-leaf tree, the
/// root of an empty tree).
#define CLBVH_INVALID 0xFFFFFFFFu

/// One child of a binary BVH node as its parent stores it: traversal tests both children of a
/// node from one 64-byte fetch.
typedef struct BvhChild {
  float lo[3];  // 12 bytes: lower corner of the child's box
  uint ref;     // 4 bytes: count == 0: internal node index (CLBVH_INVALID: no child);
                //          count > 0: first primitive of the leaf, in sorted order
  float hi[3];  // 12 bytes: upper corner of the child's box
  uint count;   // 4 bytes: primitives in the leaf, 0 for an internal node
} BvhChild;

/// An internal node of a binary BVH: the boxes and references of its two children.
typedef struct BvhNode {
  BvhChild child[2];  // 64 bytes
} BvhNode;

/// A triangle's vertices, stored in the BVH's sorted primitive order for traversal.
typedef struct TriVerts {
  float v[9];  // 36 bytes: a.xyz, b.xyz, c.xyz
} TriVerts;

/// What a builder reports back from the device in one read: the root and the tree's figures,
/// aggregated bottom-up in the build kernel.
typedef struct BuildInfo {
  uint root;            // root child reference as in BvhChild (ref, count) below
  uint root_count;      // 0: the root is internal node `root`; > 0: the root is a leaf
  uint depth;           // levels of internal nodes on the longest root-leaf path (leaf root: 0)
  uint inner_nodes;     // reachable internal nodes
  uint leaves;          // reachable leaves
  float root_lo[3];     // the root box
  float root_hi[3];
  float sah_cost;       // cT * sum of inner areas + cI * sum of leaf area * count, / root area
  uint status;          // 0 when the build succeeded; see CLBVH_STATUS_*
  uint pad[3];
} BuildInfo;

/// Bits of the traversal/build status words.
#define CLBVH_STATUS_STACK_OVERFLOW 1u

/// One HLBVH cluster as the Apetrei kernel leaves it: the root of the cluster's subtree (the
/// first 32 bytes are a BvhChild, so it can be stored into a parent slot as is) and the
/// figures of that subtree, which the top-level pass adds up.
typedef struct HlbvhCluster {
  float lo[3];  // 12 bytes: lower corner of the cluster's box
  uint ref;     // 4 bytes: as BvhChild::ref: the subtree's root node, or its first primitive
  float hi[3];  // 12 bytes: upper corner of the cluster's box
  uint count;   // 4 bytes: as BvhChild::count: 0 for an internal root, else the leaf's size
  float cost;   // 4 bytes: SAH cost of the subtree, not yet divided by the root area
  uint height;  // 4 bytes: internal levels of the subtree (a leaf: 0)
  uint inner;   // 4 bytes: internal nodes of the subtree
  uint leaves;  // 4 bytes: leaves of the subtree
} HlbvhCluster;

/// Bits of BuildInfo::status set by the HLBVH top-level build (internal errors, never expected).
#define CLBVH_STATUS_HLBVH_PARTITION 2u

/// The most bins per axis of an HLBVH top-level split (BuildOptions::top_bins); the kernel's
/// private bin arrays are sized by it.
#define CLBVH_HLBVH_MAX_BINS 32u

/// HLBVH top-level ranges of at most this many clusters are finished by the work-item that
/// makes them, so every queued task below the root holds more.
#define CLBVH_HLBVH_SMALL_RANGE 16u

/// What the key -> node perfect hash of the Binder-Keller traversal (kernels/traverse_bk.cl)
/// reports back from the device in one read.
typedef struct BkHashReport {
  uint entries;     // keys hashed: reachable internal nodes with two internal children
  uint table_size;  // second-level slots over all buckets (sum of size^2), saturated at 2^32 - 1
  uint status;      // 0, or CLBVH_STATUS_BK_* bits
  uint reachable;   // internal nodes reached from the root (must be BuildInfo::inner_nodes)
} BkHashReport;

/// The most keys one bucket of that hash may hold (its seed search keeps them in private arrays).
#define CLBVH_BK_MAX_BUCKET 24u

/// Bits of BkHashReport::status: a bucket above CLBVH_BK_MAX_BUCKET keys; a bucket for which no
/// second-level seed separated the keys (both: try another bucket seed); a node deeper than
/// the tree's reported depth (no hash for that tree).
#define CLBVH_STATUS_BK_BUCKET_OVERSIZE 4u
#define CLBVH_STATUS_BK_NO_SEED 8u
#define CLBVH_STATUS_BK_TOO_DEEP 16u

CLBVH_NAMESPACE_END

#ifndef __OPENCL_C_VERSION__
static_assert(sizeof(clbvh::detail::BvhChild) == 32);
static_assert(sizeof(clbvh::detail::BvhNode) == 64);
static_assert(sizeof(clbvh::detail::TriVerts) == 36);
static_assert(sizeof(clbvh::detail::BuildInfo) == 64);
static_assert(offsetof(clbvh::detail::BvhChild, hi) == 16);
static_assert(sizeof(clbvh::detail::SceneBounds) == 48);
static_assert(offsetof(clbvh::detail::SceneBounds, centroid_lo) == 24);
static_assert(sizeof(clbvh::detail::HlbvhCluster) == 48);
static_assert(offsetof(clbvh::detail::HlbvhCluster, hi) == offsetof(clbvh::detail::BvhChild, hi));
static_assert(offsetof(clbvh::detail::HlbvhCluster, count) ==
              offsetof(clbvh::detail::BvhChild, count));
static_assert(sizeof(clbvh::detail::BkHashReport) == 16);
#endif

#endif  // CLBVH_TYPES_H
