// HLBVH (Pantaleoni & Luebke 2010, "HLBVH: Hierarchical LBVH Construction for Real-Time Ray
// Tracing of Dynamic Geometry"; with the work queues of Garanzha, Pantaleoni & McAllister 2011,
// "Simpler and Faster HLBVH with Work Queues"): the Morton-sorted primitives are cut into
// clusters, the runs whose codes share their top bits; apetrei_build (kernels/apetrei.cl) builds
// each cluster's subtree; the kernels here find the clusters and build the levels above them
// by binned SAH over the clusters: one work-group's levels and then each remaining task's
// subtree by one work-item (hlbvh_top_group, hlbvh_top_subtrees), or one kernel launch per
// level of the top tree (hlbvh_init, hlbvh_split). With BuildOptions::hlbvh.cluster_sah the top
// tree comes first and the subtrees below it are rebuilt by SAH sweeps instead of Apetrei's
// radix trees (the sections at the end of this file).
//
// Numbering: cluster j covers sorted positions [first[j], first[j + 1]) (first[C] = n). The top
// tree over the C clusters has C - 1 internal nodes. Each is a split of a range of the final
// cluster order: the node whose children hold cluster positions [b, b + nl) and [b + nl, e) is
// split s = b + nl - 1, and distinct nodes have distinct splits in [0, C - 2]. Split s is stored
// in node slot first[s + 1] - 1, the last position of cluster s: a position that ends a
// cluster, which no bottom-level tree uses (apetrei.cl), so the C - 1 top nodes fill exactly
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

// One child's figures, as ChildAux in apetrei.cl.
typedef struct TopAux {
  float cost;
  uint height;
  uint inner;
  uint leaves;
} TopAux;

// A top-level child's words in its mailbox at the parent (common.h, mail_put; the scratch of
// apetrei_build, used here only at the top-level slots): box, SAH cost, figures and the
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

// hlbvh_count_boundaries
// Index space: chunks work-items (any local size); work-item g counts the cluster ends k in its
// chunk [g * per_item, (g + 1) * per_item) of the positions 0..n-2.
// In:  [0] sorted keys (uint, or ulong when [1] wide != 0), [2] header (the shift), [3] n,
//      [4] per_item, [5] chunks
// Out: [6] counts: one uint per chunk.
__kernel void hlbvh_count_boundaries(__global const uint* keys, uint wide,
                                     __global const uint* header, uint n, uint per_item,
                                     uint chunks, __global uint* counts) {
  const uint g = get_global_id(0);
  if (g >= chunks) return;
  const uint shift = header[HEADER_SHIFT];
  const ulong first = (ulong)g * per_item;
  const ulong last = min((ulong)n - 1, first + per_item);
  uint ends = 0;
  for (ulong k = first; k < last; ++k) ends += cluster_end_at(keys, wide, shift, k);
  counts[g] = ends;
}

// hlbvh_prefix_histogram
// Index space: chunks work-items (any local size), chunked as hlbvh_count_boundaries.
// For the cluster counts of every prefix length at once (cluster_sah's choice of cluster
// bits, lib/hlbvh.cpp): each pair of neighbouring sorted keys that differ ends a cluster for
// every prefix that reaches their highest differing bit, so the count of clusters of the top
// p bits of W-bit codes is 1 + the pairs whose highest differing bit is W - p or above.
// In:  [0] sorted keys (uint, or ulong when [1] wide != 0), [2] n, [3] per_item, [4] chunks
// In/out: [5] histogram: 64 uints, zero on entry; histogram[b] gains the pairs whose highest
//      differing bit is b (atomic additions, one per bit that occurs in a chunk).
__kernel void hlbvh_prefix_histogram(__global const uint* keys, uint wide, uint n, uint per_item,
                                     uint chunks, __global uint* histogram) {
  const uint g = get_global_id(0);
  if (g >= chunks) return;
  const ulong first = (ulong)g * per_item;
  const ulong last = min((ulong)n - 1, first + per_item);
  uint counts[64];
  for (uint b = 0; b < 64; ++b) counts[b] = 0;
  __global const ulong* keys64 = (__global const ulong*)keys;
  for (ulong k = first; k < last; ++k) {
    const ulong x = wide ? keys64[k] ^ keys64[k + 1] : (ulong)(keys[k] ^ keys[k + 1]);
    if (x != 0) ++counts[63u - (uint)clz(x)];
  }
  for (uint b = 0; b < 64; ++b) {
    if (counts[b] != 0) atomic_add(&histogram[b], counts[b]);
  }
}

// hlbvh_choose_bits
// Index space: one work-item. cluster_sah's cluster bits (BuildOptions::hlbvh.cluster_bits_max)
// from the histogram of hlbvh_prefix_histogram: the fewest in [min_bits, max_bits] that give at
// least one cluster per `per_cluster` of the n primitives, else max_bits.
// In:  [0] histogram, [1] code_bits (30 or 63), [2] min_bits, [3] max_bits (1 <= min_bits <
//      max_bits <= code_bits), [4] n, [5] per_cluster
// Out: [6] header: the bits and the shift (HEADER_BITS, HEADER_SHIFT).
__kernel void hlbvh_choose_bits(__global const uint* histogram, uint code_bits, uint min_bits,
                                uint max_bits, uint n, uint per_cluster, __global uint* header) {
  if (get_global_id(0) != 0) return;
  // clusters(p) = 1 + the pairs whose highest differing bit is code_bits - p or above.
  ulong clusters = 1;
  for (uint b = code_bits; b-- > code_bits - min_bits;) clusters += histogram[b];
  uint bits = min_bits;
  while (bits < max_bits && clusters * per_cluster < n) {
    clusters += histogram[code_bits - bits - 1];
    ++bits;
  }
  header[HEADER_BITS] = bits;
  header[HEADER_SHIFT] = code_bits - bits;
}

// hlbvh_scan_counts
// Index space: one work-group of any size.
// In:  [0] counts (one per chunk of hlbvh_count_boundaries), [1] chunks, [2] n
// Out: [0] counts replaced by their exclusive prefix sums; [3] header: HEADER_COUNT = the cluster
//      count C (ends + 1); [4] first: first[0] = 0 and first[C] = n (the rest is written by
//      hlbvh_write_firsts). [5] scratch: one uint per work-item of local memory.
__kernel void hlbvh_scan_counts(__global uint* counts, uint chunks, uint n, __global uint* header,
                                __global uint* first, __local uint* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  // Each work-item sums a contiguous slice, work-item 0 scans the slice sums, and each
  // work-item then writes the prefix sums of its slice.
  const uint per = (chunks + size - 1) / size;
  const uint begin = min(chunks, lid * per);
  const uint end = min(chunks, begin + per);
  uint sum = 0;
  for (uint c = begin; c < end; ++c) sum += counts[c];
  scratch[lid] = sum;
  barrier(CLK_LOCAL_MEM_FENCE);
  if (lid == 0) {
    uint running = 0;
    for (uint w = 0; w < size; ++w) {
      const uint s = scratch[w];
      scratch[w] = running;
      running += s;
    }
    header[HEADER_COUNT] = running + 1;
    first[0] = 0;
    first[running + 1] = n;
  }
  barrier(CLK_LOCAL_MEM_FENCE);
  uint running = scratch[lid];
  for (uint c = begin; c < end; ++c) {
    const uint s = counts[c];
    counts[c] = running;
    running += s;
  }
}

// hlbvh_write_firsts
// Index space: chunks work-items, the chunks of hlbvh_count_boundaries.
// In:  [0] keys, [1] wide, [2] header (the shift), [3] n, [4] per_item, [5] chunks, [6]
//      offsets (the scanned counts)
// Out: [7] first: first[j] for clusters j >= 1, the position after the (j-1)-th cluster end.
__kernel void hlbvh_write_firsts(__global const uint* keys, uint wide, __global const uint* header,
                                 uint n, uint per_item, uint chunks, __global const uint* offsets,
                                 __global uint* first) {
  const uint g = get_global_id(0);
  if (g >= chunks) return;
  const uint shift = header[HEADER_SHIFT];
  const ulong begin = (ulong)g * per_item;
  const ulong last = min((ulong)n - 1, begin + per_item);
  uint j = offsets[g];
  for (ulong k = begin; k < last; ++k) {
    if (cluster_end_at(keys, wide, shift, k)) first[++j] = (uint)(k + 1);
  }
}

