// Morton codes over the centroid box (build/bounds.cl): 30 bits (10 per axis, uint) and 63
// bits (21 per axis, ulong); the 63-bit order refined from a 30-bit sort; the count of repeated
// sorted keys by which build() chooses the code width. The CPU reference is lib/reference.cpp;
// both compute the quantisation with the same operations in the same order, so the codes match
// bit for bit. The quantisation uses fmin/fmax: an overflowing centroid sum can make it see
// inf - inf.

// Spreads the low 10 bits of x so that two zeros separate consecutive bits.
inline uint expand_bits10(uint x) {
  x &= 0x3FFu;
  x = (x | (x << 16)) & 0x030000FFu;
  x = (x | (x << 8)) & 0x0300F00Fu;
  x = (x | (x << 4)) & 0x030C30C3u;
  x = (x | (x << 2)) & 0x09249249u;
  return x;
}

// Spreads the low 21 bits of x so that two zeros separate consecutive bits.
inline ulong expand_bits21(ulong x) {
  x &= 0x1FFFFFul;
  x = (x | (x << 32)) & 0x1F00000000FFFFul;
  x = (x | (x << 16)) & 0x1F0000FF0000FFul;
  x = (x | (x << 8)) & 0x100F00F00F00F00Ful;
  x = (x | (x << 4)) & 0x10C30C30C30C30C3ul;
  x = (x | (x << 2)) & 0x1249249249249249ul;
  return x;
}

// The cell of centroid coordinate c on one axis of the centroid box [lo, hi]: floor((c - lo) *
// scale), clamped to [0, cells - 1], with scale = cells / (hi - lo). A flat axis (extent 0,
// e.g. a planar scene or one centroid) gets scale 0, so every centroid falls in cell 0 and
// nothing divides by zero. An extent so small that cells / extent overflows gets FLT_MAX: the
// cells are then clamped. The scale is one value per axis for every triangle.
inline float morton_scale(__global const SceneBounds* bounds, uint axis, float cells) {
  const float extent = bounds->centroid_hi[axis] - bounds->centroid_lo[axis];
  return fmin(extent > 0.0f ? clbvh_div(cells, extent) : 0.0f, FLT_MAX);
}

inline uint morton_cell(float c, float lo, float scale, float cells) {
  const float q = fmin((c - lo) * scale, cells - 1.0f);
  return convert_uint_rtz(fmax(q, 0.0f));
}

inline uint8 morton_cell8(float8 c, float lo, float scale, float cells) {
  const float8 q = fmin((c - (float8)(lo)) * scale, (float8)(cells - 1.0f));
  return convert_uint8_rtz(fmax(q, (float8)(0.0f)));
}

inline uint8 expand_bits10_8(uint8 x) {
  x &= (uint8)(0x3FFu);
  x = (x | (x << 16)) & (uint8)(0x030000FFu);
  x = (x | (x << 8)) & (uint8)(0x0300F00Fu);
  x = (x | (x << 4)) & (uint8)(0x030C30C3u);
  x = (x | (x << 2)) & (uint8)(0x09249249u);
  return x;
}

inline ulong8 expand_bits21_8(ulong8 x) {
  x &= (ulong8)(0x1FFFFFul);
  x = (x | (x << 32)) & (ulong8)(0x1F00000000FFFFul);
  x = (x | (x << 16)) & (ulong8)(0x1F0000FF0000FFul);
  x = (x | (x << 8)) & (ulong8)(0x100F00F00F00F00Ful);
  x = (x | (x << 4)) & (ulong8)(0x10C30C30C30C30C3ul);
  x = (x | (x << 2)) & (ulong8)(0x1249249249249249ul);
  return x;
}

// The 30-bit and 63-bit codes of triangle i from morton_bounds_partial's centroids.
inline uint morton_code30(__global const float* centroids, uint n, uint i,
                          __global const SceneBounds* bounds) {
  uint q[3];
  for (uint k = 0; k < 3; ++k) {
    q[k] = morton_cell(centroids[k * (size_t)n + i], bounds->centroid_lo[k],
                       morton_scale(bounds, k, 1024.0f), 1024.0f);
  }
  return (expand_bits10(q[0]) << 2) | (expand_bits10(q[1]) << 1) | expand_bits10(q[2]);
}

