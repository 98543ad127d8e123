// Full SAH sweeps over at most SAH_SMALL boxes in private memory, shared by the top levels'
// small ranges (build/hlbvh_top.cl, finish_small) and the units' subtrees
// (build/hlbvh_cluster_sah.cl, sah_small).
#ifndef CLBVH_BUILD_HLBVH_SWEEP_H
#define CLBVH_BUILD_HLBVH_SWEEP_H

// Full SAH sweeps over a few boxes in private memory (MacDonald & Booth 1990 as in Wald 2007,
// section 3): the boxes sorted by centroid on each axis once, a node then one 64-bit mask per
// axis over those sorted orders (bit r: the box of rank r belongs to it), the cost
// A_L N_L + A_R N_R evaluated at every plane. finish_small uses them for the top levels' small
// ranges of clusters and sah_small for the units' subtrees of primitives (cluster_sah).

// The most boxes of one sweep. A unit of cluster_sah has at most this many primitives, all
// built by sah_small in private memory; lib/hlbvh.cpp cuts larger clusters into runs of at
// most this many (kSahChunk, the same bound). 64 rather than 32, and runs of 64 rather than
// binned splits above that: on scenes whose clusters reach a thousand primitives, binned
// splits cost more per primitive than the sweep; 128 is slower again (the rank sort is
// quadratic). The figures are in docs/DECISIONS.md.
#define SAH_SMALL 64

// The lowest set bit of a nonzero mask (OpenCL 1.2 has clz but not ctz).
inline uint lowest_bit(ulong x) { return 63u - (uint)clz(x & (0ul - x)); }
inline uint highest_bit(ulong x) { return 63u - (uint)clz(x); }

// Half the surface areas of three boxes of extents e0, e1, e2 (lanes x, y, z; w is 0): a
// sweep compares the costs of one node's splits only, in which the factor 2 and the unit of
// length cancel, so the boxes come scaled and the three areas are one float4 product.
inline float4 sweep_areas(float3 e0, float3 e1, float3 e2) {
  const float4 x = (float4)(e0.x, e1.x, e2.x, 0.0f);
  const float4 y = (float4)(e0.y, e1.y, e2.y, 0.0f);
  const float4 z = (float4)(e0.z, e1.z, e2.z, 0.0f);
  return x * y + y * z + z * x;
}

// Grows the box lo, hi by the box blo, bhi.
CLBVH_INLINE void sweep_grow(float3* lo, float3* hi, float3 blo, float3 bhi) {
  *lo = min(*lo, blo);
  *hi = max(*hi, bhi);
}

// Ranks of k <= SAH_SMALL centroids on all three axes at once, ties by index: the rank of
// entry i on an axis is the count of the entries before it with a centroid no larger and of
// those after it with a smaller one. k^2 comparisons of four lanes, without branches (an
// insertion sort's data-dependent loop was a fifth of sah_small). sorted[a][r] is the entry of
// rank r on axis a, rank_of[a][i] the rank of entry i.
inline void sweep_rank(const float4* center, uint k, uchar sorted[3][SAH_SMALL],
                       uchar rank_of[3][SAH_SMALL]) {
  for (uint i = 0; i < k; ++i) {
    const float4 c = center[i];
    int4 rank = (int4)(0);
    for (uint j = 0; j < i; ++j) rank -= islessequal(center[j], c);
    for (uint j = i + 1; j < k; ++j) rank -= isless(center[j], c);
    sorted[0][rank.x] = (uchar)i;
    sorted[1][rank.y] = (uchar)i;
    sorted[2][rank.z] = (uchar)i;
    rank_of[0][i] = (uchar)rank.x;
    rank_of[1][i] = (uchar)rank.y;
    rank_of[2][i] = (uchar)rank.z;
  }
}