// The clusters in Morton order into entries and the root task (all of them, with their
// centroid box) into tasks[0], by one work-group of any size; status words zeroed. scratch: 6
// floats per work-item of local memory. (hlbvh_init, hlbvh_top_group.)
inline void init_top(__global const HlbvhCluster* clusters, uint count, __global TopEntry* entries,
                     __global HlbvhTask* tasks, __global uint* status, __local float* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  for (uint j = lid; j < count; j += size) {
    const float3 box_lo = vload3(0, clusters[j].lo);
    const float3 box_hi = vload3(0, clusters[j].hi);
    TopEntry e;
    vstore3(box_lo, 0, e.lo);
    vstore3(box_hi, 0, e.hi);
    e.id = j;
    e.unused = 0;
    entries[j] = e;
    const float3 c = box_lo * 0.5f + box_hi * 0.5f;
    lo = fmin(lo, c);
    hi = fmax(hi, c);
  }
  vstore3(lo, 2 * lid, scratch);
  vstore3(hi, 2 * lid + 1, scratch);
  barrier(CLK_LOCAL_MEM_FENCE);
  if (lid == 0) {
    for (uint w = 1; w < size; ++w) {
      lo = fmin(lo, vload3(2 * w, scratch));
      hi = fmax(hi, vload3(2 * w + 1, scratch));
    }
    HlbvhTask root;
    root.begin = 0;
    root.end = count;
    root.parent = CLBVH_INVALID;
    root.side = 0;
    vstore3(lo, 0, root.lo);
    vstore3(hi, 0, root.hi);
    tasks[0] = root;
    status[0] = 0;
    status[1] = 0;
  }
}

// hlbvh_init
// Index space: one work-group of any size.
// In:  [0] clusters (C records from apetrei_build), [1] C >= 2
// Out: [2] entries: the clusters in Morton order with their boxes; [3] tasks: task 0, all
//      clusters, with their centroid box; [4] counts: level 0 has 1 task, level 1 none yet;
//      [5] status: both words 0. [6] scratch: 6 floats per work-item of local memory.
__kernel void hlbvh_init(__global const HlbvhCluster* clusters, uint count,
                         __global TopEntry* entries, __global HlbvhTask* tasks,
                         __global uint* counts, __global uint* status, __local float* scratch) {
  init_top(clusters, count, entries, tasks, status, scratch);
  if (get_local_id(0) == 0) {
    LEVEL_COUNT(counts, 0) = 1;
    LEVEL_COUNT(counts, 1) = 0;
  }
}

// Bins, splits and partitions one task (see hlbvh_split): writes the task's range of
// entries_out and returns the size of the left part; side_lo/side_hi get the centroid boxes
// of both parts. Boxes here are finite (validated meshes) and empty ones start at +-FLT_MAX,
// so min/max do; fmin/fmax would add NaN handling that costs about 10% of the binning on PoCL.
inline uint split_task(const HlbvhTask task, uint bins, __global const TopEntry* entries_in,
                       __global TopEntry* entries_out, __global const SceneBounds* bounds,
                       __global uint* status, float3* side_lo, float3* side_hi) {
  const float area_unit = area_scale(bounds);
  const uint m = task.end - task.begin;
  const uint nb = min(min(bins, (uint)CLBVH_HLBVH_MAX_BINS), m);
  const float3 clo = vload3(0, task.lo);
  const float3 ext = vload3(0, task.hi) - clo;
  // An axis whose centroids all coincide has scale 0 and is not binned.
  float scale[3];
  for (uint a = 0; a < 3; ++a) {
    const float e = axis_of(ext, a);
    scale[a] = e > 0.0f ? fmin(clbvh_div((float)nb * 0.99999f, e), FLT_MAX) : 0.0f;
  }

  // Bin the clusters on all three axes.
  uint bin_count[3 * CLBVH_HLBVH_MAX_BINS];
  float3 bin_lo[3 * CLBVH_HLBVH_MAX_BINS];
  float3 bin_hi[3 * CLBVH_HLBVH_MAX_BINS];
  for (uint a = 0; a < 3; ++a) {
    for (uint b = a * CLBVH_HLBVH_MAX_BINS; b < a * CLBVH_HLBVH_MAX_BINS + nb; ++b) {
      bin_count[b] = 0;
      bin_lo[b] = (float3)(FLT_MAX);
      bin_hi[b] = (float3)(-FLT_MAX);
    }
  }
  // The three axes' bins in one vector step, lane by lane the operations of bin_of (the
  // partition below bins with bin_of itself). An axis of scale 0 puts everything in its bin
  // 0, which the sweep skips.
  const float3 scale3 = (float3)(scale[0], scale[1], scale[2]);
  for (uint p = task.begin; p < task.end; ++p) {
    const float3 lo = vload3(0, entries_in[p].lo);
    const float3 hi = vload3(0, entries_in[p].hi);
    const float3 center = lo * 0.5f + hi * 0.5f;
    const uint3 bin = min(convert_uint3_sat_rtz((center - clo) * scale3), (uint3)(nb - 1)) +
                      (uint3)(0, CLBVH_HLBVH_MAX_BINS, 2 * CLBVH_HLBVH_MAX_BINS);
    bin_count[bin.x] += 1;
    bin_lo[bin.x] = min(bin_lo[bin.x], lo);
    bin_hi[bin.x] = max(bin_hi[bin.x], hi);
    bin_count[bin.y] += 1;
    bin_lo[bin.y] = min(bin_lo[bin.y], lo);
    bin_hi[bin.y] = max(bin_hi[bin.y], hi);
    bin_count[bin.z] += 1;
    bin_lo[bin.z] = min(bin_lo[bin.z], lo);
    bin_hi[bin.z] = max(bin_hi[bin.z], hi);
  }

  // The cheapest split plane: sweep each axis from the right, then from the left, stopping
  // only at non-empty bins (a plane next to an empty bin makes the same partition as the
  // plane before it). Ties keep the first (lowest axis, lowest plane), so the tree is
  // deterministic. Plane p puts bins < p on the left.
  float best_cost = INFINITY;
  uint best_axis = 3;  // 3: no plane separates the centroids
  uint best_plane = 0;
  uint best_left = 0;
  for (uint a = 0; a < 3; ++a) {
    if (scale[a] == 0.0f) continue;
    float right_area[CLBVH_HLBVH_MAX_BINS];
    uint right_count[CLBVH_HLBVH_MAX_BINS];
    float3 lo = (float3)(FLT_MAX);
    float3 hi = (float3)(-FLT_MAX);
    uint count = 0;
    for (uint b = nb; b-- > 0;) {
      const uint k = a * CLBVH_HLBVH_MAX_BINS + b;
      if (bin_count[k] == 0) continue;
      lo = min(lo, bin_lo[k]);
      hi = max(hi, bin_hi[k]);
      count += bin_count[k];
      right_area[b] = box_area(lo, hi, area_unit);
      right_count[b] = count;
    }
    lo = (float3)(FLT_MAX);
    hi = (float3)(-FLT_MAX);
    count = 0;
    for (uint b = 0; b < nb; ++b) {
      const uint k = a * CLBVH_HLBVH_MAX_BINS + b;
      if (bin_count[k] == 0) continue;
      if (count > 0) {
        const float cost =
            box_area(lo, hi, area_unit) * (float)count + right_area[b] * (float)right_count[b];
        if (cost < best_cost) {
          best_cost = cost;
          best_axis = a;
          best_plane = b;
          best_left = count;
        }
      }
      lo = min(lo, bin_lo[k]);
      hi = max(hi, bin_hi[k]);
      count += bin_count[k];
    }
  }
  uint nl = best_axis < 3 ? best_left : m / 2;

  // Stable partition into entries_out, with the centroid boxes of both sides for their tasks.
  uint next[2] = {task.begin, task.begin + nl};
  side_lo[0] = side_lo[1] = (float3)(FLT_MAX);
  side_hi[0] = side_hi[1] = (float3)(-FLT_MAX);
  for (uint p = task.begin; p < task.end; ++p) {
    const float3 center = entry_center(&entries_in[p]);
    const uint side = best_axis < 3 ? (bin_of(axis_of(center, best_axis), axis_of(clo, best_axis),
                                              scale[best_axis], nb) >= best_plane)
                                    : (p - task.begin >= nl);
    entries_out[next[side]++] = entries_in[p];
    side_lo[side] = min(side_lo[side], center);
    side_hi[side] = max(side_hi[side], center);
  }
  if (next[0] != task.begin + nl || next[1] != task.end) {
    // Binning and partition disagree (a bug): report it, and keep the tree sound by splitting
    // at the object median instead.
    atomic_or(status, CLBVH_STATUS_HLBVH_PARTITION);
    nl = m / 2;
    for (uint side = 0; side < 2; ++side) {
      side_lo[side] = (float3)(FLT_MAX);
      side_hi[side] = (float3)(-FLT_MAX);
    }
    for (uint p = task.begin; p < task.end; ++p) {
      const float3 center = entry_center(&entries_in[p]);
      const uint side = p - task.begin >= nl;
      entries_out[p] = entries_in[p];
      side_lo[side] = min(side_lo[side], center);
      side_hi[side] = max(side_hi[side], center);
    }
  }

  return nl;
}

