// Stack-based traversal of the binary BVH (kernels/types.h: BvhNode holds both children's
// boxes, so one 64-byte fetch tests two boxes): closest hit (trace) and any hit (occluded).
//
// Per ray, trace/ray.h gives the robust slab test (Ize 2013, "Robust BVH Ray Traversal",
// JCGT 2(2)) and the watertight triangle test (Woop, Benthin, Wald 2013, "Watertight
// Ray/Triangle Intersection", JCGT 2(1)), the latter bit-identical to lib/oracle.cpp.
//
// The order of a visit: test both children's boxes against [tmin, closest hit so far] (widened
// by a few ulps, see box_widen_up in trace/ray.h); intersect the triangles of hit leaf children at
// once; of the hit internal children whose entry distance is still within the closest hit, descend
// into the nearer (entry distance; child 0 on a tie) and push the other; with none, pop. The stack
// holds node indices only.
//
// CLBVH_STACK_WIDE (the host's default on CPU devices, TraceOptions::stack_width) replaces that
// visit with a 4-wide one (traverse_visit4): the node's two children are opened at once where
// they are internal, and the up to four boxes below them are tested in one float4 step per
// axis (intersect_box4, the same per-lane arithmetic as intersect_box). Hit slots are taken
// nearest first; the stack holds (child words, entry distance), so that pops beyond the closest
// hit are dropped without a read. Same hits bit for bit (the tie rule below does not depend on
// the visiting order). On PoCL, where a work-item's loop is scalar code, this halves the visits,
// keeps the box tests in vector registers and has fewer unpredictable branches per level, so it
// is faster for every ray kind (docs/DECISIONS.md).
//
// One work-item per ray runs its own loop to the end. A lockstep formulation (the group steps
// together, one visit per step, a barrier and a local-memory vote per step) lost on PoCL
// (docs/DECISIONS.md): the visit is too branchy for PoCL's work-item loops to overlap several
// rays' node fetches, and on GPUs a group's work-items already run in lockstep. So there is one
// formulation.
//
// Build-time defines (set by the host, part of the program cache key):
//   STACK_SIZE   entries of the private stack (default 64). The host passes 64 when the tree
//                has fewer than 64 internal levels, else the depth rounded up to 32: a visit
//                at internal level L holds at most L - 1 entries and pushes at most one more.
//                For the 4-wide visit, 64 up to 3 ceil(depth / 2) entries, else that bound
//                rounded up to 32 (a visit descends two levels and pushes at most three).
//   CLBVH_STACK_WIDE  1: the 4-wide visit over the binary trees (default 0: binary visit).
//   CLBVH_STATS  1: the statistics variant, with one more argument (per-ray counters). The
//                default build has no counting code.
//
// A push that would overflow the stack sets CLBVH_STATUS_STACK_OVERFLOW in the status word and
// stops that ray (its result is then meaningless; the host raises clbvh::Error). It cannot
// happen when STACK_SIZE is chosen as above.
//
// Tie rule of the closest hit and miss record: trace/hit.h (RayHit), as ref::trace_brute.

#include "stack.h"
#include "box4.h"

#ifndef CLBVH_STACK_WIDE
#define CLBVH_STACK_WIDE 0
#endif
// One visit of internal node s->node (see the top of the file). Returns false when the ray is
// done: stack empty, an any-hit found, or a stack overflow (flagged in *status).
CLBVH_INLINE bool traverse_visit(const TraceRay* ray, Traversal* s, __global const float4* nodes,
                                 __global const float* tris, __global const uint* order, bool any,
                                 __global uint* status) {
  STATS_COUNT(s->visits);
  NodeVisit n;
  visit_node(ray, nodes, s->node, s->hit.box_tmax, &n);
  const uint ref0 = n.ref0, count0 = n.count0, ref1 = n.ref1, count1 = n.count1;
  const float entry0 = n.entry0, entry1 = n.entry1;
  const bool hit0 = n.hit0, hit1 = n.hit1;

  if (hit0 && count0 != 0 && intersect_leaf(ray, &s->hit, tris, order, ref0, count0, any)) {
    return false;
  }
  if (hit1 && count1 != 0 && intersect_leaf(ray, &s->hit, tris, order, ref1, count1, any)) {
    return false;
  }

  // Internal children, re-checked against a closest hit the leaves may just have shortened.
  const bool go0 = hit0 && count0 == 0 && entry0 <= s->hit.box_tmax;
  const bool go1 = hit1 && count1 == 0 && entry1 <= s->hit.box_tmax;
  if (go0 && go1) {
    if (s->sp == STACK_SIZE) {
      atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
      return false;
    }
    const bool near0 = entry0 <= entry1;
    s->stack[s->sp++] = near0 ? ref1 : ref0;
    s->node = near0 ? ref0 : ref1;
    return true;
  }
  if (go0 || go1) {
    s->node = go0 ? ref0 : ref1;
    return true;
  }
  if (s->sp == 0) return false;
  s->node = s->stack[--s->sp];
  return true;
}