inline ulong morton_code63(__global const float* centroids, uint n, uint i,
                           __global const SceneBounds* bounds) {
  ulong q[3];
  for (uint k = 0; k < 3; ++k) {
    q[k] = morton_cell(centroids[k * (size_t)n + i], bounds->centroid_lo[k],
                       morton_scale(bounds, k, 2097152.0f), 2097152.0f);
  }
  return (expand_bits21(q[0]) << 2) | (expand_bits21(q[1]) << 1) | expand_bits21(q[2]);
}

// morton_codes30 / morton_codes63
// Index space: prim_count work-items (any local size), one per triangle (the GPU shape).
// In:  [0] centroids (morton_bounds_partial's), [1] prim_count, [2] bounds (the centroid box)
// Out: [3] keys (uint: x in bit 29, y 28, z 27, ...; ulong: x in bit 62, ...), [4] values = i.
__kernel void morton_codes30(__global const float* centroids, uint prim_count,
                             __global const SceneBounds* bounds, __global uint* keys,
                             __global uint* values) {
  const uint i = get_global_id(0);
  if (i >= prim_count) return;
  keys[i] = morton_code30(centroids, prim_count, i, bounds);
  values[i] = i;
}

__kernel void morton_codes63(__global const float* centroids, uint prim_count,
                             __global const SceneBounds* bounds, __global ulong* keys,
                             __global uint* values) {
  const uint i = get_global_id(0);
  if (i >= prim_count) return;
  keys[i] = morton_code63(centroids, prim_count, i, bounds);
  values[i] = i;
}

// morton_codes30_lanes / morton_codes63_lanes: the CPU shape.
// Index space: ceil(prim_count / MORTON_PER_ITEM) work-items (any local size); work-item g
//   codes triangles [64 g, min(64 g + 64, prim_count)), eight at a time in the lanes of
//   vectors, with the operations of morton_cell lane by lane (the same codes bit for bit).
//   PoCL runs a group's work-items one after another as scalar code and does not vectorise
//   the one-triangle kernels; 64 triangles per work-item share one division per axis, and the
//   centroids come from the bounds pass instead of a second vertex gather (both faster on
//   PoCL; docs/DECISIONS.md).
// In/out: as morton_codes30 / morton_codes63.
#define MORTON_LANES 8
#define MORTON_PER_ITEM 64

// The centroids of triangles first .. first + 7 on each axis, and whether all eight exist
// (else lanes past n hold copies of the last triangle's and are not stored).
inline bool morton_load8(__global const float* centroids, uint n, uint first, float8 c[3]) {
  if (first + MORTON_LANES <= n) {
    for (uint k = 0; k < 3; ++k) c[k] = vload8(0, centroids + k * (size_t)n + first);
    return true;
  }
  for (uint k = 0; k < 3; ++k) {
    float v[MORTON_LANES];
    for (uint j = 0; j < MORTON_LANES; ++j) v[j] = centroids[k * (size_t)n + min(first + j, n - 1)];
    c[k] = vload8(0, v);
  }
  return false;
}

inline uint8 morton_code30_8(const uint8 q[3]) {
  return (expand_bits10_8(q[0]) << 2) | (expand_bits10_8(q[1]) << 1) | expand_bits10_8(q[2]);
}

inline ulong8 morton_code63_8(const uint8 q[3]) {
  return (expand_bits21_8(convert_ulong8(q[0])) << 2) |
         (expand_bits21_8(convert_ulong8(q[1])) << 1) | expand_bits21_8(convert_ulong8(q[2]));
}

