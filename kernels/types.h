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

CLBVH_NAMESPACE_END

#ifndef __OPENCL_C_VERSION__
static_assert(sizeof(clbvh::detail::BvhChild) == 32);
static_assert(sizeof(clbvh::detail::BvhNode) == 64);
static_assert(sizeof(clbvh::detail::TriVerts) == 36);
static_assert(sizeof(clbvh::detail::BuildInfo) == 64);
static_assert(offsetof(clbvh::detail::BvhChild, hi) == 16);
static_assert(sizeof(clbvh::detail::SceneBounds) == 48);
static_assert(offsetof(clbvh::detail::SceneBounds, centroid_lo) == 24);
#endif

#endif  // CLBVH_TYPES_H
