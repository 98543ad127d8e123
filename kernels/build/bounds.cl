// The scene box and the centroid box of the triangles (a two-step parallel reduction), and the
// centroids themselves, which the Morton codes (build/morton.cl) read. The CPU reference is
// lib/reference.cpp; both compute the centroid with the same operations in the same order.
//
// The centroid of triangle i, (a + b + c) * (1/3), in this order on both sides. The boxes use
// min/max, not fmin/fmax: build() and refit() take finite vertices only (validate), and
// fmin/fmax's NaN handling made morton_bounds_partial take longer on PoCL (docs/DECISIONS.md;
// the HLBVH binning found the same). The quantisation (build/morton.cl) keeps fmin/fmax: an
// overflowing centroid sum can make it see inf - inf.
inline float3 triangle_centroid(__global const float* vertices, __global const uint* triangles,
                                uint i, float3* lo, float3* hi) {
  const uint3 t = vload3(i, triangles);
  const float3 a = load_vertex(vertices, t.x);
  const float3 b = load_vertex(vertices, t.y);
  const float3 c = load_vertex(vertices, t.z);
  *lo = min(min(a, b), c);
  *hi = max(max(a, b), c);
  const float3 sum = (a + b) + c;
  return sum * (1.0f / 3.0f);
}

typedef struct Partial {
  float3 scene_lo, scene_hi, centroid_lo, centroid_hi;
} Partial;

inline Partial empty_partial(void) {
  Partial p;
  p.scene_lo = p.centroid_lo = (float3)(INFINITY);
  p.scene_hi = p.centroid_hi = (float3)(-INFINITY);
  return p;
}

inline Partial merge_partial(Partial a, Partial b) {
  Partial p;
  p.scene_lo = min(a.scene_lo, b.scene_lo);
  p.scene_hi = max(a.scene_hi, b.scene_hi);
  p.centroid_lo = min(a.centroid_lo, b.centroid_lo);
  p.centroid_hi = max(a.centroid_hi, b.centroid_hi);
  return p;
}

// 12 floats per partial in global and local memory.
inline void store_partial(__global float* out, Partial p) {
  vstore3(p.scene_lo, 0, out);
  vstore3(p.scene_hi, 1, out);
  vstore3(p.centroid_lo, 2, out);
  vstore3(p.centroid_hi, 3, out);
}
inline Partial load_partial(__global const float* in) {
  Partial p;
  p.scene_lo = vload3(0, in);
  p.scene_hi = vload3(1, in);
  p.centroid_lo = vload3(2, in);
  p.centroid_hi = vload3(3, in);
  return p;
}
inline void store_partial_local(__local float* out, Partial p) {
  vstore3(p.scene_lo, 0, out);
  vstore3(p.scene_hi, 1, out);
  vstore3(p.centroid_lo, 2, out);
  vstore3(p.centroid_hi, 3, out);
}
inline Partial load_partial_local(__local const float* in) {
  Partial p;
  p.scene_lo = vload3(0, in);
  p.scene_hi = vload3(1, in);
  p.centroid_lo = vload3(2, in);
  p.centroid_hi = vload3(3, in);
  return p;
}

// Tree reduction of one Partial per work-item over the group; any local size (not only powers
// of two). Returns the group's result in work-item 0.
inline Partial reduce_group(Partial mine, __local float* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  store_partial_local(scratch + 12 * lid, mine);
  barrier(CLK_LOCAL_MEM_FENCE);
  uint stride = 1;
  while (stride < size) stride <<= 1;
  for (stride >>= 1; stride > 0; stride >>= 1) {
    if (lid < stride && lid + stride < size) {
      mine = merge_partial(mine, load_partial_local(scratch + 12 * (lid + stride)));
      store_partial_local(scratch + 12 * lid, mine);
    }
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  return mine;
}

// morton_bounds_partial
// Index space: items work-items (any local size); work-item g reduces prims
//   chunked != 0: [g * per_item, (g + 1) * per_item)  (contiguous, for CPU devices)
//   chunked == 0: g, g + items, g + 2 * items, ...     (strided, coalesced on GPUs)
// In:  [0] vertices (float[3] each), [1] triangles (uint[3] each), [2] prim_count,
//      [3] per_item, [4] chunked, [6] scratch (12 floats per work-item of local memory)
// Out: [5] partials: 12 floats per work-group (scene lo/hi, centroid lo/hi); [7] centroids:
//      each triangle's centroid by axis, x of triangle i at i, y at prim_count + i, z at
//      2 prim_count + i (the code kernels read them in sequence instead of gathering the
//      vertices again).
__kernel void morton_bounds_partial(__global const float* vertices, __global const uint* triangles,
                                    uint prim_count, uint per_item, uint chunked,
                                    __global float* partials, __local float* scratch,
                                    __global float* centroids) {
  const uint g = get_global_id(0);
  const uint items = get_global_size(0);
  Partial mine = empty_partial();
  for (uint k = 0; k < per_item; ++k) {
    const ulong index = chunked ? (ulong)g * per_item + k : (ulong)k * items + g;
    if (index >= prim_count) break;
    float3 lo, hi;
    const float3 c = triangle_centroid(vertices, triangles, (uint)index, &lo, &hi);
    mine.scene_lo = min(mine.scene_lo, lo);
    mine.scene_hi = max(mine.scene_hi, hi);
    mine.centroid_lo = min(mine.centroid_lo, c);
    mine.centroid_hi = max(mine.centroid_hi, c);
    centroids[index] = c.x;
    centroids[prim_count + index] = c.y;
    centroids[2 * (ulong)prim_count + index] = c.z;
  }
  mine = reduce_group(mine, scratch);
  if (get_local_id(0) == 0) store_partial(partials + 12 * get_group_id(0), mine);
}

// morton_bounds_final
// Index space: one work-group of any size.
// In:  [0] partials (12 floats each), [1] partial_count, [3] scratch (12 floats per work-item)
// Out: [2] bounds: one SceneBounds.
__kernel void morton_bounds_final(__global const float* partials, uint partial_count,
                                  __global SceneBounds* bounds, __local float* scratch) {
  const uint lid = get_local_id(0);
  Partial mine = empty_partial();
  for (uint i = lid; i < partial_count; i += get_local_size(0)) {
    mine = merge_partial(mine, load_partial(partials + 12 * i));
  }
  mine = reduce_group(mine, scratch);
  if (lid == 0) store_partial((__global float*)bounds, mine);
}
