// Stackless traversal with backtracking in constant time (Binder & Keller 2016, "Efficient
// Stackless Hierarchy Traversal on GPUs with Backtracking in Constant Time", HPG 2016) of the
// binary BVH (kernels/types.h), closest hit (trace) and any hit (occluded), and the perfect
// hash it backtracks through, built on the device after each build.
//
// ---- Traversal state (Binder & Keller 2016, section 3) ------------------------------------
//   key:     the current internal node's heap number: a leading 1 (the root's key is 1), then
//            one bit per level from the root down, 0 for a left child and 1 for a right child.
//            The bit is the child's actual side, whichever child is entered first.
//   trail:   bit j set iff the sibling of the node j levels above the current one (j = 0: of
//            the current node itself), i.e. the node (key >> j) ^ 1, is postponed.
//   node:    the current node's index (a descent needs no lookup).
//   pending: the deepest postponed node itself (the next backtracking target) while its box
//            test against the current closest hit is known to pass, else CLBVH_INVALID: set
//            when it is postponed, dropped when a leaf shortens the closest hit (its widened
//            bound, box_tmax) or when backtracking enters it.
// 24 bytes beyond the ray and the closest hit (the stack kernel: 8 + 4 * STACK_SIZE, 264 for
// trees below 64 levels).
//
// A visit is the stack kernel's visit (trace/stack.cl), operation for operation: test both
// children's boxes against [tmin, closest hit so far] (widened, box_widen_up in trace/ray.h);
// intersect the triangles of hit leaf children at once, child 0 first; of the hit internal
// children whose entry is still within the closest hit, go to the nearer (child 0 on a tie):
//   key = key << 1 | side, trail = trail << 1, and when the other one is postponed
//   trail |= 1 and pending = the other one.
// With none to enter, backtrack:
//   while trail != 0: up = ctz(trail); trail = (trail >> up) ^ 1; key = (key >> up) ^ 1;
//     the postponed node is `pending` when cached: enter it, with no read and no test (it was
//     accepted against this very box_tmax, and the box test depends on nothing else). Else
//     it is child (key & 1) of the node with key (key >> 1), from the hash; that child slot
//     holds its box and index. Closest hit: the box is tested again against the current
//     closest hit (the node was accepted against an older one): if it is missed, backtrack
//     on; else enter it. Any hit: enter it (the query's closest hit is its tmax until the
//     first hit ends it, so the re-test would pass).
// Most backtracking goes to the node postponed last (the stack kernel's pop of the entry it
// pushed last), and costs no lookup; a lookup, one or two reads plus the child slot, is needed
// only for a node postponed before a later one was, or after a nearer hit.
// The sequence of useful visits is exactly the stack kernel's (the popped node of the stack
// kernel is the postponed node here), so hits are bit-identical: the re-test only skips a
// subtree whose every box the stack kernel would find missed too (boxes nest, and rounding is
// monotonic, so a child box is never hit where its parent's box is missed).
//
// Caching the postponed node itself (not its parent) and re-testing only where a nearer hit
// may cull is what makes this kernel faster than the stack kernel; a look-ahead lookup of the
// next target gained nothing, so there is none (docs/DECISIONS.md).
//
// Depth: a node at internal level L (root 0) has a key of L + 1 bits, so 64-bit keys hold
// trees of up to 64 internal levels; the host runs this kernel only for Stats::depth <= 63
// (lib/stackless.hpp) and falls back to trace/stack.cl above that.
//
// Lockstep: a lockstep formulation of this kernel (the group steps together, one visit per
// step, three barriers and a local vote per step) was slower on PoCL (docs/DECISIONS.md). So
// one formulation, as trace/stack.cl has.
//
// Tie rule and miss record: trace/hit.h (RayHit; smallest t, then smallest caller triangle index;
// t = +inf, u = v = 0, prim = 0xFFFFFFFF).

#include "bk_hash.h"
#include "stackless.h"

// The key -> node hash as the traversal kernels get it.
typedef struct BkHash {
  __global const uint2* heads;
  __global const uint* table;
  uint buckets;
  uint bucket_seed;
} BkHash;
// Backtracking in constant time per postponed node: climbs to the deepest postponed node and
// enters it, or goes on with the next one when it is missed now. Returns false when nothing is
// postponed any more. The deepest one is `pending` when cached (its box test against the
// current closest hit is known to pass: nothing to read or test); else its parent comes from
// the hash and its child slot gives its index, after a re-test of its box against the current
// closest hit (closest hit only: an any-hit query's closest hit is still its tmax, against
// which the node was accepted, so the re-test would pass).
inline bool bk_backtrack(const TraceRay* ray, BkTraversal* s, __global const float4* nodes,
                         const BkHash* hash, bool any) {
  while (s->trail != 0) {
    const uint up = (uint)clbvh_ctz64(s->trail);
    s->trail = (s->trail >> up) ^ 1ul;
    s->key = (s->key >> up) ^ 1ul;
    if (s->pending != CLBVH_INVALID) {
      s->node = s->pending;
      s->pending = CLBVH_INVALID;
      return true;
    }
    const uint parent =
        bk_lookup(hash->heads, hash->table, hash->buckets, hash->bucket_seed, s->key >> 1);
    // The postponed node's child slot in its parent: (lo.xyz, ref), (hi.xyz, count = 0).
    __global const float4* slot = nodes + 4 * (size_t)parent + 2 * (size_t)(s->key & 1ul);
    const float4 lo = slot[0];
    float entry;
    if (any || intersect_box(ray, lo.xyz, slot[1].xyz, ray->box_tmin, s->hit.box_tmax, &entry)) {
      s->node = as_uint(lo.w);
      return true;
    }
  }
  return false;
}