// The cheapest split of the node of m >= 2 entries given by its masks: the three axes'
// sweeps in one loop (three independent chains of min/max for the core to overlap) over the
// scaled boxes slo/shi, the areas right of each plane first (the set bits from the highest),
// then the costs from the left, the three axes in the lanes of one float4. Each axis keeps its
// first cheapest plane and the axes are compared in order, so ties keep the lowest axis and
// plane. With `distinct` a plane between equal centroids is no candidate (equal ones stay
// together, as in the binned split); center is then read. Returns the axis (3: no plane was
// a candidate), with the entries left of the plane in *left, the cost in *cost (half-areas in
// the scaled unit) and the node's half-area in *node_area. right_area: scratch. Inline (a
// call per node kept out of line cost hlbvh_cluster_sah time: most nodes are small).
CLBVH_INLINE uint sweep_split(ulong mask0, ulong mask1, ulong mask2, uint m,
                              const uchar sorted[3][SAH_SMALL], const float3* slo,
                              const float3* shi, const float4* center, bool distinct,
                              float4* right_area, uint* left, float* cost, float* node_area) {
  float3 lo0 = (float3)(FLT_MAX), lo1 = lo0, lo2 = lo0;
  float3 hi0 = (float3)(-FLT_MAX), hi1 = hi0, hi2 = hi0;
  ulong rest0 = mask0, rest1 = mask1, rest2 = mask2;
  for (uint i = m; i-- > 1;) {
    const uint r0 = highest_bit(rest0);
    const uint r1 = highest_bit(rest1);
    const uint r2 = highest_bit(rest2);
    rest0 ^= 1ul << r0;
    rest1 ^= 1ul << r1;
    rest2 ^= 1ul << r2;
    const uint q0 = sorted[0][r0];
    const uint q1 = sorted[1][r1];
    const uint q2 = sorted[2][r2];
    sweep_grow(&lo0, &hi0, slo[q0], shi[q0]);
    sweep_grow(&lo1, &hi1, slo[q1], shi[q1]);
    sweep_grow(&lo2, &hi2, slo[q2], shi[q2]);
    right_area[i] = sweep_areas(hi0 - lo0, hi1 - lo1, hi2 - lo2);
  }
  const uint first = sorted[0][lowest_bit(mask0)];
  *node_area =
      sweep_areas(max(hi0, shi[first]) - min(lo0, slo[first]), (float3)(0.0f), (float3)(0.0f)).x;
  lo0 = lo1 = lo2 = (float3)(FLT_MAX);
  hi0 = hi1 = hi2 = (float3)(-FLT_MAX);
  rest0 = mask0;
  rest1 = mask1;
  rest2 = mask2;
  float4 best = (float4)(INFINITY);
  int4 best_left = (int4)(0);
  for (uint i = 1; i < m; ++i) {
    const uint q0 = sorted[0][lowest_bit(rest0)];
    const uint q1 = sorted[1][lowest_bit(rest1)];
    const uint q2 = sorted[2][lowest_bit(rest2)];
    rest0 &= rest0 - 1ul;
    rest1 &= rest1 - 1ul;
    rest2 &= rest2 - 1ul;
    sweep_grow(&lo0, &hi0, slo[q0], shi[q0]);
    sweep_grow(&lo1, &hi1, slo[q1], shi[q1]);
    sweep_grow(&lo2, &hi2, slo[q2], shi[q2]);
    float4 c =
        sweep_areas(hi0 - lo0, hi1 - lo1, hi2 - lo2) * (float)i + right_area[i] * (float)(m - i);
    if (distinct) {
      // The plane after rank i - 1 on axis a: the next entry's centroid must differ.
      const uint n0 = sorted[0][lowest_bit(rest0)];
      const uint n1 = sorted[1][lowest_bit(rest1)];
      const uint n2 = sorted[2][lowest_bit(rest2)];
      c.x = center[q0].x == center[n0].x ? INFINITY : c.x;
      c.y = center[q1].y == center[n1].y ? INFINITY : c.y;
      c.z = center[q2].z == center[n2].z ? INFINITY : c.z;
    }
    const int4 better = isless(c, best);
    best = select(best, c, better);
    best_left = select(best_left, (int4)((int)i), better);
  }
  uint axis = 3;
  *cost = INFINITY;
  *left = m / 2;
  if (best.x < *cost) {
    *cost = best.x;
    *left = (uint)best_left.x;
    axis = 0;
  }
  if (best.y < *cost) {
    *cost = best.y;
    *left = (uint)best_left.y;
    axis = 1;
  }
  if (best.z < *cost) {
    *cost = best.z;
    *left = (uint)best_left.z;
    axis = 2;
  }
  return axis;
}

