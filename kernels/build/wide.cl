// The wide BVH (BuildOptions::width 4 and 8; the format: kernels/types.h, "Wide BVHs"): the
// binary tree of Apetrei or HLBVH collapsed top-down, one launch pair per wide level
// (wide_collapse_open, then wide_collapse_link after the host's scan of the internal-child
// counts), and its refit bottom-up, one launch per level (wide_refit). No atomics: the layout
// follows from the prefix sums, so every run and every work-group size writes the same bytes.
// Each wide node is a binary node whose descendants are opened greedily, the largest surface
// area first (Wald, Benthin & Boulos 2008, "Getting Rid of Packets").

#include "shared.h"

// Boxes use min/max, not fmin/fmax: the vertices are finite (validate) and the empty box is
// (+inf, -inf), so the NaN handling of fmin/fmax would only cost time.

// The child slots of a wide node on their way to memory, one array per field.
typedef struct WideSlots {
  float3 lo[CLBVH_WIDE_MAX];
  float3 hi[CLBVH_WIDE_MAX];
  float area[CLBVH_WIDE_MAX];  // box_area, the greedy opening's key
  uint ref[CLBVH_WIDE_MAX];    // as BvhChild::ref
  uint count[CLBVH_WIDE_MAX];  // as BvhChild::count: 0 internal (ref: the binary node), > 0 leaf
} WideSlots;

// The box of the leaf of sorted positions [first, first + count) from its triangles, as the
// binary builders compute a leaf's box, and the leaf's triangles rewritten lane-wise into
// leaf_tris: component k of triangle j at 9 first + k count + j (kernels/types.h).
CLBVH_INLINE void wide_leaf(__global const TriVerts* tris, uint first, uint count,
                            __global float* leaf_tris, float3* lo, float3* hi) {
  float3 l = (float3)(INFINITY);
  float3 h = (float3)(-INFINITY);
  __global float* out = leaf_tris + 9 * (ulong)first;
  for (uint j = 0; j < count; ++j) {
    __global const float* v = tris[first + j].v;
    const float3 a = vload3(0, v);
    const float3 b = vload3(1, v);
    const float3 c = vload3(2, v);
    l = min(l, min(min(a, b), c));
    h = max(h, max(max(a, b), c));
    for (uint k = 0; k < 9; ++k) out[k * count + j] = v[k];
  }
  *lo = l;
  *hi = h;
}

// Writes slot s of wide node `w` (width W): its box lane-wise and its child word.
CLBVH_INLINE void wide_store(__global uint* nodes, ulong w, uint width, uint s, float3 lo,
                             float3 hi, uint word) {
  __global uint* node = nodes + w * 7 * width;
  __global float* box = (__global float*)node;
  box[0 * width + s] = lo.x;
  box[1 * width + s] = lo.y;
  box[2 * width + s] = lo.z;
  box[3 * width + s] = hi.x;
  box[4 * width + s] = hi.y;
  box[5 * width + s] = hi.z;
  node[6 * width + s] = word;
}

// Slot s's box of wide node `w`.
CLBVH_INLINE void wide_load_box(__global const uint* nodes, ulong w, uint width, uint s, float3* lo,
                                float3* hi) {
  __global const float* box = (__global const float*)(nodes + w * 7 * width);
  *lo = (float3)(box[0 * width + s], box[1 * width + s], box[2 * width + s]);
  *hi = (float3)(box[3 * width + s], box[4 * width + s], box[5 * width + s]);
}

// A node's SAH terms (cT = cI = 1, not yet divided by the root area): the area of its own box
// (the union of its slots, `lo` and `hi`) and area x primitives of each leaf slot, in slot
// order, so that the sum is the same whatever the launch; node 0 also reports the root's area
// and box in root[0 .. 6].
CLBVH_INLINE void wide_cost(ulong w, float3 lo, float3 hi, float leaf_terms, float scale,
                            __global float* costs, __global float* root) {
  const float area = box_area(lo, hi, scale);
  costs[w] = area + leaf_terms;
  if (w == 0) {
    root[0] = area;
    vstore3(lo, 0, root + 1);
    vstore3(hi, 0, root + 4);
  }
}

// Puts the children of binary node b into slots: the first at slot `at`, the second (where
// there is one) appended at slot `used`; returns the slots used after. A missing child
// (BvhChild count 0, ref CLBVH_INVALID: the builders leave none below the root) takes no slot;
// a node with neither child (never built) leaves slot `at` empty (ref CLBVH_INVALID, count 0,
// never opened again).
CLBVH_INLINE uint wide_children(__global const BvhNode* bin, uint b, float scale, WideSlots* slots,
                                uint at, uint used) {
  if (at < used) {
    slots->ref[at] = CLBVH_INVALID;
    slots->count[at] = 0;
    slots->area[at] = -INFINITY;
  }
  for (uint side = 0; side < 2; ++side) {
    __global const BvhChild* c = &bin[b].child[side];
    const uint ref = c->ref;
    const uint count = c->count;
    if (count == 0 && ref == CLBVH_INVALID) continue;
    if (at == used) ++used;  // the first child of the root, or the appended one
    const float3 lo = vload3(0, c->lo);
    const float3 hi = vload3(0, c->hi);
    slots->lo[at] = lo;
    slots->hi[at] = hi;
    slots->ref[at] = ref;
    slots->count[at] = count;
    slots->area[at] = box_area(lo, hi, scale);
    at = used;
  }
  return used;
}

