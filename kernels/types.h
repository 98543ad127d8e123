// Structs that cross between host and device. This file compiles as OpenCL C (prepended to
// every program) and as C++ (included by host code), so the layouts cannot drift; the C++ side
// checks sizes and offsets with static_assert.
#ifndef CLBVH_TYPES_H
#define CLBVH_TYPES_H

#include "math/shared.h"

#ifdef __OPENCL_C_VERSION__
#define CLBVH_NAMESPACE_BEGIN
#define CLBVH_NAMESPACE_END
#else
#include <bit>
#include <cmath>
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
  uint root;         // root child reference as in BvhChild (ref, count) below
  uint root_count;   // 0: the root is internal node `root`; > 0: the root is a leaf
  uint depth;        // levels of internal nodes on the longest root-leaf path (leaf root: 0)
  uint inner_nodes;  // reachable internal nodes
  uint leaves;       // reachable leaves
  float root_lo[3];  // the root box
  float root_hi[3];
  float sah_cost;  // cT * sum of inner areas + cI * sum of leaf area * count, / root area
  uint status;     // 0 when the build succeeded; see CLBVH_STATUS_*
  uint pad[3];
} BuildInfo;

/// The scalars of one apetrei_build launch (build/apetrei.cl says what each one steers), by
/// value as the kernel's first argument; the buffers stay arguments of their own.
typedef struct ApetreiParams {
  uint wide;           // 4 bytes: nonzero: the keys are ulong (63-bit codes), else uint
  uint n;              // 4 bytes: primitives (sorted leaves), >= 1
  uint max_leaf;       // 4 bytes: collapse subtrees of at most this many primitives (<= 1: never)
  uint refit;          // 4 bytes: nonzero keeps the stored collapse decisions, boxes only
  uint cluster_shift;  // 4 bytes: prefix = key >> cluster_shift with clusters
  uint cluster_count;  // 4 bytes: >= 2: clusters end where the prefix changes; <= 1: one tree
  uint chunk;          // 4 bytes: sorted leaves per work-item, 1 .. CLBVH_APETREI_MAX_CHUNK
  uint leaf_lanes;     // 4 bytes: triangles a leaf test takes at once (1; a wide tree's width)
} ApetreiParams;

/// The scalars of one traversal launch over a binary BVH (trace/stack.cl, trace/packet.cl,
/// trace/stackless.cl), by value as the kernel's first argument; read once into locals.
typedef struct TraceLaunch {
  uint ray_count;   // 4 bytes: rays; work-items at or past it do nothing
  uint root;        // 4 bytes: BuildInfo::root
  uint root_count;  // 4 bytes: BuildInfo::root_count (0: internal node root; > 0: a leaf root)
} TraceLaunch;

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
/// A depth-first walk of hlbvh_top_subtrees ran out of its pending tasks (not reached by its
/// bound; the tree is then incomplete and build() throws).
#define CLBVH_STATUS_HLBVH_PENDING 256u

/// The most bins per axis of an HLBVH top-level split (BuildOptions::hlbvh.top_bins); the kernel's
/// private bin arrays are sized by it.
#define CLBVH_HLBVH_MAX_BINS 32u

/// HLBVH top-level ranges of at most this many clusters are finished by the work-item that
/// makes them, so every queued task below the root holds more.
#define CLBVH_HLBVH_SMALL_RANGE 16u

/// The most sorted leaves one work-item of apetrei_build sweeps (its private stack of nodes
/// waiting for their right sibling has this many entries on CPU devices; GPUs sweep one).
#define CLBVH_APETREI_MAX_CHUNK 128u

/// 32-bit words of one handshake mailbox of the bottom-up builds (build/handshake.h, mail_put):
/// a child's box, SAH cost and figures, left at its parent for the sibling that arrives second.
/// Two per internal node (one per child side); CLBVH_INVALID in every word between builds.
#define CLBVH_MAIL_WORDS 12u

