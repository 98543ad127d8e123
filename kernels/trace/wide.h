// What the wide traversals (trace/wide.cl, one ray per work-item; trace/wide_packet.cl, packets)
// share: the build-time defines of the tree's format and the decode of its compressed planes
// (kernels/types.h, "Wide BVHs" and "Compressed 8-wide nodes").
//
// Build-time defines (set by the host, part of the program cache key):
//   CLBVH_WIDTH  W, 4 or 8: the tree's width (default 4).
//   CLBVH_WIDE_COMPRESSED  1: compressed 8-wide nodes, each child box decoded at the fetch as
//                the builder decoded it (build/wide.cl, wide_compress).
#ifndef CLBVH_TRACE_WIDE_H
#define CLBVH_TRACE_WIDE_H

#ifndef CLBVH_WIDTH
#define CLBVH_WIDTH 4
#endif
#if CLBVH_WIDTH != 4 && CLBVH_WIDTH != 8
#error "CLBVH_WIDTH must be 4 or 8"
#endif
#ifndef CLBVH_WIDE_COMPRESSED
#define CLBVH_WIDE_COMPRESSED 0
#endif
#if CLBVH_WIDE_COMPRESSED && CLBVH_WIDTH != 8
#error "compressed wide nodes are 8-wide"
#endif

// Words per node, and the child words' offset in a node.
#if CLBVH_WIDE_COMPRESSED
#define WIDE_NODE_WORDS CLBVH_WIDE_COMPRESSED_WORDS
#define WIDE_WORDS_AT 16u
#else
#define WIDE_NODE_WORDS (7u * CLBVH_WIDTH)
#define WIDE_WORDS_AT (6u * CLBVH_WIDTH)
#endif

// A compressed node's grid on axis a: plane q is origin + (float)q * step, the product exact
// (an 8-bit q times a power of two) and the sum rounded, which is the box the builder checked
// to contain the child's exact one.
CLBVH_INLINE float wide_origin(__global const uint* node, uint a) { return as_float(node[a]); }
CLBVH_INLINE float wide_step(__global const uint* node, uint a) {
  return as_float(((node[3] >> (8 * a)) & 0xFFu) << 23);  // 2^(byte - 127)
}
// The quantised planes: lo of axis a in bytes 8a .. 8a + 7, hi in 8 (3 + a) ..
CLBVH_INLINE __global const uchar* wide_planes(__global const uint* node) {
  return (__global const uchar*)(node + 4);
}

#endif