#if CLBVH_STACK_WIDE
// The 4-wide traversal's stack: per entry the slot's child words (ref, count: count > 0 is a
// leaf) and its entry distance, so that a pop skips what the closest hit has since culled.
typedef struct Stack4 {
  uint ref[STACK_SIZE];
  uint count[STACK_SIZE];
  float entry[STACK_SIZE];
} Stack4;

// One 4-wide visit of internal node s->node: its children's children (or a child itself where
// it is a leaf) are the up to four slots, tested together; the two children's own boxes are
// not tested (they hold their slots). The hit slots are taken nearest first: leaves are
// intersected until the first internal slot, which is visited next; the slots behind it are
// pushed, the farthest first. Without an internal slot, entries are popped (those now beyond
// the closest hit are dropped, popped leaves intersected) until an internal node comes up.
// Returns false when the ray is done.
CLBVH_INLINE bool traverse_visit4(const TraceRay* ray, Traversal* s, Stack4* st,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, bool any, __global uint* status) {
  __global const float4* node = nodes + 4 * (size_t)s->node;
  float4 lo[4], hi[4];
  {
    const float4 lo0 = node[0];
    const float4 hi0 = node[1];
    const float4 lo1 = node[2];
    const float4 hi1 = node[3];
    const uint ref0 = as_uint(lo0.w);
    const uint ref1 = as_uint(lo1.w);
    const bool open0 = as_uint(hi0.w) == 0 && ref0 != CLBVH_INVALID;
    const bool open1 = as_uint(hi1.w) == 0 && ref1 != CLBVH_INVALID;
    // An empty slot: an inverted box that no ray hits, child word INVALID.
    const float4 none_lo = (float4)(INFINITY, INFINITY, INFINITY, as_float(CLBVH_INVALID));
    const float4 none_hi = (float4)(-INFINITY, -INFINITY, -INFINITY, 0.0f);
    __global const float4* n0 = nodes + 4 * (size_t)(open0 ? ref0 : 0u);
    __global const float4* n1 = nodes + 4 * (size_t)(open1 ? ref1 : 0u);
    lo[0] = open0 ? n0[0] : lo0;
    hi[0] = open0 ? n0[1] : hi0;
    lo[1] = open0 ? n0[2] : none_lo;
    hi[1] = open0 ? n0[3] : none_hi;
    lo[2] = open1 ? n1[0] : lo1;
    hi[2] = open1 ? n1[1] : hi1;
    lo[3] = open1 ? n1[2] : none_lo;
    hi[3] = open1 ? n1[3] : none_hi;
#if CLBVH_STATS
    s->visits += 1u + (open0 ? 1u : 0u) + (open1 ? 1u : 0u);  // internal nodes fetched
#endif
  }
  const uint4 ref4 = as_uint4((float4)(lo[0].w, lo[1].w, lo[2].w, lo[3].w));
  const uint4 count4 = as_uint4((float4)(hi[0].w, hi[1].w, hi[2].w, hi[3].w));
  float4 entry4;
  const int4 box = intersect_slots4(ray, lo, hi, ray->box_tmin, s->hit.box_tmax, &entry4);
  const int4 hit4 = box & ((count4 != (uint4)(0u)) | (ref4 != (uint4)(CLBVH_INVALID)));
  const uint ref[4] = {ref4.s0, ref4.s1, ref4.s2, ref4.s3};
  const uint count[4] = {count4.s0, count4.s1, count4.s2, count4.s3};
  const float entry[4] = {entry4.s0, entry4.s1, entry4.s2, entry4.s3};
  const uint bits = (hit4.s0 & 1u) | (hit4.s1 & 2u) | (hit4.s2 & 4u) | (hit4.s3 & 8u);
  if (bits != 0 && (bits & (bits - 1u)) == 0) {
    // One slot hit (the common case): no ordering.
    const uint k = 31u - clz(bits);
    if (count[k] == 0) {
      s->node = ref[k];
      return true;
    }
    if (intersect_leaf(ray, &s->hit, tris, order, ref[k], count[k], any)) return false;
  } else if (bits != 0) {
    // The hit slots by entry distance, nearest first (equal entries keep slot order).
    uint slot[4];
    const uint m = sort_slots4(bits, entry, slot);
    for (uint j = 0; j < m; ++j) {
      const uint k = slot[j];
      if (entry[k] > s->hit.box_tmax) break;  // culled by a hit found in this visit: so is the rest
      if (count[k] != 0) {
        if (intersect_leaf(ray, &s->hit, tris, order, ref[k], count[k], any)) return false;
        continue;
      }
      // The first internal slot: visited next; the slots behind it are pushed, farthest first.
      if (s->sp + (m - 1 - j) > STACK_SIZE) {
        atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
        return false;
      }
      for (uint i = m - 1; i > j; --i) {
        const uint q = slot[i];
        st->ref[s->sp] = ref[q];
        st->count[s->sp] = count[q];
        st->entry[s->sp] = entry[q];
        ++s->sp;
      }
      s->node = ref[k];
      return true;
    }
  }
  while (s->sp > 0) {
    --s->sp;
    if (st->entry[s->sp] > s->hit.box_tmax) continue;
    if (st->count[s->sp] == 0) {
      s->node = st->ref[s->sp];
      return true;
    }
    if (intersect_leaf(ray, &s->hit, tris, order, st->ref[s->sp], st->count[s->sp], any))
      return false;
  }
  return false;
}
#endif  // CLBVH_STACK_WIDE

