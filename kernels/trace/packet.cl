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

#include "hit.h"

#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif

#define PACKET 8

typedef struct PacketRays {
  float8 ox, oy, oz;  // origins
  float8 ix, iy, iz;  // inv
  float8 fx, fy, fz;  // inv_far
  float8 bx, by, bz;  // inv_back
  int8 nx, ny, nz;    // neg
  float8 sx, sy, sz;  // shear
  int8 kx, ky, kz;    // perm: the axes kx, ky, kz
  float8 tmin;        // tmin
  float8 box_tmin;    // tmin widened for the box test
} PacketRays;

typedef struct PacketState {
  float8 t;         // closest hit so far; -inf for a lane that is done (any hit) or idle
  float8 box_tmax;  // t widened for the box test (box_widen_up)
  float8 u, v;
  uint8 prim;  // caller triangle index, CLBVH_INVALID while none
  uint sp;
  uint stack[STACK_SIZE];
  float stack_entry[STACK_SIZE];  // the least entry distance of the lanes that go there
} PacketState;

inline float min_lanes8(float8 x) {
  const float4 a = fmin(x.lo, x.hi);
  const float2 b = fmin(a.lo, a.hi);
  return fmin(b.x, b.y);
}

inline float max_lanes8(float8 x) {
  const float4 a = fmax(x.lo, x.hi);
  const float2 b = fmax(a.lo, a.hi);
  return fmax(b.x, b.y);
}

// box_widen_up lane by lane.
inline float8 box_widen_up8(float8 t) {
  const float8 slack = fabs(t) * 0x1p-20f;
  return select(t + slack, t, isinf(t));
}

// Loads rays first .. first + PACKET - 1 (those below ray_count and valid; the others idle).
CLBVH_INLINE void packet_start(__global const float8* rays, uint ray_count, uint first,
                               PacketRays* p, PacketState* s) {
  float o[3][PACKET], inv[3][PACKET], fa[3][PACKET], ba[3][PACKET], sh[3][PACKET];
  int ng[3][PACKET], pm[3][PACKET];
  float tmin[PACKET], box_tmin[PACKET], t[PACKET];
  for (uint j = 0; j < PACKET; ++j) {
    const uint i = first + j;
    const float8 r = i < ray_count ? rays[i] : (float8)(0.0f);
    const bool valid = i < ray_count && ray_is_valid(r.s012, r.s3, r.s456, r.s7);
    // An idle lane: tmin 1 > tmax -inf, so neither test passes.
    TraceRay ray;
    make_trace_ray(valid ? r : (float8)(0.0f, 0.0f, 0.0f, 1.0f, 1.0f, 1.0f, 1.0f, -INFINITY), &ray);
    const float3 org = ray.org, iv = ray.inv, fr = ray.inv_far, bk = ray.inv_back, shr = ray.shear;
    const int3 neg = ray.neg;
    o[0][j] = org.x, o[1][j] = org.y, o[2][j] = org.z;
    inv[0][j] = iv.x, inv[1][j] = iv.y, inv[2][j] = iv.z;
    fa[0][j] = fr.x, fa[1][j] = fr.y, fa[2][j] = fr.z;
    ba[0][j] = bk.x, ba[1][j] = bk.y, ba[2][j] = bk.z;
    ng[0][j] = neg.x, ng[1][j] = neg.y, ng[2][j] = neg.z;
    sh[0][j] = shr.x, sh[1][j] = shr.y, sh[2][j] = shr.z;
    pm[0][j] = (int)ray.perm.x, pm[1][j] = (int)ray.perm.y, pm[2][j] = (int)ray.perm.z;
    tmin[j] = ray.tmin;
    box_tmin[j] = ray.box_tmin;
    t[j] = ray.tmax;
  }
  p->ox = vload8(0, o[0]), p->oy = vload8(0, o[1]), p->oz = vload8(0, o[2]);
  p->ix = vload8(0, inv[0]), p->iy = vload8(0, inv[1]), p->iz = vload8(0, inv[2]);
  p->fx = vload8(0, fa[0]), p->fy = vload8(0, fa[1]), p->fz = vload8(0, fa[2]);
  p->bx = vload8(0, ba[0]), p->by = vload8(0, ba[1]), p->bz = vload8(0, ba[2]);
  p->nx = vload8(0, ng[0]), p->ny = vload8(0, ng[1]), p->nz = vload8(0, ng[2]);
  p->sx = vload8(0, sh[0]), p->sy = vload8(0, sh[1]), p->sz = vload8(0, sh[2]);
  p->kx = vload8(0, pm[0]), p->ky = vload8(0, pm[1]), p->kz = vload8(0, pm[2]);
  p->tmin = vload8(0, tmin);
  p->box_tmin = vload8(0, box_tmin);
  s->t = vload8(0, t);
  s->box_tmax = box_widen_up8(s->t);
  s->u = s->v = (float8)(0.0f);
  s->prim = (uint8)(CLBVH_INVALID);
  s->sp = 0;
}

