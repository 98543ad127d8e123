// Stack traversal of the wide BVHs (BuildOptions::width 4 and 8; kernels/types.h, "Wide BVHs"):
// closest hit (trace) and any hit (occluded), one ray per work-item, the SIMD written inside the
// work-item with vector types: a node's W children's boxes are tested in one floatW step per
// axis (the robust slab test of Ize 2013, "Robust BVH Ray Traversal", JCGT 2(2), per lane), a
// leaf's up to W triangles in one floatW watertight test (Woop, Benthin & Wald 2013,
// "Watertight Ray/Triangle Intersection", JCGT 2(1), math/watertight_lanes.h), every lane with
// exactly the one-ray operations, so the hits are lib/oracle.cpp's bit for bit. (PoCL would
// vectorise across work-items only where the loop does not diverge, which a traversal loop
// always does; so the lanes are one ray's children and triangles, as in Wald, Benthin & Boulos
// 2008, "Getting Rid of Packets".)
//
// The order of a visit, as the 4-wide visit of trace/stack.cl: test the children's boxes
// against [tmin, closest hit so far] (widened by a few ulps, box_widen_up in trace/ray.h). One
// child hit (the common case): go there, push nothing. Several: sorted by entry distance,
// nearest first (equal entries keep slot order); the nearest is visited next (intersected if a
// leaf) and the others are pushed, the farthest first. No child left: pop (entries now beyond
// the closest hit are dropped unread). The stack holds (child word, entry distance). Any hit
// takes the hit children without a sort: the leaves first, then the internal ones, each in
// slot order.
//
// Build-time defines (set by the host, part of the program cache key): CLBVH_WIDTH and
// CLBVH_WIDE_COMPRESSED as trace/wide.h says, and
//   STACK_SIZE   entries of the private stack: a visit pushes at most W - 1 entries and goes
//                one level down, so (W - 1) x depth entries always suffice; the host passes
//                that rounded up to 32, at least 64.
//   CLBVH_STATS  1: the statistics variant, with one more argument (per-ray counters).
//
// A push that would overflow sets CLBVH_STATUS_STACK_OVERFLOW in the status word and stops the
// ray (the host raises clbvh::Error); it cannot happen with STACK_SIZE chosen as above.
//
// Tie rule of the closest hit and miss record: trace/hit.h (RayHit), as ref::trace_brute.

#include "hit.h"
#include "wide.h"

#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif

#if CLBVH_WIDTH == 8
#define WF float8
#define WI int8
#define WU uint8
#define AS_WU(x) as_uint8(x)
#define WIDE_LANES ((WI)(0, 1, 2, 3, 4, 5, 6, 7))
#define WIDE_LOAD(p) vload8(0, (p))
#define WIDE_STORE(x, p) vstore8((x), 0, (p))
#define WIDE_SLAB slab_distances8
#define WIDE_TRIANGLES watertight_hit8
#define WIDE_ANY any_lanes8
#elif CLBVH_WIDTH == 4
#define WF float4
#define WI int4
#define WU uint4
#define AS_WU(x) as_uint4(x)
#define WIDE_LANES ((WI)(0, 1, 2, 3))
#define WIDE_LOAD(p) vload4(0, (p))
#define WIDE_STORE(x, p) vstore4((x), 0, (p))
#define WIDE_SLAB slab_distances4
#define WIDE_TRIANGLES watertight_hit4
#define WIDE_ANY any_lanes4
#endif

// The fetch of node `index`: its children's boxes lane-wise (lo[a], hi[a] on axis a) and child
// words; compressed planes decoded as trace/wide.h says.
CLBVH_INLINE void wide_fetch(__global const float* nodes, uint index, WF* lo, WF* hi, WU* words) {
#if CLBVH_WIDE_COMPRESSED
  __global const uint* node = (__global const uint*)nodes + WIDE_NODE_WORDS * (size_t)index;
  __global const uchar* q = wide_planes(node);
  for (uint a = 0; a < 3; ++a) {
    const WF origin = (WF)(wide_origin(node, a));
    const WF step = (WF)(wide_step(node, a));
    lo[a] = origin + convert_float8(vload8(a, q)) * step;
    hi[a] = origin + convert_float8(vload8(3 + a, q)) * step;
  }
  *words = vload8(2, node);
#else
  __global const WF* node = (__global const WF*)nodes + 7 * (size_t)index;
  for (uint a = 0; a < 3; ++a) {
    lo[a] = node[a];
    hi[a] = node[3 + a];
  }
  *words = AS_WU(node[6]);
#endif
}

