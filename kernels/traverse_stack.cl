// Stack-based traversal of the binary BVH (kernels/types.h: BvhNode holds both children's
// boxes, so one 64-byte fetch tests two boxes): closest hit (trace) and any hit (occluded).
//
// Per ray, kernels/common.h gives the robust slab test (Ize 2013, "Robust BVH Ray Traversal",
// JCGT 2(2)) and the watertight triangle test (Woop, Benthin, Wald 2013, "Watertight
// Ray/Triangle Intersection", JCGT 2(1)), the latter bit-identical to lib/oracle.cpp.
//
// The order of a visit: test both children's boxes against [tmin, closest hit so far] (widened
// by a few ulps, see box_widen_up in common.h); intersect the triangles of hit leaf children at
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
// keeps the box tests in vector registers and has fewer unpredictable branches per level: on the
// shared scenes 1.1-1.4x the binary visit's speed for camera rays and 1.5-3.3x for shadow and
// diffuse rays (same-process A/B; benchmarks/README.md).
//
// One work-item per ray runs its own loop to the end. A lockstep formulation (the group steps
// together, one visit per step, a barrier and a local-memory vote per step; research/pocl.md
// section 5 measured 1.7-3x for a traversal stand-in on PoCL) was tried and measured against
// this one on PoCL 3.1 (2-core EPYC VM, 1M camera rays, ~100k triangles, local size 64,
// medians of 9 interleaved runs, two sessions): closed room with spheres +3-4% closest hit,
// -6-10% any hit; random soup -13-15% closest, -6-17% any. A separate node-fetch phase per
// step, a branch-free stack update and local sizes 8 to 256 did not make it win either: the
// visit is too branchy for PoCL's work-item loops to overlap several rays' node fetches. On
// GPUs a group's work-items already run in lockstep. So there is one formulation.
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
// Tie rule of the closest hit and miss record: common.h (RayHit), as ref::trace_brute.

#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif
#ifndef CLBVH_STACK_WIDE
#define CLBVH_STACK_WIDE 0
#endif

// The traversal state of one ray.
typedef struct Traversal {
  RayHit hit;  // the closest hit so far (common.h)
  uint node;   // the internal node to visit next
  uint sp;     // entries on the stack
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
#endif
  uint stack[STACK_SIZE];  // internal nodes still to visit, the top at sp - 1
} Traversal;

inline void traversal_init(Traversal* s, float tmax) {
  ray_hit_init(&s->hit, tmax);
  s->node = CLBVH_INVALID;
  s->sp = 0;
#if CLBVH_STATS
  s->visits = 0;
#endif
}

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
// The robust slab test (intersect_box in common.h) of four boxes at once, one box per lane
// (lo_a / hi_a: the boxes' lower / upper coordinate on axis a): the same operations per lane
// in the same order, so each lane's hit and entry equal intersect_box's for its box.
CLBVH_INLINE int4 intersect_box4(const TraceRay* ray, float4 lox, float4 loy, float4 loz,
                                 float4 hix, float4 hiy, float4 hiz, float tmin, float tmax,
                                 float4* entry) {
  float4 tnear = (float4)(tmin);
  float4 tfar = (float4)(tmax);
#define CLBVH_SLAB4(lo, hi, a)                                                                    \
  {                                                                                               \
    float4 tn, tf;                                                                                \
    slab_distances4(lo, hi, (float4)(ray->org.a), (float4)(ray->inv.a), (float4)(ray->inv_far.a), \
                    (float4)(ray->inv_back.a), (int4)(ray->neg.a), &tn, &tf);                     \
    tnear = select(tnear, tn, tn > tnear);                                                        \
    tfar = select(tfar, tf, tf < tfar);                                                           \
  }
  CLBVH_SLAB4(lox, hix, x)
  CLBVH_SLAB4(loy, hiy, y)
  CLBVH_SLAB4(loz, hiz, z)
#undef CLBVH_SLAB4
  *entry = tnear;
  return tnear <= tfar;
}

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
  const int4 box = intersect_box4(
      ray, (float4)(lo[0].x, lo[1].x, lo[2].x, lo[3].x),
      (float4)(lo[0].y, lo[1].y, lo[2].y, lo[3].y), (float4)(lo[0].z, lo[1].z, lo[2].z, lo[3].z),
      (float4)(hi[0].x, hi[1].x, hi[2].x, hi[3].x), (float4)(hi[0].y, hi[1].y, hi[2].y, hi[3].y),
      (float4)(hi[0].z, hi[1].z, hi[2].z, hi[3].z), ray->box_tmin, s->hit.box_tmax, &entry4);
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
    uint m = 0;
    for (uint k = 0; k < 4; ++k) {
      if ((bits & (1u << k)) == 0) continue;
      uint j = m++;
      while (j > 0 && entry[slot[j - 1]] > entry[k]) {
        slot[j] = slot[j - 1];
        --j;
      }
      slot[j] = k;
    }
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