// The kernel of one code width: KEY the key type, CELLS the cells per axis, CODE8 the code of
// eight cells.
#define MORTON_LANES_KERNEL(NAME, KEY, KEY8, CELLS, CODE8)                            \
  __kernel void NAME(__global const float* centroids, uint prim_count,                \
                     __global const SceneBounds* bounds, __global KEY* keys,          \
                     __global uint* values) {                                         \
    const ulong wide_begin = (ulong)get_global_id(0) * MORTON_PER_ITEM;               \
    if (wide_begin >= prim_count) return;                                             \
    const uint begin = (uint)wide_begin;                                              \
    const uint end = (uint)min(wide_begin + MORTON_PER_ITEM, (ulong)prim_count);      \
    float lo[3];                                                                      \
    float scale[3];                                                                   \
    for (uint k = 0; k < 3; ++k) {                                                    \
      lo[k] = bounds->centroid_lo[k];                                                 \
      scale[k] = morton_scale(bounds, k, CELLS);                                      \
    }                                                                                 \
    for (uint first = begin; first < end; first += MORTON_LANES) {                    \
      float8 c[3];                                                                    \
      const bool full = morton_load8(centroids, prim_count, first, c);                \
      uint8 q[3];                                                                     \
      for (uint k = 0; k < 3; ++k) q[k] = morton_cell8(c[k], lo[k], scale[k], CELLS); \
      const KEY8 code = CODE8(q);                                                     \
      const uint8 index = (uint8)(first) + (uint8)(0, 1, 2, 3, 4, 5, 6, 7);           \
      if (full) {                                                                     \
        vstore8(code, 0, keys + first);                                               \
        vstore8(index, 0, values + first);                                            \
        continue;                                                                     \
      }                                                                               \
      KEY k[MORTON_LANES];                                                            \
      vstore8(code, 0, k);                                                            \
      for (uint j = 0; first + j < prim_count; ++j) {                                 \
        keys[first + j] = k[j];                                                       \
        values[first + j] = first + j;                                                \
      }                                                                               \
    }                                                                                 \
  }

MORTON_LANES_KERNEL(morton_codes30_lanes, uint, uint8, 1024.0f, morton_code30_8)
MORTON_LANES_KERNEL(morton_codes63_lanes, ulong, ulong8, 2097152.0f, morton_code63_8)

// From 30-bit to 63-bit order without a second sort (build() where too many 30-bit codes
// repeat). The cells nest: 2^21 / extent is 2^11 times 1024 / extent and the products scale
// alike, so a centroid's 63-bit code has its 30-bit code as its top 30 bits, except where
// cells / extent overflows to the FLT_MAX clamp of morton_scale (an axis thinner than about
// 6e-33; then the first kernel reports it). The positions sorted by (30-bit code, index) are
// then sorted by (63-bit code, index) once each run of equal 30-bit codes is sorted by
// (63-bit code, index) within itself: exactly the order the full sort of the 63-bit codes gives.

// morton_refine63_codes
// Index space: n work-items (any local size), one per sorted position.
// In:  [0] codes (the 63-bit code of each triangle, from morton_codes63: one random 8-byte
//      read per position, where the triangle's vertices would be four), [1] n, [2] keys30
//      (sorted 30-bit codes), [3] order (the triangle at each sorted position).
// Out: [4] keys63: the 63-bit code of the triangle at each position; [5] status |=
//      CLBVH_STATUS_MORTON_NOT_NESTED where its top 30 bits are not its 30-bit code.
__kernel void morton_refine63_codes(__global const ulong* codes, uint n,
                                    __global const uint* keys30, __global const uint* order,
                                    __global ulong* keys63, __global uint* status) {
  const uint i = get_global_id(0);
  if (i >= n) return;
  const ulong code = codes[order[i]];
  keys63[i] = code;
  if ((uint)(code >> 33) != keys30[i]) atomic_or(status, CLBVH_STATUS_MORTON_NOT_NESTED);
}

// (63-bit code, triangle) of positions a and b: is a's pair the smaller?
inline bool morton_pair_less(__global const ulong* keys, __global const uint* order, uint a,
                             uint b) {
  return keys[a] < keys[b] || (keys[a] == keys[b] && order[a] < order[b]);
}

inline void morton_pair_swap(__global ulong* keys, __global uint* order, uint a, uint b) {
  const ulong k = keys[a];
  keys[a] = keys[b];
  keys[b] = k;
  const uint t = order[a];
  order[a] = order[b];
  order[b] = t;
}