// The traversal state of one ray.
typedef struct WideTraversal {
  RayHit hit;  // the closest hit so far (hit.h)
  uint node;   // the internal node to visit next
  uint sp;     // entries on the stack
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
#endif
  uint word[STACK_SIZE];    // child words still to visit, the top at sp - 1
  float entry[STACK_SIZE];  // their entry distances
} WideTraversal;

// The lanes of a comparison result as bits (lane k: bit k).
CLBVH_INLINE uint wide_bits(WI m) {
  const WU b = AS_WU(m) & (WU)(1u);
#if CLBVH_WIDTH == 8
  return b.s0 | (b.s1 << 1) | (b.s2 << 2) | (b.s3 << 3) | (b.s4 << 4) | (b.s5 << 5) | (b.s6 << 6) |
         (b.s7 << 7);
#else
  return b.s0 | (b.s1 << 1) | (b.s2 << 2) | (b.s3 << 3);
#endif
}

// The leaf of child word `word` (CLBVH_WIDE_LEAF_BIT set): its up to W triangles in one lane
// step. Component k of the leaf's triangle j is at 9 first + k count + j (kernels/types.h), so
// one load per component gives the triangles in lanes 0 .. count - 1, and the ray's axis
// permutation (kx, ky, kz) picks the components to load: each lane gets the operations of
// intersect_triangle (trace/ray.h), a[kx] - org[kx] and so on, then watertight_hit. Closest
// hit: keeps the nearest by the tie rule of hit.h (the smallest t, then the smallest caller
// index; all lanes are tested against the closest hit before the leaf, which gives the same
// winner as testing them one after another) and returns false. Any hit: returns true at a hit.
CLBVH_INLINE bool wide_leaf(const TraceRay* ray, RayHit* h, __global const float* leaf_tris,
                            __global const uint* order, uint word, bool any) {
  const uint first = CLBVH_WIDE_LEAF_FIRST(word);
  const uint count = CLBVH_WIDE_LEAF_COUNT(word);
  __global const float* base = leaf_tris + 9 * (size_t)first;
  const uint kx = ray->perm.x, ky = ray->perm.y, kz = ray->perm.z;
  const float org[3] = {ray->org.x, ray->org.y, ray->org.z};
  const WF ox = (WF)(org[kx]), oy = (WF)(org[ky]), oz = (WF)(org[kz]);
  const WF pax = WIDE_LOAD(base + kx * count) - ox;
  const WF pay = WIDE_LOAD(base + ky * count) - oy;
  const WF paz = WIDE_LOAD(base + kz * count) - oz;
  const WF pbx = WIDE_LOAD(base + (3 + kx) * count) - ox;
  const WF pby = WIDE_LOAD(base + (3 + ky) * count) - oy;
  const WF pbz = WIDE_LOAD(base + (3 + kz) * count) - oz;
  const WF pcx = WIDE_LOAD(base + (6 + kx) * count) - ox;
  const WF pcy = WIDE_LOAD(base + (6 + ky) * count) - oy;
  const WF pcz = WIDE_LOAD(base + (6 + kz) * count) - oz;
#if CLBVH_STATS
  h->tests += count;
#endif
  const WI active = WIDE_LANES < (WI)((int)count);
  WF t, u, v;
  const WI hit =
      WIDE_TRIANGLES((WF)(ray->shear.x), (WF)(ray->shear.y), (WF)(ray->shear.z), pax, pay, paz, pbx,
                     pby, pbz, pcx, pcy, pcz, (WF)(ray->tmin), (WF)(h->t), active, &t, &u, &v);
  uint bits = wide_bits(hit);
  if (bits == 0) return false;
  if (any) {
    h->prim = order[first + (31u - clz(bits & (0u - bits)))];
    return true;
  }
  float ts[CLBVH_WIDTH], us[CLBVH_WIDTH], vs[CLBVH_WIDTH];
  WIDE_STORE(t, ts);
  WIDE_STORE(u, us);
  WIDE_STORE(v, vs);
  while (bits != 0) {
    const uint j = 31u - clz(bits & (0u - bits));
    bits &= bits - 1u;
    const uint prim = order[first + j];
    // ts[j] <= h->t (the test's upper end was h->t before this leaf; the winner so far may be
    // a lane of this leaf): "nearer, or as near with a smaller index".
    if (ts[j] < h->t || (ts[j] == h->t && prim < h->prim)) {
      h->t = ts[j];
      h->box_tmax = box_widen_up(ts[j]);
      h->u = us[j];
      h->v = vs[j];
      h->prim = prim;
    }
  }
  return false;
}