// ---------------------------------------------------------------------------------------------
// Full SAH sweeps over a few boxes in private memory (MacDonald & Booth 1990 as in Wald 2007,
// section 3): the boxes sorted by centroid on each axis once, a node then one 64-bit mask per
// axis over those sorted orders (bit r: the box of rank r belongs to it), the cost
// A_L N_L + A_R N_R evaluated at every plane. finish_small uses them for the top levels' small
// ranges of clusters and sah_small for the units' subtrees of primitives (cluster_sah).

// The most boxes of one sweep. A unit of cluster_sah has at most this many primitives, all
// built by sah_small in private memory; lib/hlbvh.cpp cuts larger clusters into runs of at
// most this many (kSahChunk, the same bound). 64 rather than 32, and runs of 64 rather than
// binned splits above that: on sponza and sibenik, whose clusters reach 653 and 1084
// primitives, binned splits cost more per primitive than the sweep (kernel time 29.6 -> 16.1
// ms of CPU per build on sibenik together with the sweep's other changes, SAH cost +0.6%);
// 128 is slower again (the rank sort is quadratic).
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
// call per node kept out of line cost 15% of hlbvh_cluster_sah's time, same-process A/B on
// sibenik and bunny: most nodes are small).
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

// Ranges of at most this many clusters are finished by the work-item that makes them: an exact
// SAH sweep over the sorted centroids (no bins to clear), no further tasks and launches.
#define SMALL_RANGE CLBVH_HLBVH_SMALL_RANGE

// Builds the top-level subtree over entries [begin, end) (2 <= end - begin <= SMALL_RANGE) in
// place, below split `parent` on `side`: the cost of split_task evaluated at every plane
// between distinct centroids of each axis (ties keep the lowest axis and plane; where no plane
// separates the centroids, the median of the axis-0 order). Writes the links of its splits
// and clusters and reorders the range into the subtree's cluster order.
inline void finish_small(uint begin, uint end, uint parent, uint side, __global TopEntry* entries,
                         __global uint2* cluster_link, __global uint2* top_link, float area_unit) {
  const uint k = end - begin;
  TopEntry e[SMALL_RANGE];
  float3 blo[SMALL_RANGE];
  float3 bhi[SMALL_RANGE];
  float3 slo[SMALL_RANGE];
  float3 shi[SMALL_RANGE];
  float4 center[SMALL_RANGE];
  for (uint i = 0; i < k; ++i) {
    e[i] = entries[begin + i];
    blo[i] = vload3(0, e[i].lo);
    bhi[i] = vload3(0, e[i].hi);
    center[i] = (float4)(entry_center(&entries[begin + i]), 0.0f);
    slo[i] = blo[i] * area_unit;
    shi[i] = bhi[i] * area_unit;
  }
  uchar sorted[3][SAH_SMALL];
  uchar rank_of[3][SAH_SMALL];
  uchar out[SMALL_RANGE];  // the entry at each position of the subtree's order
  sweep_rank(center, k, sorted, rank_of);
  float4 right_area[SMALL_RANGE];
  SweepNode stack[SWEEP_PENDING];
  stack[0].mask[0] = stack[0].mask[1] = stack[0].mask[2] = (1ul << k) - 1ul;
  stack[0].parent = parent;
  stack[0].begin = 0;
  stack[0].side = (uchar)side;
  uint top = 1;
  while (top > 0) {
    const SweepNode node = stack[--top];
    const ulong mask0 = node.mask[0];
    const ulong mask1 = node.mask[1];
    const ulong mask2 = node.mask[2];
    const uint m = (uint)popcount(mask0);
    uint nl = 0;
    float cost = 0.0f;
    float node_area = 0.0f;
    uint axis = sweep_split(mask0, mask1, mask2, m, sorted, slo, shi, center, true, right_area, &nl,
                            &cost, &node_area);
    if (axis == 3) axis = 0;  // no plane separates the centroids: the median of axis 0
    ulong left_mask[3];
    float3 side_lo[2];
    float3 side_hi[2];
    sweep_partition(axis == 0 ? mask0 : (axis == 1 ? mask1 : mask2), m, axis, nl, sorted, rank_of,
                    blo, bhi, left_mask, side_lo, side_hi);
    const uint s = begin + node.begin + nl - 1;
    top_link[s] = (uint2)(node.parent, node.side);
    ulong side_mask[2][3];
    sweep_sides(&node, left_mask, side_mask);
    const uint child_begin[2] = {node.begin, node.begin + nl};
    const uint child_size[2] = {nl, m - nl};
    for (uint c = 0; c < 2; ++c) {
      if (child_size[c] != 1) continue;
      const uint q = sorted[0][lowest_bit(side_mask[c][0])];
      out[child_begin[c]] = (uchar)q;
      cluster_link[e[q].id] = (uint2)(s, c);
    }
    sweep_push(stack, &top, &node, side_mask, nl, m, s);
  }
  for (uint i = 0; i < k; ++i) entries[begin + i] = e[out[i]];
}

// The children of a task that split_task split nl clusters from the left: this node is split
// s; a side of one cluster links the cluster here, a side of up to SMALL_RANGE clusters gets
// its whole subtree here, a larger one becomes a task (in children, left first). Returns how
// many tasks it made (child_tasks). (hlbvh_split, hlbvh_top_group, hlbvh_top_subtrees.)
inline uint emit_children(const HlbvhTask task, uint nl, const float3* side_lo,
                          const float3* side_hi, __global TopEntry* entries_out,
                          HlbvhTask* children, __global uint2* cluster_link,
                          __global uint2* top_link, __global const SceneBounds* bounds) {
  uint made = 0;
  const uint s = task.begin + nl - 1;
  top_link[s] = (uint2)(task.parent, task.side);
  const uint child_begin[2] = {task.begin, task.begin + nl};
  const uint child_end[2] = {task.begin + nl, task.end};
  for (uint side = 0; side < 2; ++side) {
    const uint child_size = child_end[side] - child_begin[side];
    if (child_size == 1) {
      cluster_link[entries_out[child_begin[side]].id] = (uint2)(s, side);
    } else if (child_size <= SMALL_RANGE) {
      finish_small(child_begin[side], child_end[side], s, side, entries_out, cluster_link, top_link,
                   area_scale(bounds));
    } else {
      HlbvhTask child;
      child.begin = child_begin[side];
      child.end = child_end[side];
      child.parent = s;
      child.side = side;
      vstore3(side_lo[side], 0, child.lo);
      vstore3(side_hi[side], 0, child.hi);
      children[made++] = child;
    }
  }
  return made;
}

// How many tasks of the next level a task that splits nl clusters from the left makes.
inline uint child_tasks(const HlbvhTask task, uint nl) {
  return (nl > SMALL_RANGE) + (task.end - task.begin - nl > SMALL_RANGE);
}