// One visit of internal node s->node (see the top of the file). Returns false when the ray is
// done: nothing postponed is left, or an any-hit was found. Forced inline, and so is bk_start:
// the kernel's speed needs both (docs/DECISIONS.md).
CLBVH_INLINE bool bk_visit(const TraceRay* ray, BkTraversal* s, __global const float4* nodes,
                           __global const float* tris, __global const uint* order, bool any,
                           const BkHash* hash) {
  STATS_COUNT(s->visits);
  NodeVisit n;
  visit_node(ray, nodes, s->node, s->hit.box_tmax, &n);
  const uint ref0 = n.ref0, count0 = n.count0, ref1 = n.ref1, count1 = n.count1;
  const float entry0 = n.entry0, entry1 = n.entry1;
  const bool hit0 = n.hit0, hit1 = n.hit1;

  const bool leaf0 = hit0 && count0 != 0;
  const bool leaf1 = hit1 && count1 != 0;
  if (leaf0 || leaf1) {
    const float box_tmax = s->hit.box_tmax;
    if (leaf0 && bk_intersect_leaf(ray, s, tris, order, ref0, count0, any)) return false;
    if (leaf1 && bk_intersect_leaf(ray, s, tris, order, ref1, count1, any)) return false;
    // A nearer closest hit: the cached postponed node may be missed now, so it is dropped and
    // backtracking re-tests it.
    if (s->hit.box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  }

  // Internal children, re-checked against a closest hit the leaves may just have shortened.
  const bool go0 = hit0 && count0 == 0 && entry0 <= s->hit.box_tmax;
  const bool go1 = hit1 && count1 == 0 && entry1 <= s->hit.box_tmax;
  if (go0 || go1) {
    // Both: the nearer first (child 0 on a tie), the other postponed and cached.
    const bool first1 = go0 && go1 ? entry1 < entry0 : go1;
    s->key = (s->key << 1) | (first1 ? 1ul : 0ul);
    s->trail = (s->trail << 1) | (go0 && go1 ? 1ul : 0ul);
    if (go0 && go1) s->pending = first1 ? ref0 : ref1;
    s->node = first1 ? ref1 : ref0;
    return true;
  }
  return bk_backtrack(ray, s, nodes, hash, any);
}
inline void bk_traverse_ray(float8 r, __global const float4* nodes, __global const float* tris,
                            __global const uint* order, uint root, uint root_count, bool any,
                            const BkHash* hash, BkTraversal* s) {
  TraceRay ray;
  if (!bk_start(r, &ray, s, tris, order, root, root_count, any)) return;
  while (bk_visit(&ray, s, nodes, tris, order, any, hash)) {
  }
}

// traverse_bk_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] launch (TraceLaunch: ray_count, and root and root_count as BuildInfo has them),
//      [1] rays (float8: origin.xyz, tmin, dir.xyz, tmax; clbvh::Ray), [2] nodes (BvhNode as
//      4 float4 each), [3] tris (TriVerts: 9 floats per sorted position), [4] order (caller
//      triangle index per sorted position), [5] heads, [6] table, [7] buckets,
//      [8] bucket_seed: the key -> node hash (traverse_bk_tables; unused when the root is a
//      leaf).
// Out: [9] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [10] counters (CLBVH_STATS
//      only: uint2 node visits, triangle tests per ray).
__kernel void traverse_bk_closest(TraceLaunch launch, __global const float8* rays,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, __global const uint2* heads,
                                  __global const uint* table, uint buckets, uint bucket_seed,
                                  __global float4* hits STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, launch.root, launch.root_count, false, &hash, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_bk_any
// Index space and inputs [0]-[8] as traverse_bk_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [9] occluded (uchar: 1 hit, 0 none), [10] counters as above.
__kernel void traverse_bk_any(TraceLaunch launch, __global const float8* rays,
                              __global const float4* nodes, __global const float* tris,
                              __global const uint* order, __global const uint2* heads,
                              __global const uint* table, uint buckets, uint bucket_seed,
                              __global uchar* occluded STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= launch.ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, launch.root, launch.root_count, true, &hash, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