/// What the key -> node perfect hash of the Binder-Keller traversal (build/bk_hash.cl)
/// reports back from the device in one read.
typedef struct BkHashReport {
  uint entries;     // keys hashed: reachable internal nodes with two internal children
  uint table_size;  // second-level slots over all buckets (sum of size^2), saturated at 2^32 - 1
  uint status;      // 0, or CLBVH_STATUS_BK_* bits
  uint reachable;   // internal nodes reached from the root (must be BuildInfo::inner_nodes)
} BkHashReport;

/// The most keys one bucket of that hash may hold (its seed search keeps them in private arrays).
#define CLBVH_BK_MAX_BUCKET 24u

/// The scalars of one attempt at the hash (traverse_bk_keys and traverse_bk_tables,
/// build/bk_hash.cl), by value as each kernel's first argument; the host fills it once per attempt.
typedef struct BkHashParams {
  uint root;           // 4 bytes: the tree's root, an internal node
  uint top_levels;     // 4 bytes: L: the key walk runs 2^L work-items
  uint max_up;         // 4 bytes: the most levels an internal node may lie below the root
  uint bucket_seed;    // 4 bytes: h1's seed (the attempt)
  uint buckets;        // 4 bytes: B, the buckets of h1
  uint pool_capacity;  // 4 bytes: entries per pool group, <= CLBVH_BK_POOL_SIZE
  uint block;          // 4 bytes: buckets per work-item of the scan and the tables
  uint capacity;       // 4 bytes: slots of the scratch table
} BkHashParams;

/// Where the hash build keeps each bucket's keys until its seed search (build/bk_hash.cl, "Hash
/// construction"): the first CLBVH_BK_STASH keys of a bucket in its own stash, the later ones
/// in a pool of CLBVH_BK_POOL_SIZE entries shared by a group of CLBVH_BK_POOL_BUCKETS buckets.
#define CLBVH_BK_STASH 2u
#define CLBVH_BK_POOL_BUCKETS 16u
#define CLBVH_BK_POOL_SIZE 16u

/// Bits of BkHashReport::status: a bucket above CLBVH_BK_MAX_BUCKET keys; a bucket for which no
/// second-level seed separated the keys; a table above 4 slots per key + 64 or above the
/// scratch table's capacity; a pool of later keys that overflowed (all four: try another
/// bucket seed); a node deeper than the tree's reported depth (no hash for that tree).
#define CLBVH_STATUS_BK_BUCKET_OVERSIZE 4u
#define CLBVH_STATUS_BK_NO_SEED 8u
#define CLBVH_STATUS_BK_TOO_DEEP 16u
#define CLBVH_STATUS_BK_TABLE_LARGE 64u
#define CLBVH_STATUS_BK_POOL_FULL 128u

// ---- Wide BVHs (BuildOptions::width 4 and 8) -------------------------------------------
//
// The binary tree of an explicit builder collapsed into a tree of up to W = 4 or 8 children
// per node (build/wide.cl): each wide node is a binary node whose descendants were opened,
// largest surface area first, until it holds W children or none is left to open (the greedy
// collapse of Wald, Benthin & Boulos 2008, "Getting Rid of Packets: Efficient SIMD Single-Ray
// Traversal using Multi-branching BVHs", as Embree does). The binary builder's leaves (SAH-collapsed to at most W primitives) are the wide
// tree's leaves. Node w is 7 W 32-bit words, lane-wise so that one node test is six vector
// operations on floatW:
//   words [0 W, 1 W):  lo.x of children 0 .. W - 1     [3 W, 4 W):  hi.x
//         [1 W, 2 W):  lo.y                              [4 W, 5 W):  hi.y
//         [2 W, 3 W):  lo.z                              [5 W, 6 W):  hi.z
//         [6 W, 7 W):  the child words (CLBVH_WIDE_*)
// A missing child has the box (+inf, -inf), which no ray enters, and the word CLBVH_INVALID.
// Node 0 is the root (also when it holds one leaf). Nodes are stored level by level from the
// root; within a level in the order their parents' slots name them.
//
// Leaf triangles are stored leaf-major and lane-wise, in the sorted primitive order: the leaf
// of sorted positions [first, first + count) owns floats [9 first, 9 (first + count)), which
// hold component k (0-8: a.x, a.y, a.z, b.x, ..., c.z) of its triangle j at 9 first + k count
// + j. A floatW load at 9 first + k count reads the leaf's triangles in lanes 0 .. count - 1
// (the lanes above hold the next components, masked off); the buffer has 8 floats of padding
// so the last load stays inside it.