// hlbvh_split
// Index space: at least counts[level] work-items (any local size), one per task of this level
// of the top tree; the others only take part in the group's slot count. Work-groups share
// nothing but the atomic counter that hands out the next level's queue slots, and nothing read
// here was written in this launch (a kernel boundary orders the levels).
// One task is binned, split and partitioned serially by its work-item: binned SAH over the
// task's cluster centroids (Wald 2007, "On fast Construction of SAH-based Bounding Volume
// Hierarchies"), min(bins, m) bins per axis for m clusters, cost A_L N_L + A_R N_R with N the
// cluster counts (the clusters' own costs are fixed; what the top tree adds is one node area
// per cluster merge); when every axis has all centroids in one bin, the object median of the
// range (kept in Morton order by the stable partition) instead.
// In:  [0] level, [1] bins (2..CLBVH_HLBVH_MAX_BINS), [2] entries_in (the cluster order as
//      the previous level left it), [4] tasks_in, [6] counts (this level's task count),
//      [9] bounds (the unit of the areas)
// Out: [3] entries_out (each task's range partitioned, left part first), [5] tasks_out (the
//      next level's, counted in [6]; the count after that is zeroed), [7] cluster_link (parent
//      split and side of a cluster that is a child here), [8] top_link (parent split and side
//      of each split made here, CLBVH_INVALID for the root), [10] status: CLBVH_STATUS_HLBVH_*.
//      [11] scratch: local size + 1 uints of local memory.
__kernel void hlbvh_split(uint level, uint bins, __global const TopEntry* entries_in,
                          __global TopEntry* entries_out, __global const HlbvhTask* tasks_in,
                          __global HlbvhTask* tasks_out, __global uint* counts,
                          __global uint2* cluster_link, __global uint2* top_link,
                          __global const SceneBounds* bounds, __global uint* status,
                          __local uint* scratch) {
  const uint t = get_global_id(0);
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  if (t == 0) LEVEL_COUNT(counts, level + 2) = 0;  // the launch after next counts there
  const bool active = t < LEVEL_COUNT(counts, level);
  HlbvhTask task;
  uint nl = 0;
  uint new_tasks = 0;
  float3 side_lo[2];
  float3 side_hi[2];
  if (active) {
    task = tasks_in[t];
    nl = split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
    new_tasks = child_tasks(task, nl);
  }

  // Queue slots for the next level: one atomic per work-group and contiguous slots for each
  // group (on a CPU, contended atomics and two cores writing the same lines of the queue cost
  // as much as the binning itself).
  scratch[lid] = new_tasks;
  barrier(CLK_LOCAL_MEM_FENCE);
  if (lid == 0) {
    uint sum = 0;
    for (uint w = 0; w < size; ++w) {
      const uint k = scratch[w];
      scratch[w] = sum;
      sum += k;
    }
    scratch[size] = sum > 0 ? atomic_add(&LEVEL_COUNT(counts, level + 1), sum) : 0;
  }
  barrier(CLK_LOCAL_MEM_FENCE);
  if (!active) return;
  HlbvhTask children[2];
  const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children, cluster_link,
                                  top_link, bounds);
  const uint slot = scratch[size] + scratch[lid];
  for (uint c = 0; c < made; ++c) tasks_out[slot + c] = children[c];
}

// hlbvh_top_group
// Index space: one work-group of any size. The top levels of few clusters without a launch
// per level (lib/hlbvh.cpp picks this path): hlbvh_init, then the levels of hlbvh_split, the
// group's work-items taking each level's tasks in turn, until a level has at least `spread`
// tasks; hlbvh_top_subtrees then finishes each of them. The same tree as hlbvh_split's, as
// every task writes only its own range of the entries and its own links.
// In:  [0] clusters, [1] C >= 2, [2] bins, [3] spread >= 1, [10] bounds
// Out: [8] cluster_link, [9] top_link, [11] status (as hlbvh_init and hlbvh_split); [12]
//      queue: queue[0] the tasks left (0: the tree is done), queue[1] their level's parity
//      (their tasks in tasks_b and their entries in entries_b when 1), queue[2] zero.
// Scratch: [4] [5] entries (C each) and [6] [7] tasks (C / 2 each), ping-pong between levels;
//      [13] local memory of 6 floats per work-item.
__kernel void hlbvh_top_group(__global const HlbvhCluster* clusters, uint count, uint bins,
                              uint spread, __global TopEntry* entries_a,
                              __global TopEntry* entries_b, __global HlbvhTask* tasks_a,
                              __global HlbvhTask* tasks_b, __global uint2* cluster_link,
                              __global uint2* top_link, __global const SceneBounds* bounds,
                              __global uint* status, __global uint* queue, __local float* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  __local uint* next_count = (__local uint*)scratch;
  init_top(clusters, count, entries_a, tasks_a, status, scratch);
  // The next level reads what this work-group's other work-items wrote: a global fence (on a
  // CPU work-items run in sequence and would see it anyway; a GPU's need not).
  barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
  uint tasks = 1;
  uint level = 0;
  for (; tasks > 0 && tasks < spread; ++level) {
    __global const TopEntry* entries_in = level & 1 ? entries_b : entries_a;
    __global TopEntry* entries_out = level & 1 ? entries_a : entries_b;
    __global const HlbvhTask* tasks_in = level & 1 ? tasks_b : tasks_a;
    __global HlbvhTask* tasks_out = level & 1 ? tasks_a : tasks_b;
    if (lid == 0) *next_count = 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint t = lid; t < tasks; t += size) {
      const HlbvhTask task = tasks_in[t];
      float3 side_lo[2];
      float3 side_hi[2];
      const uint nl =
          split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
      HlbvhTask children[2];
      const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children,
                                      cluster_link, top_link, bounds);
      const uint slot = made > 0 ? atomic_add(next_count, made) : 0;
      for (uint c = 0; c < made; ++c) tasks_out[slot + c] = children[c];
    }
    barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
    tasks = *next_count;  // the same for every work-item: the loop's barriers stay uniform
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0) {
    queue[0] = tasks;
    queue[1] = level & 1;
    queue[2] = 0;
  }
}

// Tasks pending in one work-item's depth-first walk of hlbvh_top_subtrees. The walk takes the
// smaller child of each split first and every task holds more than SMALL_RANGE clusters, so
// at most log2(C / SMALL_RANGE) + 1 < 32 tasks pend for C < 2^32.
#define TOP_PENDING 32

// Finishes the subtree of task t of the tasks that hlbvh_top_group left (hlbvh_top_subtrees).
inline void finish_subtree(uint t, uint parity0, uint bins, __global TopEntry* entries_a,
                           __global TopEntry* entries_b, __global const HlbvhTask* tasks_a,
                           __global const HlbvhTask* tasks_b, __global uint2* cluster_link,
                           __global uint2* top_link, __global const SceneBounds* bounds,
                           __global uint* status) {
  HlbvhTask pending[TOP_PENDING];
  uchar parity[TOP_PENDING];  // 1: the task's entries are in entries_b
  parity[0] = (uchar)parity0;
  pending[0] = parity[0] ? tasks_b[t] : tasks_a[t];
  uint top = 1;
  while (top > 0) {
    --top;
    const HlbvhTask task = pending[top];
    const uint p = parity[top];
    __global const TopEntry* entries_in = p ? entries_b : entries_a;
    __global TopEntry* entries_out = p ? entries_a : entries_b;
    float3 side_lo[2];
    float3 side_hi[2];
    const uint nl =
        split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
    HlbvhTask children[2];
    const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children, cluster_link,
                                    top_link, bounds);
    // The larger child pends below the smaller, which is taken next.
    const uint first =
        made == 2 && children[0].end - children[0].begin < children[1].end - children[1].begin ? 1
                                                                                               : 0;
    for (uint c = 0; c < made; ++c) {
      if (top == TOP_PENDING) {  // not reached (see TOP_PENDING); reported, never overrun
        atomic_or(status, CLBVH_STATUS_HLBVH_PENDING);
        return;
      }
      pending[top] = children[c == 0 ? first : 1 - first];
      parity[top++] = (uchar)(1 - p);
    }
  }
}

