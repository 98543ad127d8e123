// Ray packets (TraceOptions::packets): PACKET rays of one work-item, one per vector lane, with
// the per-lane box and triangle tests and the state that trace/packet.cl (binary trees) and
// trace/wide_packet.cl (wide trees) share. Each test runs the operations of intersect_box and
// intersect_triangle (trace/ray.h) lane by lane, so a lane's answer is the one its own
// traversal gives, bit for bit.
//
// STACK_SIZE (a build-time define set by the host): entries of the packet's private stack.
#ifndef CLBVH_TRACE_PACKET_H
#define CLBVH_TRACE_PACKET_H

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

// A vertex (its x, y, z at v[0], v[stride], v[2 stride]) translated to each lane's origin and
// permuted into its ray frame (kx, ky, kz).
CLBVH_INLINE void packet_vertex(const PacketRays* p, __global const float* v, uint stride,
                                float8* x, float8* y, float8* z) {
  const float8 tx = (float8)(v[0]) - p->ox;
  const float8 ty = (float8)(v[stride]) - p->oy;
  const float8 tz = (float8)(v[2 * stride]) - p->oz;
  *x = select(select(tz, ty, p->kx == 1), tx, p->kx == 0);
  *y = select(select(tz, ty, p->ky == 1), tx, p->ky == 0);
  *z = select(select(tz, ty, p->kz == 1), tx, p->kz == 0);
}

// intersect_triangle of one triangle (component k of its vertices at tv[k stride], k = 0 .. 8:
// a.xyz, b.xyz, c.xyz) of caller index *prim_at on the lanes of `mask`; closest hit: keeps each
// lane's nearest (the tie rule); any hit: a lane that hits is done (t = -inf, prim set).
CLBVH_INLINE void packet_triangle(const PacketRays* p, PacketState* s, __global const float* tv,
                                  uint stride, __global const uint* prim_at, int8 mask, bool any) {
  float8 pax, pay, paz, pbx, pby, pbz, pcx, pcy, pcz;
  packet_vertex(p, tv, stride, &pax, &pay, &paz);
  packet_vertex(p, tv + 3 * stride, stride, &pbx, &pby, &pbz);
  packet_vertex(p, tv + 6 * stride, stride, &pcx, &pcy, &pcz);
  float8 hit_t, hit_u, hit_v;
  const int8 ok = watertight_hit8(p->sx, p->sy, p->sz, pax, pay, paz, pbx, pby, pbz, pcx, pcy, pcz,
                                  p->tmin, s->t, mask, &hit_t, &hit_u, &hit_v);
  if (!any_lanes8(ok)) return;
  const uint prim = *prim_at;
  if (any) {
    s->prim = select(s->prim, (uint8)(prim), as_uint8(ok));
    s->t = select(s->t, (float8)(-INFINITY), ok);
    s->box_tmax = s->t;
    return;
  }
  // hit_t <= t here, so this is "nearer, or as near with a smaller index".
  const int8 take = ok & ((hit_t < s->t) | as_int8((uint8)(prim) < s->prim));
  s->t = select(s->t, hit_t, take);
  s->box_tmax = select(s->box_tmax, box_widen_up8(hit_t), take);
  s->u = select(s->u, hit_u, take);
  s->v = select(s->v, hit_v, take);
  s->prim = select(s->prim, (uint8)(prim), as_uint8(take));
}

// Writes the packet's closest hits (clbvh::Hit as float4) of rays first .. ray_count - 1.
CLBVH_INLINE void packet_write_hits(const PacketState* s, uint first, uint ray_count,
                                    __global float4* hits) {
  float t[PACKET], u[PACKET], v[PACKET];
  uint prim[PACKET];
  vstore8(s->t, 0, t);
  vstore8(s->u, 0, u);
  vstore8(s->v, 0, v);
  vstore8(s->prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < ray_count; ++j) {
    hits[first + j] = prim[j] == CLBVH_INVALID
                          ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                          : (float4)(t[j], u[j], v[j], as_float(prim[j]));
  }
}

// Writes the packet's any-hit answers (uchar: 1 hit, 0 none) of rays first .. ray_count - 1.
CLBVH_INLINE void packet_write_occluded(const PacketState* s, uint first, uint ray_count,
                                        __global uchar* occluded) {
  uint prim[PACKET];
  vstore8(s->prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < ray_count; ++j) {
    occluded[first + j] = prim[j] != CLBVH_INVALID ? 1 : 0;
  }
}

#endif  // CLBVH_TRACE_PACKET_H