// Whether a child word names a leaf.
#define WIDE_IS_LEAF(word) (((word)&CLBVH_WIDE_LEAF_BIT) != 0)

// The hit children of internal node s->node, as bits (slot k: bit k), with their words and
// entry distances.
CLBVH_INLINE uint wide_hit_children(const TraceRay* ray, const WideTraversal* s,
                                    __global const float* nodes, uint* word, float* entry) {
  WF lo[3], hi[3];
  WU words;
  wide_fetch(nodes, s->node, lo, hi, &words);
  WF tnear = (WF)(ray->box_tmin);
  WF tfar = (WF)(s->hit.box_tmax);
#define WIDE_SLAB_AXIS(a, c)                                                          \
  {                                                                                   \
    WF tn, tf;                                                                        \
    WIDE_SLAB(lo[c], hi[c], (WF)(ray->org.a), (WF)(ray->inv.a), (WF)(ray->inv_far.a), \
              (WF)(ray->inv_back.a), (WI)(ray->neg.a), &tn, &tf);                     \
    tnear = select(tnear, tn, tn > tnear);                                            \
    tfar = select(tfar, tf, tf < tfar);                                               \
  }
  WIDE_SLAB_AXIS(x, 0)
  WIDE_SLAB_AXIS(y, 1)
  WIDE_SLAB_AXIS(z, 2)
#undef WIDE_SLAB_AXIS
  WIDE_STORE(words, word);
  WIDE_STORE(tnear, entry);
  return wide_bits((tnear <= tfar) & (words != (WU)(CLBVH_INVALID)));
}

// Pushes child word `word` with its entry distance; false (and the overflow flagged) when the
// stack is full, which STACK_SIZE rules out (see the top of the file).
CLBVH_INLINE bool wide_push(WideTraversal* s, uint word, float entry, __global uint* status) {
  if (s->sp == STACK_SIZE) {
    atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
    return false;
  }
  s->word[s->sp] = word;
  s->entry[s->sp] = entry;
  ++s->sp;
  return true;
}