// hlbvh_top_subtrees
// Index space: any number of work-items (any local size), each taking the tasks that
// hlbvh_top_group left one by one from the atomic counter queue[2] (zero on entry), so that
// the subtrees spread over the work-items whatever their sizes and however the device hands
// out work-groups (PoCL gives each core a run of neighbouring groups, so one task per
// work-item ran two tasks on one core). Each task's subtree is finished alone, depth first:
// split_task and emit_children as the levels of hlbvh_split, the entries ping-pong by depth (a
// task's range is its own in both arrays). No work-item waits for another.
// In:  [0] bins, [7] bounds, [3] [4] tasks, [9] queue (queue[0] tasks, queue[1] their parity,
//      from hlbvh_top_group)
// In/out: [1] [2] entries, [9] queue[2]. Out: [5] cluster_link, [6] top_link, [8] status.
__kernel void hlbvh_top_subtrees(uint bins, __global TopEntry* entries_a,
                                 __global TopEntry* entries_b, __global const HlbvhTask* tasks_a,
                                 __global const HlbvhTask* tasks_b, __global uint2* cluster_link,
                                 __global uint2* top_link, __global const SceneBounds* bounds,
                                 __global uint* status, __global uint* queue) {
  const uint count = queue[0];
  for (uint t = atomic_inc(&queue[2]); t < count; t = atomic_inc(&queue[2])) {
    finish_subtree(t, queue[1], bins, entries_a, entries_b, tasks_a, tasks_b, cluster_link,
                   top_link, bounds, status);
  }
}

// hlbvh_finish
// Index space: C work-items (any local size), one per cluster; C >= 2.
// The top tree's boxes and figures, bottom-up from the clusters as in apetrei_build: at each
// top node the first arriving work-item stores its child slot and stops, the second merges
// both children (topology from hlbvh_split, boxes and figures from below) and goes on. The top
// levels are not collapsed into leaves: a leaf is a range of sorted positions, and the
// clusters below a top node are not adjacent in that order in general.
// In:  [0] C, [1] first, [2] clusters, [3] cluster_link, [4] top_link, [9] bounds
// In/out: [6] flags (CLBVH_INVALID at the top-level slots on entry and again on exit),
//      [10] status: [0] is copied into info, [1] set to the top tree's depth.
// In/out: [7] aux: the mailboxes (common.h, mail_put), empty on entry and again on exit.
// Out: [5] nodes (the top-level slots), [8] info (root, depth, counts, root box, SAH cost, status).
__kernel void hlbvh_finish(uint count, __global const uint* first,
                           __global const HlbvhCluster* clusters,
                           __global const uint2* cluster_link, __global const uint2* top_link,
                           __global BvhNode* nodes, __global uint* flags, __global uint* aux,
                           __global BuildInfo* info, __global const SceneBounds* bounds,
                           __global uint* status) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  __global const HlbvhCluster* c = &clusters[j];
  float3 lo = vload3(0, c->lo);
  float3 hi = vload3(0, c->hi);
  uint ref = c->ref;
  uint child_count = c->count;
  TopAux mine = {c->cost, c->height, c->inner, c->leaves};
  uint top_height = 0;  // top-level nodes on the way down from here (a cluster: 0)
  uint2 link = cluster_link[j];
  while (true) {
    const uint s = link.x;
    const uint side = link.y;
    const uint slot = first[s + 1] - 1;
    __global BvhChild* mine_slot = &nodes[slot].child[side];
    vstore3(lo, 0, mine_slot->lo);
    vstore3(hi, 0, mine_slot->hi);
    mine_slot->ref = ref;
    mine_slot->count = child_count;
    // The mailbox protocol of apetrei_build (common.h, mail_put): the words first, then the
    // exchange; the first arrival stops.
    __global uint* box = aux + (2 * slot + side) * CLBVH_MAIL_WORDS;
    mail_put(box, 0, as_uint(lo.x));
    mail_put(box, 1, as_uint(lo.y));
    mail_put(box, 2, as_uint(lo.z));
    mail_put(box, 3, as_uint(hi.x));
    mail_put(box, 4, as_uint(hi.y));
    mail_put(box, 5, as_uint(hi.z));
    mail_put(box, 6, as_uint(mine.cost));
    mail_put(box, 7, mine.height);
    mail_put(box, 8, mine.inner);
    mail_put(box, 9, mine.leaves);
    mail_put(box, 10, top_height);
    mail_publish();
    if (atomic_xchg(&flags[slot], 0u) == CLBVH_INVALID) return;
    flag_reset(&flags[slot]);  // ready for the next build; nobody reads it again now
    mail_acquire();
    mail_clear(box, TOP_MAIL_WORDS);

    __global uint* sib = aux + (2 * slot + 1 - side) * CLBVH_MAIL_WORDS;
    const float3 sib_lo = (float3)(as_float(mail_take(sib, 0)), as_float(mail_take(sib, 1)),
                                   as_float(mail_take(sib, 2)));
    const float3 sib_hi = (float3)(as_float(mail_take(sib, 3)), as_float(mail_take(sib, 4)),
                                   as_float(mail_take(sib, 5)));
    TopAux sa;
    sa.cost = as_float(mail_take(sib, 6));
    sa.height = mail_take(sib, 7);
    sa.inner = mail_take(sib, 8);
    sa.leaves = mail_take(sib, 9);
    top_height = 1 + max(top_height, mail_take(sib, 10));
    lo = fmin(lo, sib_lo);
    hi = fmax(hi, sib_hi);
    // Left before right whatever the arrival order, so the figures are deterministic.
    const TopAux left = side == 0 ? mine : sa;
    const TopAux right = side == 0 ? sa : mine;
    mine.cost = box_area(lo, hi, area_unit) + (left.cost + right.cost);
    mine.height = 1 + max(left.height, right.height);
    mine.inner = 1 + left.inner + right.inner;
    mine.leaves = left.leaves + right.leaves;
    ref = slot;
    child_count = 0;
    link = top_link[s];
    if (link.x == CLBVH_INVALID) break;
  }

  // Only the work-item that completed the top tree's root gets here.
  info->root = ref;
  info->root_count = 0;
  info->depth = mine.height;
  info->inner_nodes = mine.inner;
  info->leaves = mine.leaves;
  vstore3(lo, 0, info->root_lo);
  vstore3(hi, 0, info->root_hi);
  const float root_area = box_area(lo, hi, area_unit);
  info->sah_cost = root_area > 0.0f ? clbvh_div(mine.cost, root_area) : (float)mine.leaves;
  info->status = status[0];
  status[1] = top_height;
}

// ---------------------------------------------------------------------------------------------
// SAH subtrees (BuildOptions::hlbvh.cluster_sah): in place of the Apetrei radix tree, each unit's
// subtree (a cluster's, or a small top-level subtree's: hlbvh_units) is built from its
// primitives (at most SAH_SMALL) by full SAH sweeps (sweep_split), down to one primitive per leaf
// or a leaf by the termination rule, then collapsed bottom-up by the same SAH rule as apetrei_build
// (a subtree of at most max_leaf primitives becomes one leaf where that is no dearer; cT = cI = 1),
// which is optimal for the topology. The primitives of each node are a contiguous range of sorted
// positions, so the numbering of apetrei.cl holds: the node over [b, e) split after position b + nl
// - 1 is stored in slot b + nl - 1, and the cluster's last position stays free for the top level.

// Figures of one cluster-internal slot while the SAH subtree is built (scratch).
typedef struct SahSlot {
  uint begin;      // first sorted position of the node's range
  uint count;      // primitives in the range
  float cost;      // SAH cost of the node's subtree (after the collapse), not divided by the root
  uint height;     // internal levels (0 when collapsed)
  uint inner;      // reachable internal nodes (0 when collapsed)
  uint leaves;     // reachable leaves (1 when collapsed)
  uint collapsed;  // nonzero: the subtree is one leaf over [begin, begin + count)
  uint unused;
} SahSlot;

inline float3 sah_box_lo(__global const float* boxes, uint p) { return vload3(2 * p, boxes); }
inline float3 sah_box_hi(__global const float* boxes, uint p) { return vload3(2 * p + 1, boxes); }
inline void store_box_child(__global BvhChild* slot, float3 lo, float3 hi, uint ref, uint count) {
  vstore3(lo, 0, slot->lo);
  vstore3(hi, 0, slot->hi);
  slot->ref = ref;
  slot->count = count;
}

