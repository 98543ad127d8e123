// Packet traversal of the binary BVH (CPU devices, TraceOptions::packets): closest hit and any
// hit for PACKET rays per work-item, with trace/stack.cl's tree, tests and tie rule.
//
// One work-item traces PACKET consecutive rays together, one ray per vector lane: a node is
// visited when any live lane hits one of its children, and each box and triangle test runs on
// all lanes at once with the operations of intersect_box and intersect_triangle lane by lane.
// A lane's answer is therefore the one its own traversal gives, bit for bit: the closest hit is
// fixed by the tie rule whatever the order of the visits, and a lane tests a superset of the
// triangles it would have tested alone. PoCL runs a group's work-items one after another as
// scalar code; here the vector lanes do the work that other work-items would have done.
// Coherent rays (camera rays, in row order) share most of their visits.
//
// Build-time defines (set by the host, part of the program cache key): STACK_SIZE, entries of
// the packet's private stack (trace/stack.cl says how the host chooses it).
//
// A push that would overflow the stack sets CLBVH_STATUS_STACK_OVERFLOW in the status word and
// stops the packet (the host raises clbvh::Error). Tie rule and miss record: trace/hit.h.

#include "packet.h"

// The leaf of sorted positions first .. first + count - 1 on the lanes of `mask`
// (packet_triangle per triangle, in order).
CLBVH_INLINE void packet_leaf(const PacketRays* p, PacketState* s, __global const float* tris,
                              __global const uint* order, uint first, uint count, int8 mask,
                              bool any) {
  for (uint k = 0; k < count; ++k) {
    const uint pos = first + k;
    packet_triangle(p, s, tris + 9 * (size_t)pos, 1, order + pos, mask, any);
  }
}

// One packet visit of internal node `node`: as traverse_visit, on the lanes. Returns false
// when the packet is done (the stack empty), else sets *node. A lane that is done (any hit)
// or idle has box_tmax -inf: it enters no box, and once every lane is done the pops are all
// dropped, so the packet ends after this visit.
CLBVH_INLINE bool packet_visit(const PacketRays* p, PacketState* s, uint* node,
                               __global const float4* nodes, __global const float* tris,
                               __global const uint* order, bool any, __global uint* status) {
  __global const float4* n = nodes + 4 * (size_t)*node;
  const float4 lo0 = n[0];
  const float4 hi0 = n[1];
  const float4 lo1 = n[2];
  const float4 hi1 = n[3];
  const uint ref0 = as_uint(lo0.w);
  const uint count0 = as_uint(hi0.w);
  const uint ref1 = as_uint(lo1.w);
  const uint count1 = as_uint(hi1.w);
  float8 entry0, entry1;
  const int8 box0 = packet_box(p, s->box_tmax, lo0, hi0, &entry0);
  const int8 box1 = packet_box(p, s->box_tmax, lo1, hi1, &entry1);
  // The hit leaves, child 0 first, in a loop of unknown trip count: one leaf test in the
  // kernel (Mesa's compiler inlines every call and unrolls every loop of constant trip count).
  const uint leaves =
      (uint)(count0 != 0 && any_lanes8(box0)) | ((uint)(count1 != 0 && any_lanes8(box1)) << 1);
  for (uint b = leaves; b != 0; b &= b - 1u) {
    const bool second = (b & 1u) == 0;
    packet_leaf(p, s, tris, order, second ? ref1 : ref0, second ? count1 : count0,
                second ? box1 : box0, any);
  }

  // Internal children, re-checked against closest hits the leaves may just have shortened.
  const int8 go0 =
      (count0 == 0 && ref0 != CLBVH_INVALID) ? box0 & (entry0 <= s->box_tmax) : (int8)(0);
  const int8 go1 =
      (count1 == 0 && ref1 != CLBVH_INVALID) ? box1 & (entry1 <= s->box_tmax) : (int8)(0);
  const bool any0 = any_lanes8(go0);
  const bool any1 = any_lanes8(go1);
  if (any0 && any1) {
    if (s->sp == STACK_SIZE) {
      atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
      return false;
    }
    // The nearer child first by the lanes that enter both: more of them nearer to child 0.
    const int8 both = go0 & go1;
    const int8 first0 = both & (entry0 <= entry1);
    const int8 first1 = both & (entry1 < entry0);
    const int n0 = -(first0.s0 + first0.s1 + first0.s2 + first0.s3 + first0.s4 + first0.s5 +
                     first0.s6 + first0.s7);
    const int n1 = -(first1.s0 + first1.s1 + first1.s2 + first1.s3 + first1.s4 + first1.s5 +
                     first1.s6 + first1.s7);
    const bool near0 = n0 >= n1;
    const float8 far_entry = near0 ? entry1 : entry0;
    const int8 far_go = near0 ? go1 : go0;
    s->stack[s->sp] = near0 ? ref1 : ref0;
    s->stack_entry[s->sp] = min_lanes8(select((float8)(INFINITY), far_entry, far_go));
    ++s->sp;
    *node = near0 ? ref0 : ref1;
    return true;
  }
  if (any0 || any1) {
    *node = any0 ? ref0 : ref1;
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

CLBVH_INLINE void packet_trace(uint first, __global const float8* rays, uint ray_count,
                               __global const float4* nodes, __global const float* tris,
                               __global const uint* order, uint root, uint root_count, bool any,
                               __global uint* status, PacketRays* p, PacketState* s) {
  packet_start(rays, ray_count, first, p, s);
  if (root == CLBVH_INVALID) return;
  if (root_count > 0) {
    packet_leaf(p, s, tris, order, root, root_count, (int8)(-1), any);
    return;
  }
  uint node = root;
  while (packet_visit(p, s, &node, nodes, tris, order, any, status)) {
  }
}

// traverse_packet_closest / traverse_packet_any
// Index space: ceil(ray_count / PACKET) work-items; work-item g traces rays
//   [PACKET g, min(PACKET g + PACKET, ray_count)). Inputs and outputs as traverse_stack_closest
//   and traverse_stack_any (no statistics variant).
__kernel void traverse_packet_closest(TraceLaunch launch, __global const float8* rays,
                                      __global const float4* nodes, __global const float* tris,
                                      __global const uint* order, __global float4* hits,
                                      __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= launch.ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  packet_trace(first, rays, launch.ray_count, nodes, tris, order, launch.root, launch.root_count,
               false, status, &p, &s);
  packet_write_hits(&s, first, launch.ray_count, hits);
}

__kernel void traverse_packet_any(TraceLaunch launch, __global const float8* rays,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, __global uchar* occluded,
                                  __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= launch.ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  packet_trace(first, rays, launch.ray_count, nodes, tris, order, launch.root, launch.root_count,
               true, status, &p, &s);
  packet_write_occluded(&s, first, launch.ray_count, occluded);
}