// The CPU kernel shape's software prefetch for wide_collapse_open: a CPU device runs a group's
// work-items one after another, and each one's binary nodes (and its leaves' triangles) lie
// anywhere in memory, so each item waits for a chain of cache misses. Item i loads ahead for
// the item WIDE_TOUCH_FAR places on (its binary node) and the one WIDE_TOUCH_NEAR places on (the
// children of its node, loaded by the item WIDE_TOUCH_FAR - WIDE_TOUCH_NEAR before): their
// misses overlap item i's work. Plain loads, not prefetch(), which an implementation may compile
// to nothing; the caller feeds the returned word into an output under a condition that never
// holds, so that the loads stay.
#define WIDE_TOUCH_FAR 16u
#define WIDE_TOUCH_NEAR 4u
CLBVH_INLINE uint wide_touch_ahead(WideLevel level, uint i, __global const uint* pending,
                                   __global const BvhNode* bin, __global const TriVerts* tris) {
  uint touch = 0;
  if (level.first == 0) return touch;  // the root level: one node, no pending list
  if (i + WIDE_TOUCH_FAR < level.count) touch ^= bin[pending[i + WIDE_TOUCH_FAR]].child[0].ref;
  if (i + WIDE_TOUCH_NEAR < level.count) {
    const uint b = pending[i + WIDE_TOUCH_NEAR];
    for (uint side = 0; side < 2; ++side) {
      const uint ref = bin[b].child[side].ref;
      const uint count = bin[b].child[side].count;
      if (count > 0) {
        touch ^= as_uint(tris[ref].v[0]);
      } else if (ref != CLBVH_INVALID) {
        touch ^= bin[ref].child[0].ref;
      }
    }
  }
  return touch;
}

// wide_collapse_open
// Index space: level.count work-items (any local size), one per wide node w = level.first + i
// of the level; level 0 is the root alone.
// In:  [0] level (width W, first, count), [1] root_ref, [2] root_count: the binary root
//      (BuildInfo root and root_count; level 0 only), [3] pending: the binary node each node of
//      the level opens (levels below 0), [4] bin: the binary nodes, [5] tris: the sorted
//      triangles, [6] bounds: the scene box (the unit of the areas).
// Out: [7] nodes: node w's boxes and child words, an internal slot's word holding its binary
//      node until wide_collapse_link renumbers it; [8] leaf_tris: the triangles of the node's
//      leaf slots; [9] counts[i]: the node's internal slots; [10] costs[w] and [11] root
//      (wide_cost); [12] status: CLBVH_WIDE_STATUS_LEAF where a binary leaf holds more than W
//      primitives (never expected: build() asks the builder for leaves of at most W).
// Opening (Wald et al. 2008): the slots start as binary node pending[i]'s children; while
// fewer than W, the internal slot of the largest area (ties: the lowest slot) is replaced by
// its first child and its second child is appended. A leaf root (root_count > 0) is one slot.
__kernel void wide_collapse_open(WideLevel level, uint root_ref, uint root_count,
                                 __global const uint* pending, __global const BvhNode* bin,
                                 __global const TriVerts* tris, __global const SceneBounds* bounds,
                                 __global uint* nodes, __global float* leaf_tris,
                                 __global uint* counts, __global float* costs, __global float* root,
                                 __global uint* status) {
  const uint i = get_global_id(0);
  if (i >= level.count) return;
  const uint width = level.width;
  const ulong w = (ulong)level.first + i;
  const float scale = area_scale(bounds);
#if CLBVH_GPU
  const uint touch = 0;
#else
  const uint touch = wide_touch_ahead(level, i, pending, bin, tris);
#endif
  WideSlots slots;
  uint used = 0;
  if (w == 0 && root_count > 0) {
    slots.ref[0] = root_ref;
    slots.count[0] = root_count;
    used = 1;
  } else {
    used = wide_children(bin, w == 0 ? root_ref : pending[i], scale, &slots, 0, 0);
    while (used < width) {
      uint best = CLBVH_INVALID;
      float best_area = -1.0f;
      for (uint s = 0; s < used; ++s) {
        if (slots.count[s] == 0 && slots.area[s] > best_area) {
          best = s;
          best_area = slots.area[s];
        }
      }
      if (best == CLBVH_INVALID) break;
      used = wide_children(bin, slots.ref[best], scale, &slots, best, used);
    }
  }
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  float leaf_terms = 0.0f;
  uint internal = 0;
  for (uint s = 0; s < width; ++s) {
    uint ref = s < used ? slots.ref[s] : CLBVH_INVALID;
    uint count = s < used ? slots.count[s] : 0;
    if (count == 0 && ref == CLBVH_INVALID) {  // no child
      wide_store(nodes, w, width, s, (float3)(INFINITY), (float3)(-INFINITY), CLBVH_INVALID);
      continue;
    }
    float3 l, h;
    uint word = ref;
    if (count > 0) {
      if (count > width) {
        status[0] = CLBVH_WIDE_STATUS_LEAF;
        count = width;  // keeps the writes inside the leaf's own floats
      }
      wide_leaf(tris, ref, count, leaf_tris, &l, &h);
      word = CLBVH_WIDE_LEAF(ref, count);
      leaf_terms += box_area(l, h, scale) * (float)count;
    } else {
      l = slots.lo[s];
      h = slots.hi[s];
      ++internal;
    }
    lo = min(lo, l);
    hi = max(hi, h);
    wide_store(nodes, w, width, s, l, h, word);
  }
  counts[i] = internal + (touch == 0x9E3779B9u && width == 0 ? 1u : 0u);  // never: width 4 or 8
  wide_cost(w, lo, hi, leaf_terms, scale, costs, root);
}