// The sweep over the range [b, e) of at most SAH_SMALL primitives, on private copies (the
// numbering of this section): `list` holds the range's primitives (their Morton positions) and
// gets them back in the subtree's leaf order; the range's root links itself into
// nodes[parent].child[up_side] (nothing when parent is CLBVH_INVALID, as for a whole unit);
// every split is appended to node_list[*listed] (parents first). The sweeps of the section
// "Full SAH sweeps" above: a node is one mask per axis, so a sweep walks the set bits in order
// and a partition is a few masks in registers, not a stable partition through memory per axis.
inline void sah_small(uint b, uint e, uint parent, uint up_side, __global uint* list,
                      __global const float* boxes, __global BvhNode* nodes,
                      __global uint* node_list, uint* listed, __global SahSlot* slots,
                      uint max_leaf, float area_unit) {
  const uint k = e - b;
  float3 blo[SAH_SMALL];
  float3 bhi[SAH_SMALL];
  // The boxes in units of the scene's largest extent, for the sweeps' areas (no extent
  // overflows there; scaling by a positive factor keeps every min and max).
  float3 slo[SAH_SMALL];
  float3 shi[SAH_SMALL];
  float4 center[SAH_SMALL];  // x, y, z: the centroid; w unused
  uint prim[SAH_SMALL];
  uchar sorted[3][SAH_SMALL];   // the primitive (0..k-1) of each rank, per axis
  uchar rank_of[3][SAH_SMALL];  // the rank of each primitive, per axis
  uchar out[SAH_SMALL];         // the primitive at each position of the leaf order
  for (uint i = 0; i < k; ++i) {
    const uint p = list[b + i];
    prim[i] = p;
    blo[i] = sah_box_lo(boxes, p);
    bhi[i] = sah_box_hi(boxes, p);
    center[i] = (float4)(blo[i] * 0.5f + bhi[i] * 0.5f, 0.0f);
    slo[i] = blo[i] * area_unit;
    shi[i] = bhi[i] * area_unit;
  }
  // Sorted by centroid on all three axes, ties by Morton position: the list of a range handed
  // here is ascending in position (hlbvh_cluster_sah's stable partitions keep it so).
  sweep_rank(center, k, sorted, rank_of);
  SweepNode stack[SWEEP_PENDING];
  stack[0].mask[0] = stack[0].mask[1] = stack[0].mask[2] = k == 64 ? ~0ul : (1ul << k) - 1ul;
  stack[0].parent = parent;
  stack[0].begin = 0;
  stack[0].side = (uchar)up_side;
  uint top = 1;
  if (k == 1) out[0] = 0;
  float4 right_area[SAH_SMALL];  // the three axes' areas right of each plane
  while (top > 0) {
    const SweepNode node = stack[--top];
    const ulong mask0 = node.mask[0];
    const ulong mask1 = node.mask[1];
    const ulong mask2 = node.mask[2];
    const uint m = (uint)popcount(mask0);
    if (m == 1) continue;  // only a one-primitive root gets here; it needs no node
    uint best_left = 0;
    float best_cost = 0.0f;
    float node_area = 0.0f;
    uint best_axis = sweep_split(mask0, mask1, mask2, m, sorted, slo, shi, center, false,
                                 right_area, &best_left, &best_cost, &node_area);
    if (best_axis == 3) best_axis = 0;  // (every plane is a candidate: not reached)
    // A range of at most max_leaf primitives below the root stays one leaf where that costs no
    // more than its best split with both sides as leaves (the termination rule of Wald 2007,
    // section 3, with cT = cI = 1): building the subtree below it only for the collapse to
    // undo it is most of the work at the bottom levels. The collapse of hlbvh_cluster_sah
    // still decides every node that is built, so this only leaves out subtrees that are
    // dearer than the leaf by the estimate; a side of two or three primitives costed as a
    // leaf is an upper bound of its subtree's cost.
    if (node.parent != CLBVH_INVALID && m <= max_leaf &&
        node_area * (float)m <= node_area + best_cost) {
      nodes[node.parent].child[node.side].ref = b + node.begin;
      nodes[node.parent].child[node.side].count = m;
      ulong rest = mask0;
      for (uint i = 0; i < m; ++i) {
        out[node.begin + i] = sorted[0][lowest_bit(rest)];
        rest &= rest - 1ul;
      }
      continue;
    }
    const uint s = b + node.begin + best_left - 1;
    node_list[(*listed)++] = s;
    slots[s].begin = b + node.begin;
    slots[s].count = m;
    if (node.parent != CLBVH_INVALID) nodes[node.parent].child[node.side].ref = s;
    // The left side: the best axis's first best_left ranks, mapped to the ranks of the other
    // axes; the right side is the rest of each mask.
    ulong left_mask[3];
    float3 side_lo[2];
    float3 side_hi[2];
    sweep_partition(best_axis == 0 ? mask0 : (best_axis == 1 ? mask1 : mask2), m, best_axis,
                    best_left, sorted, rank_of, blo, bhi, left_mask, side_lo, side_hi);
    ulong side_mask[2][3];
    sweep_sides(&node, left_mask, side_mask);
    const uint child_begin[2] = {node.begin, node.begin + best_left};
    const uint child_size[2] = {best_left, m - best_left};
    for (uint c = 0; c < 2; ++c) {
      const bool one = child_size[c] == 1;
      store_box_child(&nodes[s].child[c], side_lo[c], side_hi[c],
                      one ? b + child_begin[c] : CLBVH_INVALID, one ? 1u : 0u);
      if (one) out[child_begin[c]] = sorted[0][lowest_bit(side_mask[c][0])];
    }
    sweep_push(stack, &top, &node, side_mask, best_left, m, s);
  }
  for (uint i = 0; i < k; ++i) list[b + i] = prim[out[i]];
}

