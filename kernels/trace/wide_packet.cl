// Packet traversal of the wide BVHs (BuildOptions::width 4 and 8, TraceOptions::packets):
// closest hit and any hit for PACKET coherent rays per work-item, one ray per vector lane
// (trace/packet.h), over the nodes and leaves of kernels/types.h ("Wide BVHs"). Each node fetch
// serves all the packet's rays: the W children's boxes are tested one after another, each on
// all lanes at once; a leaf's triangles likewise. As in trace/packet.cl, a lane's answer is the
// one its own traversal gives, bit for bit (the tie rule fixes the closest hit whatever the
// visiting order, and a lane tests a superset of the triangles it would test alone).
//
// The order of a visit: every child box on every live lane; the hit leaves are intersected at
// once (slot order); of the internal children that some lane still enters (its entry within
// that lane's closest hit), the one with the least entry over those lanes is visited next and
// the others are pushed, the farthest first, with that least entry, so that a pop beyond every
// lane's closest hit is dropped unread. Leaves take no stack entry.
//
// Build-time defines (set by the host, part of the program cache key): CLBVH_WIDTH and
// CLBVH_WIDE_COMPRESSED as trace/wide.h says, and
//   STACK_SIZE   entries of the packet's stack: a visit pushes at most W - 1 and descends one
//                level, so the host's (W - 1) x depth bound of trace/wide.cl holds.
// A push that would overflow sets CLBVH_STATUS_STACK_OVERFLOW and stops the packet (the host
// raises clbvh::Error). Tie rule and miss record: trace/hit.h.

#include "packet.h"
#include "wide.h"

// Child c's box in node `n` (as trace/wide.cl's wide_fetch decodes a compressed one).
CLBVH_INLINE void wide_packet_box_of(__global const float* n, uint c, float4* lo, float4* hi) {
#if CLBVH_WIDE_COMPRESSED
  __global const uint* node = (__global const uint*)n;
  __global const uchar* q = wide_planes(node);
  float l[3], h[3];
  for (uint a = 0; a < 3; ++a) {
    const float origin = wide_origin(node, a), step = wide_step(node, a);
    l[a] = origin + (float)q[8 * a + c] * step;
    h[a] = origin + (float)q[8 * (3 + a) + c] * step;
  }
  *lo = (float4)(l[0], l[1], l[2], 0.0f);
  *hi = (float4)(h[0], h[1], h[2], 0.0f);
#else
  *lo = (float4)(n[c], n[CLBVH_WIDTH + c], n[2 * CLBVH_WIDTH + c], 0.0f);
  *hi = (float4)(n[3 * CLBVH_WIDTH + c], n[4 * CLBVH_WIDTH + c], n[5 * CLBVH_WIDTH + c], 0.0f);
#endif
}

// The least of x over the lanes of m (+inf where m has none).
inline float min_lanes8_of(float8 x, int8 m) {
  return min_lanes8(select((float8)(INFINITY), x, m));
}

// The leaf of child word `word` on the lanes of `mask`: its triangles one after another, each on
// all lanes (component k of triangle j at 9 first + k count + j: stride count).
CLBVH_INLINE void wide_packet_leaf(const PacketRays* p, PacketState* s,
                                   __global const float* leaf_tris, __global const uint* order,
                                   uint word, int8 mask, bool any) {
  const uint first = CLBVH_WIDE_LEAF_FIRST(word);
  const uint count = CLBVH_WIDE_LEAF_COUNT(word);
  __global const float* base = leaf_tris + 9 * (size_t)first;
  for (uint j = 0; j < count; ++j) {
    packet_triangle(p, s, base + j, count, order + first + j, mask, any);
  }
}

