// The wide BVH (BuildOptions::width 4 and 8; the format: kernels/types.h, "Wide BVHs"): the
// binary tree of Apetrei or HLBVH collapsed top-down, one launch pair per wide level
// (wide_collapse_open, then wide_collapse_link after the host's scan of the internal-child
// counts), and its refit bottom-up, one launch per level (wide_refit). No atomics but a status
// bit: the layout follows from the prefix sums, so every run and every work-group size writes
// the same bytes. BuildOptions::wide.compress: wide_compress quantises the full 8-wide nodes,
// all in one launch, after the collapse and after each refit (which runs on full nodes that
// wide_unpack_words lays out again from the compressed ones), so that the exact boxes always
// come from the triangles and never from decoded ones.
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

// ---- Compressed 8-wide nodes (kernels/types.h; Ylitie, Karras & Laine 2017, "Efficient
// Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs", section 3.1) -----------------

// The grid exponents used: 2^e normal (e >= -126), and 255 * 2^120 < FLT_MAX, so that every
// product q 2^e is a finite float, exact (q has 8 bits), and p + q 2^e is the same float whether
// an implementation fuses it or not. (The format allows the biased bytes 1 .. 254.)
#define WIDE_MIN_EXPONENT (-126)
#define WIDE_MAX_EXPONENT 120

// Plane q of the grid of `origin` and biased exponent `biased`: kernels/types.h's decode, the
// expression of trace/wide.cl's wide_fetch.
CLBVH_INLINE float wide_plane(float origin, uint biased, uint q) {
  return oibvh_dequantize(origin, biased, q);
}

// The biased grid exponent of the axis [lo, hi] of a node's box (finite, lo <= hi): the least
// e from ilogb(hi - lo) - 8 up (255 2^e is below the extent there) whose top plane
// lo + 255 2^e, as decoded, is >= hi; 0 where the extent overflows or that plane would not be
// finite. Only exact operations and one rounded sum per step: the same e on every device.
CLBVH_INLINE uint wide_grid(float lo, float hi) {
  const float extent = hi - lo;
  if (!isfinite(extent)) return 0u;
  // ilogb(extent) for a normal extent; -127 for 0 and subnormals (then the least exponent).
  const int log2_extent = (int)((as_uint(extent) >> 23) & 0xFFu) - 127;
  for (int e = max(log2_extent - 8, WIDE_MIN_EXPONENT); e <= WIDE_MAX_EXPONENT; ++e) {
    const uint biased = (uint)(e + CLBVH_WIDE_EXPONENT_BIAS);
    const float top = wide_plane(lo, biased, 255u);
    if (!isfinite(top)) return 0u;  // a larger e only goes further
    if (top >= hi) return biased;
  }
  return 0u;
}

// The largest q whose plane is <= x (x >= origin, so q = 0 qualifies), by the decode itself:
// from the estimate (x - origin) / 2^e, stepped while the next plane still qualifies, then back
// while this one does not (the planes grow with q, so this ends at the largest).
CLBVH_INLINE uint wide_quantize_lo(float origin, uint biased, float x) {
  const float inv_step = as_float((254u - biased) << 23);  // 2^-e, exact
  uint q = (uint)clamp(floor((x - origin) * inv_step), 0.0f, 255.0f);
  while (q < 255u && wide_plane(origin, biased, q + 1u) <= x) ++q;
  while (q > 0u && wide_plane(origin, biased, q) > x) --q;
  return q;
}

// The smallest q whose plane is >= x (x <= the node's hi, which plane 255 reaches: wide_grid).
CLBVH_INLINE uint wide_quantize_hi(float origin, uint biased, float x) {
  const float inv_step = as_float((254u - biased) << 23);
  uint q = (uint)clamp(ceil((x - origin) * inv_step), 0.0f, 255.0f);
  while (q > 0u && wide_plane(origin, biased, q - 1u) >= x) --q;
  while (q < 255u && wide_plane(origin, biased, q) < x) ++q;
  return q;
}