// hlbvh_cluster_sah
// Index space: U work-items (any local size), one per unit (a cluster, or with the layout of
// hlbvh_units a maximal top-level subtree of at most SAH_UNIT primitives); U >= 2. A
// work-item builds its unit's subtree serially by the full sweep of sah_small; work-items
// share nothing (each owns the positions [first[u], first[u + 1]) of every array below).
// Every unit has at most SAH_SMALL primitives: the host cuts larger clusters into runs of at
// most that many (hlbvh_chunk_clusters; kSahChunk in lib/hlbvh.cpp).
// In:  [0] first (U + 1 unit starts), [1] U, [2] order_in (the triangle at each position),
//      [3] vertices, [4] triangles, [5] max_leaf, [6] bounds (area unit).
// Out: [7] order_out (the triangle at each position of the new order), [8] tris (vertices in
//      that order), [9] nodes (the unit-internal slots), [10] clusters (one record per unit,
//      as apetrei_build writes a cluster's), [11] node_list: from first[u], the unit's
//      reachable internal nodes, parents before children (what the refit walks backwards).
// Scratch (by position): [12] boxes (6 floats each), [13] list, [14] slots (SahSlot per node
//      slot).
__kernel void hlbvh_cluster_sah(__global const uint* first, uint count,
                                __global const uint* order_in, __global const float* vertices,
                                __global const uint* triangles, uint max_leaf,
                                __global const SceneBounds* bounds, __global uint* order_out,
                                __global TriVerts* tris, __global BvhNode* nodes,
                                __global HlbvhCluster* clusters, __global uint* node_list,
                                __global float* boxes, __global uint* list,
                                __global SahSlot* slots) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  const uint b0 = first[j];
  const uint e0 = first[j + 1];
  const uint k = e0 - b0;

  // The primitives' boxes by their position in order_in; the list of the unit's primitives.
  for (uint p = b0; p < e0; ++p) {
    const uint3 t = vload3(order_in[p], triangles);
    const float3 a = load_vertex(vertices, t.x);
    const float3 b = load_vertex(vertices, t.y);
    const float3 c = load_vertex(vertices, t.z);
    vstore3(min(min(a, b), c), 2 * p, boxes);
    vstore3(max(max(a, b), c), 2 * p + 1, boxes);
    list[p] = p;
  }
  uint listed = 0;
  sah_small(b0, e0, CLBVH_INVALID, 0, list, boxes, nodes, node_list + b0, &listed, slots, max_leaf,
            area_unit);

  // The new order: the list holds every leaf's primitives at the leaf's positions.
  for (uint p = b0; p < e0; ++p) {
    const uint old = list[p];
    const uint tri = order_in[old];
    order_out[p] = tri;
    const uint3 t = vload3(tri, triangles);
    vstore3(load_vertex(vertices, t.x), 0, tris[p].v);
    vstore3(load_vertex(vertices, t.y), 1, tris[p].v);
    vstore3(load_vertex(vertices, t.z), 2, tris[p].v);
  }

  // The SAH collapse, children before parents (the list backwards).
  for (uint i = listed; i-- > 0;) {
    const uint s = node_list[b0 + i];
    float3 lo = (float3)(FLT_MAX);
    float3 hi = (float3)(-FLT_MAX);
    float cost = 0.0f;
    uint height = 0;
    uint inner = 0;
    uint leaves = 0;
    for (uint c = 0; c < 2; ++c) {
      __global BvhChild* child = &nodes[s].child[c];
      const float3 clo = vload3(0, child->lo);
      const float3 chi = vload3(0, child->hi);
      lo = min(lo, clo);
      hi = max(hi, chi);
      if (child->count > 0) {
        cost += box_area(clo, chi, area_unit) * (float)child->count;
        leaves += 1;
        continue;
      }
      __global const SahSlot* below = &slots[child->ref];
      if (below->collapsed) {
        child->ref = below->begin;
        child->count = below->count;
        leaves += 1;
      } else {
        height = max(height, below->height);
        inner += below->inner;
        leaves += below->leaves;
      }
      cost += below->cost;
    }
    const float area = box_area(lo, hi, area_unit);
    const uint m = slots[s].count;
    const float inner_cost = area + cost;
    const float leaf_cost = area * (float)m;
    const bool collapse = m <= max_leaf && leaf_cost <= inner_cost;
    slots[s].collapsed = collapse;
    slots[s].cost = collapse ? leaf_cost : inner_cost;
    slots[s].height = collapse ? 0 : 1 + height;
    slots[s].inner = collapse ? 0 : 1 + inner;
    slots[s].leaves = collapse ? 1 : leaves;
  }

  // The cluster's record, and its list cut down to the reachable nodes (parents first: a node
  // is reachable when its parent is and it was not collapsed).
  HlbvhCluster record;
  if (k == 1) {
    const float3 lo = sah_box_lo(boxes, b0);
    const float3 hi = sah_box_hi(boxes, b0);
    vstore3(lo, 0, record.lo);
    vstore3(hi, 0, record.hi);
    record.ref = b0;
    record.count = 1;
    record.cost = box_area(lo, hi, area_unit);
    record.height = 0;
    record.inner = 0;
    record.leaves = 1;
  } else {
    const uint root = node_list[b0];
    const float3 lo = min(vload3(0, nodes[root].child[0].lo), vload3(0, nodes[root].child[1].lo));
    const float3 hi = max(vload3(0, nodes[root].child[0].hi), vload3(0, nodes[root].child[1].hi));
    vstore3(lo, 0, record.lo);
    vstore3(hi, 0, record.hi);
    const bool collapsed = slots[root].collapsed;
    record.ref = collapsed ? b0 : root;
    record.count = collapsed ? k : 0;
    record.cost = slots[root].cost;
    record.height = slots[root].height;
    record.inner = slots[root].inner;
    record.leaves = slots[root].leaves;
    // Mark reachability in `collapsed` (1: unreachable or collapsed), then compact the list.
    uint kept = 0;
    for (uint i = 0; i < listed; ++i) {
      const uint s = node_list[b0 + i];
      if (slots[s].collapsed) continue;
      node_list[b0 + kept++] = s;
      for (uint c = 0; c < 2; ++c) {
        const BvhChild child = nodes[s].child[c];
        if (child.count == 0) continue;
        // A leaf child: an internal slot below it (a collapsed subtree) is unreachable.
        if (child.count > 1) {
          for (uint q = child.ref; q < child.ref + child.count - 1; ++q) slots[q].collapsed = 1;
        }
      }
    }
  }
  clusters[j] = record;
}

// hlbvh_cluster_sah_refit
// Index space: C work-items (any local size), one per cluster built by hlbvh_cluster_sah.
// The boxes of the cluster's subtree for new vertices, its topology kept: the triangles'
// vertices in the tree's order, then the reachable internal nodes children first (node_list
// backwards), then the cluster's record (box and SAH cost; the other figures stay).
// In:  [0] first, [1] C, [2] order (the tree's), [3] vertices, [4] triangles, [5] node_list,
//      [6] bounds
// In/out: [7] tris, [8] nodes, [9] clusters.
__kernel void hlbvh_cluster_sah_refit(__global const uint* first, uint count,
                                      __global const uint* order, __global const float* vertices,
                                      __global const uint* triangles,
                                      __global const uint* node_list,
                                      __global const SceneBounds* bounds, __global TriVerts* tris,
                                      __global BvhNode* nodes, __global HlbvhCluster* clusters) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  const uint b0 = first[j];
  const uint e0 = first[j + 1];
  for (uint p = b0; p < e0; ++p) {
    const uint3 t = vload3(order[p], triangles);
    vstore3(load_vertex(vertices, t.x), 0, tris[p].v);
    vstore3(load_vertex(vertices, t.y), 1, tris[p].v);
    vstore3(load_vertex(vertices, t.z), 2, tris[p].v);
  }
  __global HlbvhCluster* record = &clusters[j];
  float3 lo = (float3)(FLT_MAX);
  float3 hi = (float3)(-FLT_MAX);
  float cost = 0.0f;
  if (record->count > 0) {
    for (uint p = record->ref; p < record->ref + record->count; ++p) {
      for (uint v = 0; v < 3; ++v) {
        const float3 x = vload3(v, tris[p].v);
        lo = min(lo, x);
        hi = max(hi, x);
      }
    }
    cost = box_area(lo, hi, area_unit) * (float)record->count;
  } else {
    for (uint i = record->inner; i-- > 0;) {
      const uint s = node_list[b0 + i];
      for (uint c = 0; c < 2; ++c) {
        __global BvhChild* child = &nodes[s].child[c];
        float3 clo = (float3)(FLT_MAX);
        float3 chi = (float3)(-FLT_MAX);
        if (child->count > 0) {
          for (uint p = child->ref; p < child->ref + child->count; ++p) {
            for (uint v = 0; v < 3; ++v) {
              const float3 x = vload3(v, tris[p].v);
              clo = min(clo, x);
              chi = max(chi, x);
            }
          }
          cost += box_area(clo, chi, area_unit) * (float)child->count;
        } else {
          __global const BvhNode* below = &nodes[child->ref];
          clo = min(vload3(0, below->child[0].lo), vload3(0, below->child[1].lo));
          chi = max(vload3(0, below->child[0].hi), vload3(0, below->child[1].hi));
          cost += box_area(clo, chi, area_unit);
        }
        vstore3(clo, 0, child->lo);
        vstore3(chi, 0, child->hi);
      }
    }
    const uint root = record->ref;
    lo = min(vload3(0, nodes[root].child[0].lo), vload3(0, nodes[root].child[1].lo));
    hi = max(vload3(0, nodes[root].child[0].hi), vload3(0, nodes[root].child[1].hi));
    cost += box_area(lo, hi, area_unit);
  }
  vstore3(lo, 0, record->lo);
  vstore3(hi, 0, record->hi);
  record->cost = cost;
}

// ---------------------------------------------------------------------------------------------
// The layout of BuildOptions::hlbvh.cluster_sah. The top tree is built over the clusters' boxes
// first; then the clusters are laid out in the top tree's order, so that every top-level node
// covers a contiguous range of positions, and the maximal top-level subtrees of at most
// SAH_UNIT primitives (and the clusters larger than that) become the units that
// hlbvh_cluster_sah rebuilds from their primitives: below SAH_UNIT primitives nothing is
// bound to the Morton grid any more, and the SAH collapse can merge primitives of several
// clusters into one leaf. hlbvh_finish then joins the units' records as it joins clusters.

// (Not SAH_SMALL: lib/hlbvh.cpp holds the same bound as kSahUnit.)
#define SAH_UNIT 32