/// Child words of a wide node: bit 31 clear: the child is internal node `word`; bit 31 set: a
/// leaf of CLBVH_WIDE_LEAF_COUNT(word) (1-8) primitives from sorted position
/// CLBVH_WIDE_LEAF_FIRST(word). CLBVH_INVALID: no child. So a wide tree holds at most
/// CLBVH_WIDE_MAX_PRIMS primitives.
#define CLBVH_WIDE_LEAF_BIT 0x80000000u
#define CLBVH_WIDE_LEAF(first, count) \
  (CLBVH_WIDE_LEAF_BIT | (((uint)(count)-1u) << 28) | (uint)(first))
#define CLBVH_WIDE_LEAF_FIRST(word) ((word)&0x0FFFFFFFu)
#define CLBVH_WIDE_LEAF_COUNT(word) ((((word) >> 28) & 7u) + 1u)
#define CLBVH_WIDE_MAX_PRIMS 0x0FFFFFFFu
/// Floats of padding after the leaf triangles (one floatW load past the last component).
#define CLBVH_WIDE_LEAF_PAD 8u
/// The widest node.
#define CLBVH_WIDE_MAX 8u

/// Compressed 8-wide nodes (BuildOptions::wide.compress): 24 32-bit words (96 bytes) per node
/// instead of 56, the children's boxes quantised to 8 bits per plane on a power-of-two grid
/// over the node's own box (Ylitie, Karras & Laine 2017, "Efficient Incoherent Ray Traversal on
/// GPUs Through Compressed Wide BVHs", section 3.1; the child words stay 32 bits each, so that a
/// leaf keeps its sorted range, which the paper's 80 bytes give up for reordered triangles):
///   words 0-2:   the origin p (float x, y, z), the lower corner of the node's box
///   word 3:      byte a (a = 0, 1, 2): e_a + 127, the grid step 2^e_a of axis a; byte 3: 0
///   words 4-15:  the quantised planes, 8 bytes each, byte c for child c: lo.x (words 4-5),
///                lo.y (6-7), lo.z (8-9), hi.x (10-11), hi.y (12-13), hi.z (14-15)
///   words 16-23: the child words, as in the full node
/// Child c's box on axis a is lo = p_a + (float)qlo * 2^e_a, hi = p_a + (float)qhi * 2^e_a, the
/// product exact and the sum rounded to nearest (no contraction), which is how the traversal
/// decodes it: the builder takes for qlo (qhi) the largest (smallest) byte whose decoded value
/// is <= (>=) the exact plane, so every decoded box contains its child's exact box and no ray
/// misses what it hits with exact boxes (the same hits, bit for bit). A missing child has the
/// word CLBVH_INVALID and zero bytes.
#define CLBVH_WIDE_COMPRESSED_WORDS 24u
#define CLBVH_WIDE_EXPONENT_BIAS 127

/// The scalars of one level of the wide collapse and refit (build/wide.cl), by value.
typedef struct WideLevel {
  uint width;       // 4 bytes: W, 4 or 8
  uint first;       // 4 bytes: the level's first wide node
  uint count;       // 4 bytes: nodes of the level (work-items at or past it do nothing)
  uint next_first;  // 4 bytes: the next level's first wide node (collapse only)
} WideLevel;

/// The collapse's status word (build/wide.cl, wide_collapse_open): a binary leaf held more
/// than W primitives (an internal error: build() asks the builder for leaves of at most W).
#define CLBVH_WIDE_STATUS_LEAF 1u
/// wide_compress: some axis of some node has no grid that reaches its box within the float
/// range (an extent that overflows, a box near FLT_MAX): the tree keeps its full nodes.
#define CLBVH_WIDE_STATUS_UNCOMPRESSED 2u