// intersect_box of the box [lo, hi] on every lane against [box_tmin, box_tmax].
CLBVH_INLINE int8 packet_box(const PacketRays* p, float8 box_tmax, float4 lo, float4 hi,
                             float8* entry) {
  float8 tnear = p->box_tmin;
  float8 tfar = box_tmax;
#define CLBVH_PACKET_SLAB(a, o, i, f, b, n)                                                  \
  {                                                                                          \
    float8 tn, tf;                                                                           \
    slab_distances8((float8)(lo.a), (float8)(hi.a), p->o, p->i, p->f, p->b, p->n, &tn, &tf); \
    tnear = select(tnear, tn, tn > tnear);                                                   \
    tfar = select(tfar, tf, tf < tfar);                                                      \
  }
  CLBVH_PACKET_SLAB(x, ox, ix, fx, bx, nx)
  CLBVH_PACKET_SLAB(y, oy, iy, fy, by, ny)
  CLBVH_PACKET_SLAB(z, oz, iz, fz, bz, nz)
#undef CLBVH_PACKET_SLAB
  *entry = tnear;
  return tnear <= tfar;
}

// A vertex translated to each lane's origin and permuted into its ray frame (kx, ky, kz).
CLBVH_INLINE void packet_vertex(const PacketRays* p, __global const float* v, float8* x, float8* y,
                                float8* z) {
  const float8 tx = (float8)(v[0]) - p->ox;
  const float8 ty = (float8)(v[1]) - p->oy;
  const float8 tz = (float8)(v[2]) - p->oz;
  *x = select(select(tz, ty, p->kx == 1), tx, p->kx == 0);
  *y = select(select(tz, ty, p->ky == 1), tx, p->ky == 0);
  *z = select(select(tz, ty, p->kz == 1), tx, p->kz == 0);
}

// intersect_triangle of the triangles at sorted positions first .. first + count - 1 on the
// lanes of `mask`; closest hit: keeps each lane's nearest (the tie rule); any hit: a lane that
// hits is done (t = -inf, prim set).
CLBVH_INLINE void packet_leaf(const PacketRays* p, PacketState* s, __global const float* tris,
                              __global const uint* order, uint first, uint count, int8 mask,
                              bool any) {
  for (uint k = 0; k < count; ++k) {
    const uint pos = first + k;
    __global const float* tv = tris + 9 * (size_t)pos;
    float8 pax, pay, paz, pbx, pby, pbz, pcx, pcy, pcz;
    packet_vertex(p, tv, &pax, &pay, &paz);
    packet_vertex(p, tv + 3, &pbx, &pby, &pbz);
    packet_vertex(p, tv + 6, &pcx, &pcy, &pcz);
    float8 hit_t, hit_u, hit_v;
    const int8 ok = watertight_hit8(p->sx, p->sy, p->sz, pax, pay, paz, pbx, pby, pbz, pcx, pcy,
                                    pcz, p->tmin, s->t, mask, &hit_t, &hit_u, &hit_v);
    if (!any_lanes8(ok)) continue;
    const uint prim = order[pos];
    if (any) {
      s->prim = select(s->prim, (uint8)(prim), as_uint8(ok));
      s->t = select(s->t, (float8)(-INFINITY), ok);
      s->box_tmax = s->t;
      continue;
    }
    // hit_t <= t here, so this is "nearer, or as near with a smaller index".
    const int8 take = ok & ((hit_t < s->t) | as_int8((uint8)(prim) < s->prim));
    s->t = select(s->t, hit_t, take);
    s->box_tmax = select(s->box_tmax, box_widen_up8(hit_t), take);
    s->u = select(s->u, hit_u, take);
    s->v = select(s->v, hit_v, take);
    s->prim = select(s->prim, (uint8)(prim), as_uint8(take));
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
  if (count0 != 0 && any_lanes8(box0)) packet_leaf(p, s, tris, order, ref0, count0, box0, any);
  if (count1 != 0 && any_lanes8(box1)) packet_leaf(p, s, tris, order, ref1, count1, box1, any);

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
  float t[PACKET], u[PACKET], v[PACKET];
  uint prim[PACKET];
  vstore8(s.t, 0, t);
  vstore8(s.u, 0, u);
  vstore8(s.v, 0, v);
  vstore8(s.prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < launch.ray_count; ++j) {
    hits[first + j] = prim[j] == CLBVH_INVALID
                          ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                          : (float4)(t[j], u[j], v[j], as_float(prim[j]));
  }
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
  uint prim[PACKET];
  vstore8(s.prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < launch.ray_count; ++j) {
    occluded[first + j] = prim[j] != CLBVH_INVALID ? 1 : 0;
  }
}