// wide_compress
// Index space: level.count work-items (any local size), one per node w = level.first + i (the
// host launches the whole tree at once); level.width is 8.
// In:  [0] level, [1] full: the nodes of 7 W words with exact boxes (the collapse's or the
//      refit's), [2] bounds: the scene box (the unit of the areas).
// Out: [3] nodes: node w in CLBVH_WIDE_COMPRESSED_WORDS words (kernels/types.h): the origin p
//      the lower corner of the union of its slots, per axis the least grid reaching the upper
//      corner (wide_grid), each plane quantised outward by the decode (wide_quantize_lo, _hi),
//      so every decoded child box contains the exact one; [4] costs[w]: its SAH terms over the
//      decoded boxes, which rays see (cT = cI = 1, not yet divided by the root area): each
//      internal slot's area, each leaf slot's area x primitives, and at node 0 the area of its
//      own exact box; [5] status: CLBVH_WIDE_STATUS_UNCOMPRESSED (atomic_or) where an axis has
//      no grid; the node is then left unwritten (the host keeps `full`).
__kernel void wide_compress(WideLevel level, __global const uint* full,
                            __global const SceneBounds* bounds, __global uint* nodes,
                            __global float* costs, __global uint* status) {
  const uint i = get_global_id(0);
  if (i >= level.count) return;
  const uint width = level.width;
  const ulong w = (ulong)level.first + i;
  const float scale = area_scale(bounds);
  __global const uint* words = full + w * 7 * width + 6 * width;
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  for (uint s = 0; s < width; ++s) {
    if (words[s] == CLBVH_INVALID) continue;
    float3 l, h;
    wide_load_box(full, w, width, s, &l, &h);
    lo = min(lo, l);
    hi = max(hi, h);
  }
  const float origin[3] = {lo.x, lo.y, lo.z};
  const uint biased[3] = {wide_grid(lo.x, hi.x), wide_grid(lo.y, hi.y), wide_grid(lo.z, hi.z)};
  if (biased[0] == 0u || biased[1] == 0u || biased[2] == 0u) {
    atomic_or(status, CLBVH_WIDE_STATUS_UNCOMPRESSED);
    return;
  }
  uchar q[6 * CLBVH_WIDE_MAX];  // plane k (lo.xyz, hi.xyz) of child c at 8 k + c
  float terms = w == 0 ? box_area(lo, hi, scale) : 0.0f;
  for (uint s = 0; s < CLBVH_WIDE_MAX; ++s) {
    const uint word = words[s];
    if (word == CLBVH_INVALID) {
      for (uint k = 0; k < 6; ++k) q[CLBVH_WIDE_MAX * k + s] = 0;
      continue;
    }
    float3 l, h;
    wide_load_box(full, w, width, s, &l, &h);
    const float exact_lo[3] = {l.x, l.y, l.z};
    const float exact_hi[3] = {h.x, h.y, h.z};
    float decoded_lo[3], decoded_hi[3];
    for (uint a = 0; a < 3; ++a) {
      const uint ql = wide_quantize_lo(origin[a], biased[a], exact_lo[a]);
      const uint qh = wide_quantize_hi(origin[a], biased[a], exact_hi[a]);
      q[CLBVH_WIDE_MAX * a + s] = (uchar)ql;
      q[CLBVH_WIDE_MAX * (3 + a) + s] = (uchar)qh;
      decoded_lo[a] = wide_plane(origin[a], biased[a], ql);
      decoded_hi[a] = wide_plane(origin[a], biased[a], qh);
    }
    const float area = box_area(vload3(0, decoded_lo), vload3(0, decoded_hi), scale);
    const bool leaf = (word & CLBVH_WIDE_LEAF_BIT) != 0;
    terms += leaf ? area * (float)CLBVH_WIDE_LEAF_COUNT(word) : area;
  }
  __global uint* out = nodes + w * CLBVH_WIDE_COMPRESSED_WORDS;
  for (uint a = 0; a < 3; ++a) out[a] = as_uint(origin[a]);
  out[3] = biased[0] | (biased[1] << 8) | (biased[2] << 16);
  __global uchar* bytes = (__global uchar*)(out + 4);
  for (uint k = 0; k < 6; ++k) vstore8(vload8(k, q), k, bytes);
  for (uint s = 0; s < CLBVH_WIDE_MAX; ++s) out[16 + s] = words[s];
  costs[w] = terms;
}

// wide_unpack_words
// Index space: level.count work-items (any local size), one per node w = level.first + i (the
// whole tree at once, before a refit of a compressed tree).
// In:  [0] level (width 8), [1] nodes: the compressed nodes.
// Out: [2] full: node w in 7 W words, its child words and every box empty (+inf, -inf), which
//      wide_refit fills from the triangles up (a missing child's box stays empty).
__kernel void wide_unpack_words(WideLevel level, __global const uint* nodes, __global uint* full) {
  const uint i = get_global_id(0);
  if (i >= level.count) return;
  const uint width = level.width;
  const ulong w = (ulong)level.first + i;
  __global const uint* words = nodes + w * CLBVH_WIDE_COMPRESSED_WORDS + 16;
  for (uint s = 0; s < width; ++s) {
    wide_store(full, w, width, s, (float3)(INFINITY), (float3)(-INFINITY), words[s]);
  }
}