// wide_collapse_link
// Index space: level.count work-items (any local size), one per wide node w = level.first + i.
// In:  [0] level (width W, first, count, next_first), [1] offsets[i]: the internal slots of the
//      level's nodes before node i (exclusive prefix sum of wide_collapse_open's counts).
// In/out: [2] nodes: each internal slot's word, the binary node, becomes its wide node:
//      next_first + offsets[i] + (internal slots of node w before it).
// Out: [3] next[offsets[i] + r]: the binary node of the next level's node, [4] total[0]: the
//      next level's node count (by the level's last work-item).
__kernel void wide_collapse_link(WideLevel level, __global const uint* offsets,
                                 __global uint* nodes, __global uint* next, __global uint* total) {
  const uint i = get_global_id(0);
  if (i >= level.count) return;
  const uint width = level.width;
  __global uint* words = nodes + ((ulong)level.first + i) * 7 * width + 6 * width;
  uint at = offsets[i];
  for (uint s = 0; s < width; ++s) {
    const uint word = words[s];
    if ((word & CLBVH_WIDE_LEAF_BIT) != 0) continue;  // a leaf, or no child (CLBVH_INVALID)
    next[at] = word;
    words[s] = level.next_first + at;
    ++at;
  }
  if (i == level.count - 1) total[0] = at;
}

// wide_refit
// Index space: level.count work-items (any local size), one per wide node w = level.first + i;
// launched level by level from the deepest, so the nodes below are refit already.
// In:  [0] level (width W, first, count), [1] tris: the sorted triangles (moved vertices),
//      [2] bounds: the scene box.
// In/out: [3] nodes: node w's slot boxes (topology unchanged): a leaf's from its triangles, an
//      internal slot's the union of its node's slots.
// Out: [4] leaf_tris: the triangles of the node's leaf slots, [5] costs[w] and [6] root
//      (wide_cost), the same terms as the collapse.
__kernel void wide_refit(WideLevel level, __global const TriVerts* tris,
                         __global const SceneBounds* bounds, __global uint* nodes,
                         __global float* leaf_tris, __global float* costs, __global float* root) {
  const uint i = get_global_id(0);
  if (i >= level.count) return;
  const uint width = level.width;
  const ulong w = (ulong)level.first + i;
  const float scale = area_scale(bounds);
  __global const uint* words = nodes + w * 7 * width + 6 * width;
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  float leaf_terms = 0.0f;
  for (uint s = 0; s < width; ++s) {
    const uint word = words[s];
    if (word == CLBVH_INVALID) continue;  // no child: its box stays (+inf, -inf)
    float3 l, h;
    if ((word & CLBVH_WIDE_LEAF_BIT) != 0) {
      const uint count = CLBVH_WIDE_LEAF_COUNT(word);
      wide_leaf(tris, CLBVH_WIDE_LEAF_FIRST(word), count, leaf_tris, &l, &h);
      leaf_terms += box_area(l, h, scale) * (float)count;
    } else {
      l = (float3)(INFINITY);
      h = (float3)(-INFINITY);
      for (uint t = 0; t < width; ++t) {
        float3 cl, ch;
        wide_load_box(nodes, word, width, t, &cl, &ch);
        l = min(l, cl);
        h = max(h, ch);
      }
    }
    lo = min(lo, l);
    hi = max(hi, h);
    wide_store(nodes, w, width, s, l, h, word);
  }
  wide_cost(w, lo, hi, leaf_terms, scale, costs, root);
}