// ---- Ostensibly-implicit tree (Chitalu, Dubach, Komura 2020, "Binary Ostensibly-Implicit
// Trees for Fast Collision Detection", CGF 39(2), section 4) ------------------------------
//
// A perfect binary tree over t = ceil(n / 2^leaf_shift) leaves in index space: leaf p holds
// the sorted positions [p * 2^leaf_shift, min((p + 1) * 2^leaf_shift, n)). Nodes carry their
// implicit index i, the level-order (heap) number from 0 at the root: children 2i + 1 and
// 2i + 2, parent (i - 1) / 2, level floor(log2(i + 1)); the leaves are the level
// L = ceil(log2 t). The v = 2^L - t rightmost leaves and every node above only them are
// virtual and never stored: level l holds its 2^l - (v >> (L - l)) leftmost nodes, and memory
// is level order with the virtual nodes left out, so
//   mem(i) = i - (2k - popcount(k)),  k = v >> (L - l + 1) (virtual nodes on level l - 1),
// because the virtual nodes on the levels above number sum_j floor(k / 2^j) = 2k - popcount(k).
// The left child of a real internal node is always real; its right child is virtual only for
// the last real node of a level (at most one node with a single real child per level).
// The functions compile as OpenCL C and C++ (the tests check these very functions against a
// naive construction). Indices are 32-bit: the host allows n < 2^31, so L <= 31.

/// The shape of an implicit tree: everything the index map needs, passed to kernels by value.
typedef struct OibvhShape {
  uint n;               // 4 bytes: primitives (sorted positions 0 .. n - 1)
  uint leaf_shift;      // 4 bytes: log2 of the primitives per leaf
  uint leaves;          // 4 bytes: t = ceil(n / 2^leaf_shift) real leaves
  uint leaf_level;      // 4 bytes: L = ceil(log2 t), 0 for t <= 1 (the root is then the leaf)
  uint virtual_leaves;  // 4 bytes: v = 2^L - t
  uint node_count;      // 4 bytes: stored (real) nodes, 2t - 1 + popcount(v); 0 for n = 0
} OibvhShape;

/// The shape of the tree over n < 2^31 primitives with 2^leaf_shift (<= 2^6) per leaf.
inline OibvhShape oibvh_shape(uint n, uint leaf_shift) {
  OibvhShape s;
  s.n = n;
  s.leaf_shift = leaf_shift;
  s.leaves = (n >> leaf_shift) + ((n & ((1u << leaf_shift) - 1u)) != 0u ? 1u : 0u);
  s.leaf_level = s.leaves <= 1u ? 0u : 32u - CLBVH_CLZ(s.leaves - 1u);
  s.virtual_leaves = (1u << s.leaf_level) - s.leaves;
  s.node_count = s.leaves == 0u ? 0u : 2u * s.leaves - 1u + CLBVH_POPCOUNT(s.virtual_leaves);
  return s;
}

/// The level of implicit index i (root 0).
inline uint oibvh_level(uint i) { return 31u - CLBVH_CLZ(i + 1u); }

/// Real nodes on `level` (<= L): the leftmost 2^level - (v >> (L - level)).
inline uint oibvh_level_real(OibvhShape s, uint level) {
  return (1u << level) - (s.virtual_leaves >> (s.leaf_level - level));
}

/// Virtual nodes on all levels above `level` (<= L): 2k - popcount(k), k those of level - 1.
inline uint oibvh_virtual_above(OibvhShape s, uint level) {
  if (level == 0u) return 0u;
  const uint k = s.virtual_leaves >> (s.leaf_level - level + 1u);
  return 2u * k - CLBVH_POPCOUNT(k);
}

/// The memory index of the first node of `level` (<= L).
inline uint oibvh_level_first(OibvhShape s, uint level) {
  return (1u << level) - 1u - oibvh_virtual_above(s, level);
}

