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
// trees below 64 levels); the 4-wide visit below: 36 + 12 * CLBVH_BK_CACHE, 84 by default
// (the 4-wide stack kernel: 8 + 12 * STACK_SIZE).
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
// may cull is what made the binary visit faster than the stack kernel's binary visit; a
// look-ahead lookup of the next target gained nothing, so there is none (docs/DECISIONS.md).
//
// ---- The 4-wide visit (CLBVH_STACKLESS_WIDE; TraceOptions::stack_width 4) ----------------
// The stack kernel's 4-wide visit (trace/stack.cl, traverse_visit4) over this state: the
// node's internal children are opened and the up to four slots below them (grandchildren, or
// a child itself where it is a leaf) tested in one vector step. Slot k = 2 i + j is child j of
// child i, so entering an internal slot descends two levels at once: key = key << 2 | k,
// trail = trail << 2 | (other child postponed ? 2 : 0) | (sibling slot postponed ? 1 : 0).
// As in the stack kernel, the hit slots are taken nearest first: leaves are intersected up to
// the first internal slot, which is entered. Of the slots behind it (still within the closest
// hit), the sibling slot is postponed where it is internal, and the other child's slots
// postpone the other child, with a mask of those slots: revisiting it fetches it again and
// takes only them (the rest were missed, and stay missed as the closest hit only shrinks, or
// were intersected). A leaf sibling or a leaf child behind is intersected in the visit: a leaf
// cannot be postponed, since backtracking reaches only nodes whose parent has two internal
// children (the hashed ones). The postponed nodes go into a cache of CLBVH_BK_CACHE entries
// (the deepest postponed ones, with mask and entry distance): a backtrack that finds its node
// there needs no read, and culls it by comparing the entry distance with the closest hit (the
// box test's answer, whose entry it is; for the other child, its nearest postponed slot's).
// Past the cache, the hash and the re-test as above, and the node takes all its children (a
// leaf tested again gives the same hit). Hits bit-identical as above: only the order of useful
// visits changes, and the tie rule does not depend on it.
//
// Depth: a node at internal level L (root 0) has a key of L + 1 bits, so 64-bit keys hold
// trees of up to 64 internal levels; the host runs this kernel only for Stats::depth <= 63
// (lib/stackless.hpp) and falls back to trace/stack.cl above that.
//
// Lockstep: a lockstep formulation of this kernel (the group steps together, one visit per
// step, three barriers and a local vote per step) was slower on PoCL (docs/DECISIONS.md). So
// one formulation per visit width, as trace/stack.cl has.
//
// Build-time defines (set by the host, part of the program cache key):
//   CLBVH_STACKLESS_WIDE  1: the 4-wide visit (default 0: the binary visit).
//   CLBVH_BK_CACHE        entries of the 4-wide visit's postponed-node cache (default 4).
//   CLBVH_STATS           1: the statistics variant (see trace/hit.h).
//
// Tie rule and miss record: trace/hit.h (RayHit; smallest t, then smallest caller triangle index;
// t = +inf, u = v = 0, prim = 0xFFFFFFFF).

#include "bk_hash.h"
#include "stackless.h"

#ifndef CLBVH_STACKLESS_WIDE
#define CLBVH_STACKLESS_WIDE 0
#endif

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
#if CLBVH_STACKLESS_WIDE
#include "box4.h"

// Entries of the postponed-node cache, a power of two (tests set smaller ones, so that more
// backtracking goes through the hash).
#ifndef CLBVH_BK_CACHE
#define CLBVH_BK_CACHE 4
#endif
#define BK_CACHE CLBVH_BK_CACHE

// The 4-wide visit's traversal state (see the top of the file).
typedef struct BkWide {
  BkTraversal b;  // hit, node, key, trail (b.pending unused)
  uint mask;      // the children of b.node to take (bits 0, 1)
  uint top;       // the cache's newest entry (a ring)
  uint cached;    // entries in the cache
} BkWide;

// The postponed-node cache, apart from BkWide so that the compiler can keep BkWide's fields in
// registers (a private array indexed at run time lives in memory, and with it the struct that
// holds it).
typedef struct BkCache {
  uint node[BK_CACHE];    // the postponed nodes, the deepest at BkWide::top
  uint mask[BK_CACHE];    // their masks (as BkWide::mask)
  float entry[BK_CACHE];  // their entry distances when postponed
} BkCache;

// Postpones a node into the cache; a full cache forgets its oldest entry, which backtracking
// then finds through the hash.
inline void bk_push(BkWide* s, BkCache* c, uint node, uint mask, float entry) {
  s->top = (s->top + 1u) & (BK_CACHE - 1u);
  c->node[s->top] = node;
  c->mask[s->top] = mask;
  c->entry[s->top] = entry;
  s->cached = min(s->cached + 1u, (uint)BK_CACHE);
}