// One packet visit of wide node *node (see the top of the file). Returns false when the packet
// is done (the stack empty, or an overflow flagged in *status), else sets *node.
CLBVH_INLINE bool wide_packet_visit(const PacketRays* p, PacketState* s, uint* node,
                                    __global const float* nodes, __global const float* leaf_tris,
                                    __global const uint* order, bool any, __global uint* status) {
  __global const float* n = nodes + WIDE_NODE_WORDS * (size_t)*node;
  float8 entry[CLBVH_WIDTH];
  int8 box[CLBVH_WIDTH];
  uint word[CLBVH_WIDTH];
  for (uint c = 0; c < CLBVH_WIDTH; ++c) {
    word[c] = as_uint(n[WIDE_WORDS_AT + c]);
    box[c] = (int8)(0);
    entry[c] = (float8)(INFINITY);
    if (word[c] == CLBVH_INVALID) continue;
    float4 lo, hi;
    wide_packet_box_of(n, c, &lo, &hi);
    box[c] = packet_box(p, s->box_tmax, lo, hi, &entry[c]);
    if ((word[c] & CLBVH_WIDE_LEAF_BIT) != 0) {
      if (any_lanes8(box[c])) wide_packet_leaf(p, s, leaf_tris, order, word[c], box[c], any);
      box[c] = (int8)(0);
    }
  }
  // The internal children some lane still enters (re-checked against the closest hits the
  // leaves may just have shortened), by their least entry, nearest first (insertion; equal
  // entries keep slot order).
  uint slot[CLBVH_WIDTH];
  float key[CLBVH_WIDTH];
  uint m = 0;
  for (uint c = 0; c < CLBVH_WIDTH; ++c) {
    const int8 go = box[c] & (entry[c] <= s->box_tmax);
    if (!any_lanes8(go)) continue;
    const float least = min_lanes8_of(entry[c], go);
    uint j = m++;
    while (j > 0 && key[j - 1] > least) {
      slot[j] = slot[j - 1];
      key[j] = key[j - 1];
      --j;
    }
    slot[j] = c;
    key[j] = least;
  }
  if (m > 0) {
    if (s->sp + (m - 1) > STACK_SIZE) {
      atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
      return false;
    }
    for (uint i = m - 1; i > 0; --i) {
      s->stack[s->sp] = word[slot[i]];
      s->stack_entry[s->sp] = key[i];
      ++s->sp;
    }
    *node = word[slot[0]];
    return true;
  }
  // Pop, dropping entries that every lane's closest hit now culls.
  const float reach = max_lanes8(s->box_tmax);
  while (s->sp > 0) {
    --s->sp;
    if (s->stack_entry[s->sp] <= reach) {
      *node = s->stack[s->sp];
      return true;
    }
  }
  return false;
}

CLBVH_INLINE void wide_packet_trace(uint first, __global const float8* rays, uint ray_count,
                                    __global const float* nodes, __global const float* leaf_tris,
                                    __global const uint* order, bool any, __global uint* status,
                                    PacketRays* p, PacketState* s) {
  packet_start(rays, ray_count, first, p, s);
  uint node = 0;
  while (wide_packet_visit(p, s, &node, nodes, leaf_tris, order, any, status)) {
  }
}

// traverse_wide_packet_closest / traverse_wide_packet_any
// Index space: ceil(ray_count / PACKET) work-items; work-item g traces rays
//   [PACKET g, min(PACKET g + PACKET, ray_count)). Inputs and outputs as traverse_wide_closest
//   and traverse_wide_any (no statistics variant).
__kernel void traverse_wide_packet_closest(TraceLaunch launch, __global const float8* rays,
                                           __global const float* nodes,
                                           __global const float* leaf_tris,
                                           __global const uint* order, __global float4* hits,
                                           __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= launch.ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  wide_packet_trace(first, rays, launch.ray_count, nodes, leaf_tris, order, false, status, &p,
                    &s);
  packet_write_hits(&s, first, launch.ray_count, hits);
}

__kernel void traverse_wide_packet_any(TraceLaunch launch, __global const float8* rays,
                                       __global const float* nodes,
                                       __global const float* leaf_tris,
                                       __global const uint* order, __global uchar* occluded,
                                       __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= launch.ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  wide_packet_trace(first, rays, launch.ray_count, nodes, leaf_tris, order, true, status, &p, &s);
  packet_write_occluded(&s, first, launch.ray_count, occluded);
}
