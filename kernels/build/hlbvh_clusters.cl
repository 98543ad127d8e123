// The clusters of HLBVH (Pantaleoni & Luebke 2010, "HLBVH: Hierarchical LBVH Construction for
// Real-Time Ray Tracing of Dynamic Geometry", section 4): the runs of Morton-sorted primitives
// whose codes share their top bits. Their boundaries counted and scanned, their starts written;
// for BuildOptions::hlbvh.cluster_sah the prefix length chosen on the device from a histogram
// of the highest differing bit of neighbouring keys, and clusters above a bound cut into runs.

#include "hlbvh.h"
#include "shared.h"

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