// Sift-down of heap position r within the heap [first, first + end) of (keys, order).
inline void morton_sift_down(__global ulong* keys, __global uint* order, uint first, uint r,
                             uint end) {
  for (uint c = 2 * r + 1; c < end; c = 2 * r + 1) {
    if (c + 1 < end && morton_pair_less(keys, order, first + c, first + c + 1)) ++c;
    if (!morton_pair_less(keys, order, first + r, first + c)) return;
    morton_pair_swap(keys, order, first + r, first + c);
    r = c;
  }
}

// Heap sort of the positions [first, first + count) of (keys, order) by (code, triangle).
inline void morton_heap_sort(__global ulong* keys, __global uint* order, uint first, uint count) {
  for (uint top = count / 2; top-- > 0;) morton_sift_down(keys, order, first, top, count);
  for (uint end = count - 1; end > 0; --end) {
    morton_pair_swap(keys, order, first, first + end);
    morton_sift_down(keys, order, first, 0, end);
  }
}

// Runs up to this length are sorted by insertion (already in triangle order, often in code
// order too), longer ones by heap sort.
#define MORTON_INSERTION_RUN 32u

// morton_refine63_runs
// Index space: n work-items (any local size), one per sorted position; work-item i works only
//   where a run of two or more equal 30-bit codes starts (i == 0 or keys30[i - 1] differs).
// In:  [0] keys30, [1] n, [2] max_run: the longest run sorted here, [5] status (from
//      morton_refine63_codes: nothing is done when it is not 0).
// Out: [3] keys63 and [4] order, each run sorted by (63-bit code, triangle); status |=
//      CLBVH_STATUS_MORTON_LONG_RUN for a run longer than max_run, which is left as it is
//      (one work-item sorts a run: the host then sorts all the codes instead).
__kernel void morton_refine63_runs(__global const uint* keys30, uint n, uint max_run,
                                   __global ulong* keys63, __global uint* order,
                                   __global uint* status) {
  const uint i = get_global_id(0);
  if (i >= n || *status != 0) return;
  const uint code = keys30[i];
  if (i > 0 && keys30[i - 1] == code) return;
  uint end = i + 1;
  while (end < n && keys30[end] == code && end - i <= max_run) ++end;
  const uint count = end - i;
  if (count > max_run) {
    atomic_or(status, CLBVH_STATUS_MORTON_LONG_RUN);
    return;
  }
  if (count <= MORTON_INSERTION_RUN) {
    for (uint j = i + 1; j < end; ++j) {
      const ulong key = keys63[j];
      const uint tri = order[j];
      uint k = j;
      for (; k > i && (keys63[k - 1] > key || (keys63[k - 1] == key && order[k - 1] > tri)); --k) {
        keys63[k] = keys63[k - 1];
        order[k] = order[k - 1];
      }
      keys63[k] = key;
      order[k] = tri;
    }
  } else {
    morton_heap_sort(keys63, order, i, count);
  }
}

// morton_count_duplicates
// Index space: items work-items (any local size); work-item g counts, in the chunk
// [g * per_item, (g + 1) * per_item) of sorted positions, how many keys equal their successor.
// In:  [0] sorted keys (uint, or ulong when [1] wide != 0), [2] n, [3] per_item
// Out: [4] count (one uint, zeroed by the host), incremented once per work-item.
__kernel void morton_count_duplicates(__global const uint* keys, uint wide, uint n, uint per_item,
                                      __global uint* count) {
  const ulong first = (ulong)get_global_id(0) * per_item;
  if (first >= n) return;
  const ulong last = min((ulong)n - 1, first + per_item);  // compares k with k + 1 < n
  uint dups = 0;
  if (wide) {
    __global const ulong* keys64 = (__global const ulong*)keys;
    for (ulong k = first; k < last; ++k) dups += keys64[k] == keys64[k + 1];
  } else {
    for (ulong k = first; k < last; ++k) dups += keys[k] == keys[k + 1];
  }
  if (dups != 0) atomic_add(count, dups);
}