// bk_backtrack for the 4-wide visit: the deepest postponed node is the cache's top while the
// cache holds any, culled (without a read) where its entry distance is beyond the closest hit;
// else it comes from the hash and its parent's child slot, re-tested as in bk_backtrack, and
// takes all its children. Forced inline (one call site; docs/DECISIONS.md).
CLBVH_INLINE bool bk_backtrack4(const TraceRay* ray, BkWide* s, BkCache* c,
                                __global const float4* nodes, const BkHash* hash, bool any) {
  while (s->b.trail != 0) {
    const uint up = (uint)clbvh_ctz64(s->b.trail);
    s->b.trail = (s->b.trail >> up) ^ 1ul;
    s->b.key = (s->b.key >> up) ^ 1ul;
    if (s->cached != 0) {
      const uint t = s->top;
      s->top = (t - 1u) & (BK_CACHE - 1u);
      --s->cached;
      if (!any && c->entry[t] > s->b.hit.box_tmax) continue;
      s->b.node = c->node[t];
      s->mask = c->mask[t];
      return true;
    }
    const uint parent =
        bk_lookup(hash->heads, hash->table, hash->buckets, hash->bucket_seed, s->b.key >> 1);
    __global const float4* slot = nodes + 4 * (size_t)parent + 2 * (size_t)(s->b.key & 1ul);
    const float4 lo = slot[0];
    float entry;
    if (any || intersect_box(ray, lo.xyz, slot[1].xyz, ray->box_tmin, s->b.hit.box_tmax, &entry)) {
      s->b.node = as_uint(lo.w);
      s->mask = 3u;
      return true;
    }
  }
  return false;
}

// What a 4-wide visit leaves to do.
#define BK_DONE 0       // the ray is done (an any-hit found)
#define BK_DESCEND 1    // visit s->b.node next
#define BK_BACKTRACK 2  // nothing entered: backtrack