// hlbvh_cluster_boxes
// Index space: C work-items (any local size), one per Morton cluster.
// In:  [0] first (Morton cluster starts), [1] C, [2] order, [3] vertices, [4] triangles
// Out: [5] clusters: the box of each cluster's triangles (the other fields are not used by
//      the top-level build and are written later by hlbvh_cluster_sah).
__kernel void hlbvh_cluster_boxes(__global const uint* first, uint count,
                                  __global const uint* order, __global const float* vertices,
                                  __global const uint* triangles, __global HlbvhCluster* clusters) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  float3 lo = (float3)(FLT_MAX);
  float3 hi = (float3)(-FLT_MAX);
  for (uint p = first[j]; p < first[j + 1]; ++p) {
    const uint3 t = vload3(order[p], triangles);
    const float3 a = load_vertex(vertices, t.x);
    const float3 b = load_vertex(vertices, t.y);
    const float3 c = load_vertex(vertices, t.z);
    lo = min(lo, min(min(a, b), c));
    hi = max(hi, max(max(a, b), c));
  }
  vstore3(lo, 0, clusters[j].lo);
  vstore3(hi, 0, clusters[j].hi);
}

// hlbvh_layout
// Index space: one work-item (a serial pass over the C clusters; about C * 10 operations).
// The position of Morton cluster j in the top tree's order is s + side for its link (s,
// side): the left child of split s is the last cluster of the left range, position s, the
// right child the first of the right range, s + 1.
// In:  [0] first (Morton cluster starts, C + 1), [1] C, [2] cluster_link (by Morton index)
// Out: [3] at: the Morton index at each position; [4] new_first: C + 1 starts in the new
//      order; [5] new_link: the links by position.
__kernel void hlbvh_layout(__global const uint* first, uint count,
                           __global const uint2* cluster_link, __global uint* at,
                           __global uint* new_first, __global uint2* new_link) {
  if (get_global_id(0) != 0) return;
  for (uint j = 0; j < count; ++j) {
    const uint2 link = cluster_link[j];
    at[link.x + link.y] = j;
  }
  uint sum = 0;
  for (uint q = 0; q < count; ++q) {
    const uint j = at[q];
    new_first[q] = sum;
    sum += first[j + 1] - first[j];
    new_link[q] = cluster_link[j];
  }
  new_first[count] = sum;
}

// hlbvh_permute
// Index space: C work-items (any local size), one per position of the new cluster order.
// In:  [0] first (Morton starts), [1] new_first, [2] at, [3] C, [4] order (Morton order)
// Out: [5] new_order: each cluster's triangles moved to its new range, in the same order.
__kernel void hlbvh_permute(__global const uint* first, __global const uint* new_first,
                            __global const uint* at, uint count, __global const uint* order,
                            __global uint* new_order) {
  const uint q = get_global_id(0);
  if (q >= count) return;
  const uint j = at[q];
  const uint from = first[j];
  const uint to = new_first[q];
  for (uint i = 0; i < first[j + 1] - from; ++i) new_order[to + i] = order[from + i];
}

// hlbvh_units
// Index space: C work-items (any local size), one per cluster position q; C >= 2.
// Bottom-up over the top tree as in hlbvh_finish (the same flags protocol; the only datum, the
// range end, travels in the flag itself, so no mailbox): each
// work-item carries its subtree's range of positions [a, b] of the new order; at each split
// the first arrival stores its range end for the sibling and stops, the second has the
// node's range. A node of more than SAH_UNIT primitives ends the walk, and each child of it
// with at most SAH_UNIT primitives is a unit (unit_end[a] = b + 1 and unit_link[a] = its
// link; unit_end stays 0 elsewhere); so is a cluster of more than SAH_UNIT primitives by itself.
// The root has more than SAH_UNIT primitives (n > SAH_UNIT is the host's precondition).
// In:  [0] C, [1] first (starts in the new order, C + 1), [2] cluster_link (by position),
//      [3] top_link
// In/out: [4] flags (CLBVH_INVALID at the top-level slots on entry and again on exit)
// Out: [5] unit_end (all 0 on entry), [6] unit_link (by the first cluster position of each
//      unit)
__kernel void hlbvh_units(uint count, __global const uint* first,
                          __global const uint2* cluster_link, __global const uint2* top_link,
                          __global uint* flags, __global uint* unit_end,
                          __global uint2* unit_link) {
  const uint q = get_global_id(0);
  if (q >= count) return;
  uint a = q;
  uint b = q;
  uint2 link = cluster_link[q];
  if (first[q + 1] - first[q] > SAH_UNIT) {
    unit_end[q] = q + 1;
    unit_link[q] = link;
  }
  while (true) {
    const uint s = link.x;
    const uint side = link.y;
    const uint slot = first[s + 1] - 1;
    // The first arrival leaves the end of its range that its sibling lacks: a left child its
    // first position, a right child its last.
    const uint other = atomic_xchg(&flags[slot], side == 0 ? a : b);
    if (other == CLBVH_INVALID) return;
    flag_reset(&flags[slot]);
    // Our range and the sibling's.
    const uint mine_a = a;
    const uint mine_b = b;
    const uint sib_a = side == 0 ? s + 1 : other;
    const uint sib_b = side == 0 ? other : s;
    a = min(mine_a, sib_a);
    b = max(mine_b, sib_b);
    if (first[b + 1] - first[a] > SAH_UNIT) {
      // Each small child is a unit (a large one was handled below it).
      if (first[mine_b + 1] - first[mine_a] <= SAH_UNIT) {
        unit_end[mine_a] = mine_b + 1;
        unit_link[mine_a] = (uint2)(s, side);
      }
      if (first[sib_b + 1] - first[sib_a] <= SAH_UNIT) {
        unit_end[sib_a] = sib_b + 1;
        unit_link[sib_a] = (uint2)(s, 1 - side);
      }
    }
    link = top_link[s];
    if (link.x == CLBVH_INVALID) return;
  }
}

// hlbvh_unit_list
// Index space: one work-item (a serial pass over the C cluster positions).
// In:  [0] C, [1] first (starts in the new order), [2] unit_end, [3] unit_link (by position)
// Out: [4] header: HEADER_COUNT = the unit count U; [5] units_first: U + 1 starts, ascending;
//      [6] units_link: the link of each unit (parent split, side).
__kernel void hlbvh_unit_list(uint count, __global const uint* first, __global const uint* unit_end,
                              __global const uint2* unit_link, __global uint* header,
                              __global uint* units_first, __global uint2* units_link) {
  if (get_global_id(0) != 0) return;
  uint u = 0;
  uint q = 0;
  while (q < count) {
    const uint end = unit_end[q];
    units_first[u] = first[q];
    units_link[u] = unit_link[q];
    ++u;
    // A missing end (never expected) would loop forever; one cluster steps on instead.
    q = end > q ? end : q + 1;
  }
  units_first[u] = first[count];
  header[HEADER_COUNT] = u;
}

// hlbvh_chunk_clusters
// Index space: one work-item (a serial pass over the C clusters and the new starts).
// cluster_sah builds each cluster (or unit) in one work-item's private memory, at most
// SAH_SMALL primitives; a cluster of more than `chunk` (= SAH_SMALL) primitives (a dense
// object in one Morton cell: conference's largest holds 103,284 of its 331,179) is cut into
// runs of consecutive Morton positions, as many as it takes and of equal size within one,
// which become clusters of their own: the top tree splits them by binned SAH over their boxes.
// In:  [0] first (C + 1 starts), [1] chunk, [2] header: C (HEADER_COUNT)
// Out: [3] new_first (the starts of the cut clusters, then n), [2] header: their count
//      (HEADER_COUNT) and C (HEADER_UNCHUNKED).
__kernel void hlbvh_chunk_clusters(__global const uint* first, uint chunk, __global uint* header,
                                   __global uint* new_first) {
  if (get_global_id(0) != 0) return;
  const uint count = header[HEADER_COUNT];
  uint c = 0;
  for (uint j = 0; j < count; ++j) {
    // ceil(size / chunk) runs of equal size (within one), not runs of `chunk` and a remainder.
    const uint size = first[j + 1] - first[j];
    const uint pieces = (size + chunk - 1) / chunk;
    for (uint i = 0; i < pieces; ++i) {
      new_first[c++] = first[j] + (uint)(((ulong)size * i) / pieces);
    }
  }
  new_first[c] = first[count];
  header[HEADER_COUNT] = c;
  header[HEADER_UNCHUNKED] = count;
}