/// Whether implicit index i is a stored node (on a level <= L, left of the level's virtual ones).
inline bool oibvh_is_real(OibvhShape s, uint i) {
  if (s.leaves == 0u) return false;
  const uint level = oibvh_level(i);
  return level <= s.leaf_level && i - ((1u << level) - 1u) < oibvh_level_real(s, level);
}

/// The memory index of real node i (implicit index), in constant time.
inline uint oibvh_mem(OibvhShape s, uint i) { return i - oibvh_virtual_above(s, oibvh_level(i)); }

/// The implicit index of memory index m < node_count (the inverse of oibvh_mem), in O(L).
inline uint oibvh_implicit(OibvhShape s, uint m) {
  uint level = 0u;
  while (level < s.leaf_level && m >= oibvh_level_first(s, level + 1u)) ++level;
  return m - oibvh_level_first(s, level) + ((1u << level) - 1u);
}

/// Children and parent of implicit index i (a child may be virtual: oibvh_is_real).
inline uint oibvh_left(uint i) { return 2u * i + 1u; }
inline uint oibvh_right(uint i) { return 2u * i + 2u; }
inline uint oibvh_parent(uint i) { return (i - 1u) / 2u; }

/// Whether real node i is a leaf (on level L).
inline bool oibvh_is_leaf(OibvhShape s, uint i) { return oibvh_level(i) == s.leaf_level; }

/// The first sorted position under real node i.
inline uint oibvh_first_prim(OibvhShape s, uint i) {
  const uint level = oibvh_level(i);
  return ((i - ((1u << level) - 1u)) << (s.leaf_level - level)) << s.leaf_shift;
}

/// One past the last sorted position under real node i.
inline uint oibvh_end_prim(OibvhShape s, uint i) {
  const uint level = oibvh_level(i);
  const uint end_leaf = (i - ((1u << level) - 1u) + 1u) << (s.leaf_level - level);
  const uint end = (end_leaf < s.leaves ? end_leaf : s.leaves) << s.leaf_shift;
  return end < s.n ? end : s.n;
}

/// Leaf sizes BuildOptions::implicit.leaf_size accepts: 2^0 .. 2^CLBVH_OIBVH_MAX_SHIFT; Auto
/// compares the SAH cost of 2^0 .. 2^(CLBVH_OIBVH_AUTO_CANDIDATES - 1).
#define CLBVH_OIBVH_MAX_SHIFT 6u
#define CLBVH_OIBVH_AUTO_CANDIDATES 5u

/// The SAH figures of one node of an implicit tree as oibvh_build passes them between
/// launches: the node's subtree cost under each candidate leaf size (build/oibvh.cl); at the
/// root, the SAH cost of each candidate.
typedef struct OibvhCosts {
  float c[CLBVH_OIBVH_AUTO_CANDIDATES];  // 20 bytes: candidate c: leaves of 2^c times the base
} OibvhCosts;

