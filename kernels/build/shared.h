// Build helpers shared by several builders (build/apetrei.cl, build/hlbvh_*.cl,
// build/oibvh.cl): the SAH's areas and the clusters of sorted Morton keys.
#ifndef CLBVH_BUILD_SHARED_H
#define CLBVH_BUILD_SHARED_H

// Surface area of a box in units of the scene's largest extent (`scale` = 1 / that extent), so
// that scenes of size 1e30 or 1e-30 neither overflow nor underflow; the SAH cost is a ratio of
// areas and the collapse decisions compare costs, so neither depends on the unit.
// max, not fmax: the corners are finite (validate) or an empty box's +-inf, never NaN, so the
// NaN handling of fmax would only cost time.
// The SAH cost of a leaf of `prims` primitives and surface area `area` whose triangles are
// tested `lanes` at a time (cI = 1 per test): area x ceil(prims / lanes). lanes = 1 for the
// binary trees (one triangle a test), the width for a wide tree's leaves, whose triangles are
// tested lane by lane in one vector step (Embree's leaf cost per block of triangles).
inline float leaf_sah_cost(float area, uint prims, uint lanes) {
  return area * (float)((prims + lanes - 1) / lanes);
}

inline float box_area(float3 lo, float3 hi, float scale) {
  const float3 e = max(hi - lo, (float3)(0.0f)) * scale;
  return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
}

// 1 / the scene's largest extent (1 for a flat or empty scene, FLT_MAX where it overflows).
inline float area_scale(__global const SceneBounds* bounds) {
  const float3 e = vload3(0, bounds->scene_hi) - vload3(0, bounds->scene_lo);
  const float m = fmax(fmax(e.x, e.y), e.z);
  const float s = m > 0.0f ? clbvh_div(1.0f, m) : 1.0f;
  return isinf(s) ? FLT_MAX : s;
}

// Whether sorted position k (k < n - 1) of the sorted Morton keys (uint, or ulong when `wide`)
// ends a cluster (HLBVH, Apetrei's clustered build): the prefixes key >> shift of k and
// k + 1 differ. A shift of the code width (30 or 63) leaves no prefix, so no position does.
inline bool cluster_end_at(__global const uint* keys, uint wide, uint shift, ulong k) {
  if (wide) {
    __global const ulong* keys64 = (__global const ulong*)keys;
    return (keys64[k] >> shift) != (keys64[k + 1] >> shift);
  }
  return (keys[k] >> shift) != (keys[k + 1] >> shift);
}

#endif  // CLBVH_BUILD_SHARED_H