// One step of the ray at child word s->node (see the top of the file): a leaf is intersected,
// an internal node's hit children ordered, the next one taken and the others pushed (a leaf
// is pushed like an internal child and intersected when its turn comes, so the kernel holds
// one leaf test, not one per branch: Mesa's compiler inlines every call). Returns false when
// the ray is done: stack empty, an any-hit found, or a stack overflow (flagged in *status).
CLBVH_INLINE bool wide_visit(const TraceRay* ray, WideTraversal* s, __global const float* nodes,
                             __global const float* leaf_tris, __global const uint* order, bool any,
                             __global uint* status) {
  if (WIDE_IS_LEAF(s->node)) {
    if (wide_leaf(ray, &s->hit, leaf_tris, order, s->node, any)) return false;
  } else {
#if CLBVH_STATS
    ++s->visits;
#endif
    uint word[CLBVH_WIDTH];
    float entry[CLBVH_WIDTH];
    uint bits = wide_hit_children(ray, s, nodes, word, entry);
    if (bits != 0 && (bits & (bits - 1u)) == 0) {
      // One child hit: no ordering, no push.
      s->node = word[31u - clz(bits)];
      return true;
    }
    if (bits != 0 && any) {
      // Any hit: the order matters only for how soon a hit ends the ray, and a hit never
      // shortens the interval (it ends the ray), so nothing pushed is ever culled: the leaves
      // first, then the internal children, each in slot order, without a sort.
      uint leaves = 0;
      for (uint b = bits; b != 0; b &= b - 1u) {
        const uint k = 31u - clz(b & (0u - b));
        leaves |= (uint)WIDE_IS_LEAF(word[k]) << k;
      }
      const uint first = leaves != 0 ? leaves : bits;
      const uint next = 31u - clz(first & (0u - first));
      bits &= ~(1u << next);
      // Pushed so that they pop in that order: the internal ones deepest, highest slot first.
      const uint internal = bits & ~leaves, rest = bits & leaves;
      for (uint b = internal; b != 0; b &= ~(1u << (31u - clz(b)))) {
        if (!wide_push(s, word[31u - clz(b)], entry[31u - clz(b)], status)) return false;
      }
      for (uint b = rest; b != 0; b &= ~(1u << (31u - clz(b)))) {
        if (!wide_push(s, word[31u - clz(b)], entry[31u - clz(b)], status)) return false;
      }
      s->node = word[next];
      return true;
    }
    if (bits != 0) {
      // The hit children by entry distance, nearest first (insertion; equal entries keep slot
      // order); the nearest visited next, the others pushed, the farthest first.
      uint slot[CLBVH_WIDTH];
      uint m = 0;
      while (bits != 0) {
        const uint k = 31u - clz(bits & (0u - bits));
        bits &= bits - 1u;
        uint j = m++;
        while (j > 0 && entry[slot[j - 1]] > entry[k]) {
          slot[j] = slot[j - 1];
          --j;
        }
        slot[j] = k;
      }
      for (uint j = m - 1; j > 0; --j) {
        if (!wide_push(s, word[slot[j]], entry[slot[j]], status)) return false;
      }
      s->node = word[slot[0]];
      return true;
    }
  }
  // Pop, dropping entries beyond the closest hit.
  while (s->sp > 0) {
    --s->sp;
    if (s->entry[s->sp] > s->hit.box_tmax) continue;
    s->node = s->word[s->sp];
    return true;
  }
  return false;
}

// Work-item i (< ray_count) runs its ray's loop from the root, node 0, to the end.
CLBVH_INLINE void wide_ray(uint i, __global const float8* rays, __global const float* nodes,
                           __global const float* leaf_tris, __global const uint* order, bool any,
                           __global uint* status, WideTraversal* s) {
  const float8 r = rays[i];
  ray_hit_init(&s->hit, r.s7);
  s->node = 0;
  s->sp = 0;
#if CLBVH_STATS
  s->visits = 0;
#endif
  if (!ray_is_valid(r.s012, r.s3, r.s456, r.s7)) return;
  TraceRay ray;
  make_trace_ray(r, &ray);
  while (wide_visit(&ray, s, nodes, leaf_tris, order, any, status)) {
  }
}

// traverse_wide_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items at
//   or past ray_count do nothing.
// In:  [0] launch (TraceLaunch: ray_count; root and root_count unused, the root is node 0),
//      [1] rays (float8: origin.xyz, tmin, dir.xyz, tmax; clbvh::Ray), [2] nodes (7 floatW per
//      wide node, or CLBVH_WIDE_COMPRESSED_WORDS words compressed), [3] leaf_tris (the leaf
//      triangles, kernels/types.h), [4] order (caller triangle index per sorted position).
// Out: [5] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [6] status (atomic_or of
//      CLBVH_STATUS_STACK_OVERFLOW; the host zeroes it), [7] counters (CLBVH_STATS only: uint2
//      node visits, triangle tests per ray).
__kernel void traverse_wide_closest(TraceLaunch launch, __global const float8* rays,
                                    __global const float* nodes, __global const float* leaf_tris,
                                    __global const uint* order, __global float4* hits,
                                    __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  WideTraversal s;
  wide_ray(i, rays, nodes, leaf_tris, order, false, status, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_wide_any
// Index space and inputs [0]-[4] as traverse_wide_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [5] occluded (uchar: 1 hit, 0 none), [6] status, [7] counters as above.
__kernel void traverse_wide_any(TraceLaunch launch, __global const float8* rays,
                                __global const float* nodes, __global const float* leaf_tris,
                                __global const uint* order, __global uchar* occluded,
                                __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  WideTraversal s;
  wide_ray(i, rays, nodes, leaf_tris, order, true, status, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