// Work-item i (< ray_count) runs its ray's loop to the end.
CLBVH_INLINE void traverse_ray(uint i, __global const float8* rays, __global const float4* nodes,
                               __global const float* tris, __global const uint* order, uint root,
                               uint root_count, bool any, __global uint* status, Traversal* s) {
  TraceRay ray;
  if (!traversal_start(rays[i], &ray, s, tris, order, root, root_count, any)) return;
#if CLBVH_STACK_WIDE
  Stack4 st;
  while (traverse_visit4(&ray, s, &st, nodes, tris, order, any, status)) {
  }
#else
  while (traverse_visit(&ray, s, nodes, tris, order, any, status)) {
  }
#endif
}

// traverse_stack_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] launch (TraceLaunch: ray_count, and root and root_count as BuildInfo has them:
//      root_count 0: internal node root; > 0: a leaf root), [1] rays (float8: origin.xyz,
//      tmin, dir.xyz, tmax; clbvh::Ray), [2] nodes (BvhNode as 4 float4 each), [3] tris
//      (TriVerts: 9 floats per sorted position), [4] order (caller triangle index per sorted
//      position).
// Out: [5] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [6] status (atomic_or of
//      CLBVH_STATUS_STACK_OVERFLOW; the host zeroes it), [7] counters (CLBVH_STATS only:
//      uint2 node visits, triangle tests per ray).
__kernel void traverse_stack_closest(TraceLaunch launch, __global const float8* rays,
                                     __global const float4* nodes, __global const float* tris,
                                     __global const uint* order, __global float4* hits,
                                     __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  Traversal s;
  traverse_ray(i, rays, nodes, tris, order, launch.root, launch.root_count, false, status, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_stack_any
// Index space and inputs [0]-[4] as traverse_stack_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [5] occluded (uchar: 1 hit, 0 none), [6] status, [7] counters as above.
__kernel void traverse_stack_any(TraceLaunch launch, __global const float8* rays,
                                 __global const float4* nodes, __global const float* tris,
                                 __global const uint* order, __global uchar* occluded,
                                 __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  Traversal s;
  traverse_ray(i, rays, nodes, tris, order, launch.root, launch.root_count, true, status, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