// ---- Quantised boxes of an implicit tree (BuildOptions::implicit.quantize; survey section
// 5.5, reduced precision) ---------------------------------------------------------------------
//
// Every real node but the root stores 6 bytes (at oibvh_qbox_offset, in its parent's slot),
// its box in 8 bits per coordinate (lo.xyz, hi.xyz) on the grid
// of its frame: origin + q * 2^e per axis, rounded outward (the grid point at or below lo, at
// or above hi). The frames are the boxes of the nodes on the frame levels L - K, L - 2K, ... (K
// = CLBVH_OIBVH_FRAME_LEVELS; only levels > 0) and of the root; a node's frame is the nearest
// frame-level ancestor strictly above it, so it lies 1 to K levels up: a frame relative to the
// parent's box, K levels at a time, and the leaf level (half of all nodes) is never a frame
// level. A frame record (16 bytes) holds per axis an exponent e and the origin, the frame's
// exact lo rounded down to a multiple of 2^e; e is the smallest at least
// oibvh_frame_min_exponent whose grid reaches the frame's exact hi at q = 255. The minimum keeps
// 2^e at or above 2^-20 of the frame's coordinates, so every grid value origin + q * 2^e is a
// multiple of 2^e below 2^(e + 24) in magnitude: exact in float. The device and the host decode
// alike (with or without fused multiply-adds), and quantising needs no search.
// Siblings share a frame. Decoding a node takes its 6 bytes and its frame's record, found from
// its implicit index in constant time (below): no ancestor is decoded, so the stackless
// traversal's jumps stay constant time. A frame level above the leaves keeps 1 / (2^K - 1) of
// the nodes as frames: with K = 4 about 13 bytes of boxes per primitive at leaf size 1, against
// 48 in full precision.
#define CLBVH_OIBVH_FRAME_LEVELS 4u
/// Frame slots: slot 0 the root, slot j >= 1 the level L - jK (while > 0); L <= 31.
#define CLBVH_OIBVH_FRAME_SLOTS 9u
#define CLBVH_OIBVH_MIN_EXPONENT (-118)  // 2^-118: q * 2^e stays a normal float (or zero)
#define CLBVH_OIBVH_MAX_EXPONENT 120     // 255 * 2^120 < FLT_MAX

/// The least grid exponent of a frame axis [lo, hi]: 2^e >= 2^-20 of the larger magnitude (so
/// the grid is exact, above), and e >= CLBVH_OIBVH_MIN_EXPONENT.
inline int oibvh_frame_min_exponent(float lo, float hi) {
  const float m = CLBVH_FMAX(CLBVH_FABS(lo), CLBVH_FABS(hi));
  const int e = m > 0.0f ? CLBVH_ILOGB(m) - 20 : CLBVH_OIBVH_MIN_EXPONENT;
  return e > CLBVH_OIBVH_MIN_EXPONENT ? e : CLBVH_OIBVH_MIN_EXPONENT;
}

/// oibvh_quantize could not place every box on a grid (a frame wider than 255 * 2^120): the
/// tree keeps full-precision boxes.
#define CLBVH_STATUS_OIBVH_UNQUANTIZABLE 32u
/// The 63-bit Morton cells of a scene do not nest in its 30-bit ones (an axis thinner than
/// about 6e-33): build() sorts the 63-bit codes from scratch (morton_refine63_codes).
#define CLBVH_STATUS_MORTON_NOT_NESTED 64u
/// A run of equal 30-bit codes too long for one work-item to sort (morton_refine63_runs).
#define CLBVH_STATUS_MORTON_LONG_RUN 128u

/// Where the frame records of an implicit tree lie: record of slot j's level position p is
/// first[j] + p (slot 0, the root, is record 0); count records in all. Passed by value.
typedef struct OibvhFrames {
  uint first[CLBVH_OIBVH_FRAME_SLOTS];  // 36 bytes: first record of each slot (count if none)
  uint count;                           // 4 bytes: frame records
} OibvhFrames;

/// The scalars of one oibvh_build launch (build/oibvh.cl), by value after the OibvhShape.
typedef struct OibvhLaunch {
  uint bottom;      // 4 bytes: the lowest level this launch makes (<= L)
  uint steps;       // 4 bytes: levels above it, <= min(bottom, OIBVH_SUBTREE_LEVELS)
  uint candidates;  // 4 bytes: leaf-size cuts whose SAH cost is computed
} OibvhLaunch;

/// Whether slot j >= 1 is a frame level of `s` (level L - jK > 0).
inline bool oibvh_slot_used(OibvhShape s, uint j) {
  return j * CLBVH_OIBVH_FRAME_LEVELS < s.leaf_level;
}

/// The level of slot j (0 for the root's slot).
inline uint oibvh_slot_level(OibvhShape s, uint j) {
  return j == 0u ? 0u : s.leaf_level - j * CLBVH_OIBVH_FRAME_LEVELS;
}