// The first `left` entries of `mask` on `axis` (its ranks on all three axes in left_mask) and
// the boxes of both sides, from the unscaled boxes lo/hi. Two loops, so that each side's box
// stays in registers.
CLBVH_INLINE void sweep_partition(ulong mask, uint m, uint axis, uint left,
                                  const uchar sorted[3][SAH_SMALL],
                                  const uchar rank_of[3][SAH_SMALL], const float3* lo,
                                  const float3* hi, ulong* left_mask, float3* side_lo,
                                  float3* side_hi) {
  left_mask[0] = left_mask[1] = left_mask[2] = 0ul;
  float3 left_lo = (float3)(FLT_MAX), right_lo = left_lo;
  float3 left_hi = (float3)(-FLT_MAX), right_hi = left_hi;
  ulong rest = mask;
  for (uint i = 0; i < left; ++i) {
    const uint q = sorted[axis][lowest_bit(rest)];
    rest &= rest - 1ul;
    left_lo = min(left_lo, lo[q]);
    left_hi = max(left_hi, hi[q]);
    left_mask[0] |= 1ul << rank_of[0][q];
    left_mask[1] |= 1ul << rank_of[1][q];
    left_mask[2] |= 1ul << rank_of[2][q];
  }
  for (uint i = left; i < m; ++i) {
    const uint q = sorted[axis][lowest_bit(rest)];
    rest &= rest - 1ul;
    right_lo = min(right_lo, lo[q]);
    right_hi = max(right_hi, hi[q]);
  }
  side_lo[0] = left_lo;
  side_lo[1] = right_lo;
  side_hi[0] = left_hi;
  side_hi[1] = right_hi;
}

// A node pending in a sweep build: its masks over the three sorted orders, its first position
// in the range, its parent's split and side.
typedef struct SweepNode {
  ulong mask[3];
  uint parent;
  uchar begin;
  uchar side;
} SweepNode;

// The builds take the smaller side of each split first, so at most log2(SAH_SMALL) + 1 = 7
// nodes are pending: a node pushes two only where both sides have two or more entries, and
// the smaller, taken next, has at most half of them.
#define SWEEP_PENDING 8

// The masks of both sides of `node` split with left_mask on the left (left first).
CLBVH_INLINE void sweep_sides(const SweepNode* node, const ulong* left_mask, ulong side[2][3]) {
  for (uint a = 0; a < 3; ++a) {
    side[0][a] = left_mask[a];
    side[1][a] = node->mask[a] & ~left_mask[a];
  }
}

// Pushes the sides of at least two entries of `node` (its first `left` of m entries on the
// left) as the children of split s, the larger first.
CLBVH_INLINE void sweep_push(SweepNode* stack, uint* top, const SweepNode* node,
                             const ulong side[2][3], uint left, uint m, uint s) {
  const uint begin[2] = {node->begin, node->begin + left};
  const uint size[2] = {left, m - left};
  const uint larger = left >= m - left ? 0 : 1;
  for (uint q = 0; q < 2; ++q) {
    const uint c = q == 0 ? larger : 1 - larger;
    if (size[c] < 2) continue;
    SweepNode* child = &stack[(*top)++];
    for (uint a = 0; a < 3; ++a) child->mask[a] = side[c][a];
    child->parent = s;
    child->begin = (uchar)begin[c];
    child->side = (uchar)c;
  }
}

#endif  // CLBVH_BUILD_HLBVH_SWEEP_H