// Sets up ray i: loads it, tests a leaf root at once. Returns true when internal nodes remain
// to visit (s->node is the root).
CLBVH_INLINE bool traversal_start(float8 r, TraceRay* ray, Traversal* s, __global const float* tris,
                                  __global const uint* order, uint root, uint root_count,
                                  bool any) {
  traversal_init(s, r.s7);
  if (!ray_is_valid(r.s012, r.s3, r.s456, r.s7) || root == CLBVH_INVALID) return false;
  make_trace_ray(r, ray);
  if (root_count > 0) {
    intersect_leaf(ray, &s->hit, tris, order, root, root_count, any);
    return false;
  }
  s->node = root;
  return true;
}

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
// In:  [0] rays (float8: origin.xyz, tmin, dir.xyz, tmax; clbvh::Ray), [1] ray_count,
//      [2] nodes (BvhNode as 4 float4 each), [3] tris (TriVerts: 9 floats per sorted
//      position), [4] order (caller triangle index per sorted position), [5] root and
//      [6] root_count (BuildInfo: root_count 0: internal node root; > 0: a leaf root).
// Out: [7] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [8] status (atomic_or of
//      CLBVH_STATUS_STACK_OVERFLOW; the host zeroes it), [9] counters (CLBVH_STATS only:
//      uint2 node visits, triangle tests per ray).
__kernel void traverse_stack_closest(__global const float8* rays, uint ray_count,
                                     __global const float4* nodes, __global const float* tris,
                                     __global const uint* order, uint root, uint root_count,
                                     __global float4* hits, __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  Traversal s;
  traverse_ray(i, rays, nodes, tris, order, root, root_count, false, status, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_stack_any
// Index space and inputs [0]-[6] as traverse_stack_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [7] occluded (uchar: 1 hit, 0 none), [8] status, [9] counters as above.
__kernel void traverse_stack_any(__global const float8* rays, uint ray_count,
                                 __global const float4* nodes, __global const float* tris,
                                 __global const uint* order, uint root, uint root_count,
                                 __global uchar* occluded, __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  Traversal s;
  traverse_ray(i, rays, nodes, tris, order, root, root_count, true, status, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}

// ---- Ostensibly-implicit trees (kernels/oibvh.cl; the index map in types.h) -----------------
//
// The same visit over an implicit tree: the stack holds implicit indices, a node's children
// are 2i + 1 and 2i + 2 (their boxes adjacent in memory at oibvh_mem(2i + 1)), and both are
// leaves on the tree's last level. A missing right child (the right edge of the tree) is a
// child that is never hit (oibvh_test_children), as a CLBVH_INVALID reference is above.

// One visit of internal node s->node (implicit index). Returns false when the ray is done.
CLBVH_INLINE bool traverse_implicit_visit(const TraceRay* ray, Traversal* s, const OibvhTree* tree,
                                          __global const float* tris, __global const uint* order,
                                          bool any, __global uint* status) {
  bool hit0, hit1, leaves;
  float entry0, entry1;
  const uint c0 = oibvh_test_children(ray, tree, s->node, s->hit.box_tmax, &hit0, &hit1, &entry0,
                                      &entry1, &leaves);
  const OibvhShape shape = tree->shape;
  STATS_COUNT(s->visits);
  if (leaves) {
    if (hit0 && intersect_leaf(ray, &s->hit, tris, order, oibvh_leaf_first(shape, c0),
                               oibvh_leaf_count(shape, c0), any)) {
      return false;
    }
    if (hit1 && intersect_leaf(ray, &s->hit, tris, order, oibvh_leaf_first(shape, c0 + 1u),
                               oibvh_leaf_count(shape, c0 + 1u), any)) {
      return false;
    }
  } else {
    const bool go0 = hit0 && entry0 <= s->hit.box_tmax;
    const bool go1 = hit1 && entry1 <= s->hit.box_tmax;
    if (go0 && go1) {
      if (s->sp == STACK_SIZE) {
        atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
        return false;
      }
      const bool near0 = entry0 <= entry1;
      s->stack[s->sp++] = near0 ? c0 + 1u : c0;
      s->node = near0 ? c0 : c0 + 1u;
      return true;
    }
    if (go0 || go1) {
      s->node = go0 ? c0 : c0 + 1u;
      return true;
    }
  }
  if (s->sp == 0) return false;
  s->node = s->stack[--s->sp];
  return true;
}

inline void traverse_implicit_ray(uint i, __global const float8* rays, const OibvhTree* tree,
                                  __global const float* tris, __global const uint* order, bool any,
                                  __global uint* status, Traversal* s) {
  TraceRay ray;
  // The root is implicit index 0; a tree of one leaf holds all n primitives in it.
  const uint root_count = tree->shape.leaf_level == 0u ? tree->shape.n : 0u;
  if (!traversal_start(rays[i], &ray, s, tris, order, 0u, root_count, any)) return;
  while (traverse_implicit_visit(&ray, s, tree, tris, order, any, status)) {
  }
}

// traverse_stack_implicit_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays, [1] ray_count (as traverse_stack_closest), [2] boxes (the implicit tree's,
//      memory order: 6 floats per real node, or 6 bytes with CLBVH_OIBVH_QUANTIZED), [3] tris,
//      [4] order (as traverse_stack_closest), [5] shape (OibvhShape, n >= 1), [6] frames (the
//      frame records; quantised only, else unused), [7] at (OibvhFrames of the shape).
// Out: [8] hits, [9] status, [10] counters (CLBVH_STATS only), as traverse_stack_closest.
__kernel void traverse_stack_implicit_closest(__global const float8* rays, uint ray_count,
                                              __global const float* boxes,
                                              __global const float* tris,
                                              __global const uint* order, OibvhShape shape,
                                              __global const uint4* frames, OibvhFrames at,
                                              __global float4* hits,
                                              __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  Traversal s;
  traverse_implicit_ray(i, rays, &tree, tris, order, false, status, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_stack_implicit_any
// Index space and inputs [0]-[7] as traverse_stack_implicit_closest; the search stops at the
// first hit within [tmin, tmax].
// Out: [8] occluded (uchar: 1 hit, 0 none), [9] status, [10] counters as above.
__kernel void traverse_stack_implicit_any(__global const float8* rays, uint ray_count,
                                          __global const float* boxes, __global const float* tris,
                                          __global const uint* order, OibvhShape shape,
                                          __global const uint4* frames, OibvhFrames at,
                                          __global uchar* occluded,
                                          __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  Traversal s;
  traverse_implicit_ray(i, rays, &tree, tris, order, true, status, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}

#if CLBVH_PACKET
// ---- Ray packets (CPU devices) ----------------------------------------------------------------
//
// One work-item traces PACKET consecutive rays together, one ray per vector lane: a node is
// visited when any live lane hits one of its children, and each box and triangle test runs on
// all lanes at once with the operations of intersect_box and intersect_triangle lane by lane.
// A lane's answer is therefore the one its own traversal gives, bit for bit: the closest hit is
// fixed by the tie rule whatever the order of the visits, and a lane tests a superset of the
// triangles it would have tested alone. PoCL runs a group's work-items one after another as
// scalar code; here the vector lanes do the work that other work-items would have done.
// Coherent rays (camera rays, in row order) share most of their visits.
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
__kernel void traverse_packet_closest(__global const float8* rays, uint ray_count,
                                      __global const float4* nodes, __global const float* tris,
                                      __global const uint* order, uint root, uint root_count,
                                      __global float4* hits, __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  packet_trace(first, rays, ray_count, nodes, tris, order, root, root_count, false, status, &p, &s);
  float t[PACKET], u[PACKET], v[PACKET];
  uint prim[PACKET];
  vstore8(s.t, 0, t);
  vstore8(s.u, 0, u);
  vstore8(s.v, 0, v);
  vstore8(s.prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < ray_count; ++j) {
    hits[first + j] = prim[j] == CLBVH_INVALID
                          ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                          : (float4)(t[j], u[j], v[j], as_float(prim[j]));
  }
}

__kernel void traverse_packet_any(__global const float8* rays, uint ray_count,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, uint root, uint root_count,
                                  __global uchar* occluded, __global uint* status) {
  const ulong wide_first = (ulong)get_global_id(0) * PACKET;
  if (wide_first >= ray_count) return;
  const uint first = (uint)wide_first;
  PacketRays p;
  PacketState s;
  packet_trace(first, rays, ray_count, nodes, tris, order, root, root_count, true, status, &p, &s);
  uint prim[PACKET];
  vstore8(s.prim, 0, prim);
  for (uint j = 0; j < PACKET && first + j < ray_count; ++j) {
    occluded[first + j] = prim[j] != CLBVH_INVALID ? 1 : 0;
  }
}
#endif  // CLBVH_PACKET