/// The frame records of `s`: the root, then the frame levels bottom-up.
inline OibvhFrames oibvh_frames(OibvhShape s) {
  OibvhFrames f;
  uint next = s.leaves == 0u ? 0u : 1u;
  f.first[0] = 0u;
  for (uint j = 1u; j < CLBVH_OIBVH_FRAME_SLOTS; ++j) {
    f.first[j] = next;
    if (oibvh_slot_used(s, j)) next += oibvh_level_real(s, oibvh_slot_level(s, j));
  }
  f.count = next;
  return f;
}

/// The frame slot of the nodes on `level` (1 .. L): the nearest frame level strictly above.
inline uint oibvh_frame_slot(OibvhShape s, uint level) {
  const uint j = (s.leaf_level - level) / CLBVH_OIBVH_FRAME_LEVELS + 1u;
  return oibvh_slot_used(s, j) ? j : 0u;
}

/// The frame record of real node i (implicit index) on `level` (1 .. L), in constant time.
inline uint oibvh_frame_record(OibvhShape s, const OibvhFrames* f, uint i, uint level) {
  const uint j = oibvh_frame_slot(s, level);
  const uint frame_level = oibvh_slot_level(s, j);
  const uint ancestor = ((i + 1u) >> (level - frame_level)) - 1u;
  return f->first[j] + ancestor - ((1u << frame_level) - 1u);
}

/// The byte offset of the 6 bytes of real node i >= 1 (implicit index): the boxes of two
/// siblings fill the 12-byte slot of their parent's memory index, left then right (a missing
/// right child's 6 bytes are zero), so the traversal reads both as three aligned words. The
/// root has no box here (the traversal never tests it; Bvh keeps its exact box).
inline uint oibvh_qbox_offset(OibvhShape s, uint i) {
  return 12u * oibvh_mem(s, oibvh_parent(i)) + ((i & 1u) == 0u ? 6u : 0u);
}

/// Coordinate q (0 .. 255) on the grid of origin `origin` and biased exponent `biased` (e + 127).
inline float oibvh_dequantize(float origin, uint biased, uint q) {
  return origin + (float)q * CLBVH_AS_FLOAT(biased << 23);
}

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
static_assert(sizeof(clbvh::detail::ApetreiParams) == 32);
static_assert(offsetof(clbvh::detail::ApetreiParams, chunk) == 24);
static_assert(sizeof(clbvh::detail::TraceLaunch) == 12);
static_assert(sizeof(clbvh::detail::BkHashParams) == 32);
static_assert(offsetof(clbvh::detail::BkHashParams, capacity) == 28);
static_assert(sizeof(clbvh::detail::OibvhLaunch) == 12);
static_assert(offsetof(clbvh::detail::TraceLaunch, root_count) == 8);
// traverse_bk_keys reads ref and count as words 3 and 7 of a child slot; traverse_bk_tables
// takes a bucket of two keys from its stash alone.
static_assert(offsetof(clbvh::detail::BvhChild, ref) == 12);
static_assert(offsetof(clbvh::detail::BvhChild, count) == 28);
static_assert(CLBVH_BK_STASH >= 2 && CLBVH_BK_STASH < CLBVH_BK_MAX_BUCKET);
static_assert(sizeof(clbvh::detail::OibvhShape) == 24);
static_assert(sizeof(clbvh::detail::WideLevel) == 16);
static_assert(CLBVH_WIDE_LEAF(CLBVH_WIDE_MAX_PRIMS - 1, 8) != CLBVH_INVALID);
static_assert(sizeof(clbvh::detail::OibvhCosts) == 4 * CLBVH_OIBVH_AUTO_CANDIDATES);
static_assert(sizeof(clbvh::detail::OibvhFrames) == 40);
// Slot 0 and one slot per frame level of the deepest tree (L = 31).
static_assert(CLBVH_OIBVH_FRAME_SLOTS >=
              1 + (31 + CLBVH_OIBVH_FRAME_LEVELS - 1) / CLBVH_OIBVH_FRAME_LEVELS);
#endif

#endif  // CLBVH_TYPES_H