// One 4-wide visit of s->b.node (see the top of the file).
CLBVH_INLINE uint bk_visit4(const TraceRay* ray, BkWide* s, BkCache* c,
                            __global const float4* nodes, __global const float* tris,
                            __global const uint* order, bool any) {
  __global const float4* node = nodes + 4 * (size_t)s->b.node;
  float4 lo[4], hi[4];
  uint child0, child1;
  bool open0, open1;  // the children opened (internal and taken)
  {
    const float4 lo0 = node[0];
    const float4 hi0 = node[1];
    const float4 lo1 = node[2];
    const float4 hi1 = node[3];
    child0 = as_uint(lo0.w);
    child1 = as_uint(lo1.w);
    const uint count0 = as_uint(hi0.w);
    const uint count1 = as_uint(hi1.w);
    const uint mask = s->mask;
    const bool take0 = (mask & 1u) != 0;
    const bool take1 = (mask & 2u) != 0;
    open0 = take0 && count0 == 0 && child0 != CLBVH_INVALID;
    open1 = take1 && count1 == 0 && child1 != CLBVH_INVALID;
    const float4 none_lo = (float4)(INFINITY, INFINITY, INFINITY, as_float(CLBVH_INVALID));
    const float4 none_hi = (float4)(-INFINITY, -INFINITY, -INFINITY, 0.0f);
    __global const float4* n0 = nodes + 4 * (size_t)(open0 ? child0 : 0u);
    __global const float4* n1 = nodes + 4 * (size_t)(open1 ? child1 : 0u);
    lo[0] = open0 ? n0[0] : take0 ? lo0 : none_lo;
    hi[0] = open0 ? n0[1] : take0 ? hi0 : none_hi;
    lo[1] = open0 ? n0[2] : none_lo;
    hi[1] = open0 ? n0[3] : none_hi;
    lo[2] = open1 ? n1[0] : take1 ? lo1 : none_lo;
    hi[2] = open1 ? n1[1] : take1 ? hi1 : none_hi;
    lo[3] = open1 ? n1[2] : none_lo;
    hi[3] = open1 ? n1[3] : none_hi;
#if CLBVH_STATS
    s->b.visits += 1u + (open0 ? 1u : 0u) + (open1 ? 1u : 0u);
#endif
  }
  const uint4 ref4 = as_uint4((float4)(lo[0].w, lo[1].w, lo[2].w, lo[3].w));
  const uint4 count4 = as_uint4((float4)(hi[0].w, hi[1].w, hi[2].w, hi[3].w));
  float4 entry4;
  const int4 box = intersect_slots4(ray, lo, hi, ray->box_tmin, s->b.hit.box_tmax, &entry4);
  const int4 leaf4 = count4 != (uint4)(0u);
  const int4 hit4 = box & (leaf4 | (ref4 != (uint4)(CLBVH_INVALID)));
  const uint ref[4] = {ref4.s0, ref4.s1, ref4.s2, ref4.s3};
  const uint count[4] = {count4.s0, count4.s1, count4.s2, count4.s3};
  const float entry[4] = {entry4.s0, entry4.s1, entry4.s2, entry4.s3};
  const uint bits = (hit4.s0 & 1u) | (hit4.s1 & 2u) | (hit4.s2 & 4u) | (hit4.s3 & 8u);
  uint inner = bits & ~((leaf4.s0 & 1u) | (leaf4.s1 & 2u) | (leaf4.s2 & 4u) | (leaf4.s3 & 8u));
  if (bits != 0 && (bits & (bits - 1u)) == 0) {
    // One slot hit (the common case).
    const uint k = 31u - clz(bits);
    if (inner != 0) {
      s->b.key = (s->b.key << 2) | (ulong)k;
      s->b.trail <<= 2;
      s->b.node = ref[k];
      s->mask = 3u;
      return BK_DESCEND;
    }
    if (bk_intersect_leaf(ray, &s->b, tris, order, ref[k], count[k], any)) return BK_DONE;
    return BK_BACKTRACK;
  }
  // The hit slots by entry distance, nearest first (equal entries keep slot order).
  uint slot[4];
  const uint m = sort_slots4(bits, entry, slot);
  // Leaves are intersected up to the first internal slot, which is entered.
  uint j = 0;
  for (; j < m; ++j) {
    const uint q = slot[j];
    if (entry[q] > s->b.hit.box_tmax) return BK_BACKTRACK;  // culled, and so is the rest
    if (count[q] == 0) break;
    if (bk_intersect_leaf(ray, &s->b, tris, order, ref[q], count[q], any)) return BK_DONE;
  }
  if (j == m) return BK_BACKTRACK;
  const uint k = slot[j];
  // The slots behind it: its sibling slot is postponed where internal, the other child's slots
  // postpone the other child (those slots its mask), a leaf sibling or leaf child is
  // intersected (a leaf cannot be postponed: no hash key leads to it).
  bool postpone_sibling = false;
  uint other = 0;
  float other_entry = INFINITY;
  for (++j; j < m; ++j) {
    const uint q = slot[j];
    if (entry[q] > s->b.hit.box_tmax) break;
    if ((q >> 1) != (k >> 1) && (k < 2 ? open1 : open0)) {
      if (other == 0) other_entry = entry[q];
      other |= 1u << (q & 1u);
    } else if (count[q] == 0) {
      postpone_sibling = true;
    } else if (bk_intersect_leaf(ray, &s->b, tris, order, ref[q], count[q], any)) {
      return BK_DONE;
    }
  }
  const uint sibling = k ^ 1u;
  if (other != 0) bk_push(s, c, k < 2 ? child1 : child0, other, other_entry);
  if (postpone_sibling) bk_push(s, c, ref[sibling], 3u, entry[sibling]);
  s->b.key = (s->b.key << 2) | (ulong)k;
  s->b.trail = (s->b.trail << 2) | (other != 0 ? 2ul : 0ul) | (postpone_sibling ? 1ul : 0ul);
  s->b.node = ref[k];
  s->mask = 3u;
  return BK_DESCEND;
}
#endif  // CLBVH_STACKLESS_WIDE

inline void bk_traverse_ray(float8 r, __global const float4* nodes, __global const float* tris,
                            __global const uint* order, uint root, uint root_count, bool any,
                            const BkHash* hash, BkTraversal* s) {
  TraceRay ray;
#if CLBVH_STACKLESS_WIDE
  BkWide w;
  BkCache cache;
  w.mask = 3u;
  w.top = 0;
  w.cached = 0;
  const bool go = bk_start(r, &ray, &w.b, tris, order, root, root_count, any);
  if (go) {
    for (;;) {
      const uint step = bk_visit4(&ray, &w, &cache, nodes, tris, order, any);
      if (step == BK_DONE ||
          (step == BK_BACKTRACK && !bk_backtrack4(&ray, &w, &cache, nodes, hash, any)))
        break;
    }
  }
  *s = w.b;
#else
  if (!bk_start(r, &ray, s, tris, order, root, root_count, any)) return;
  while (bk_visit(&ray, s, nodes, tris, order, any, hash)) {
  }
#endif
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
