// The robust slab test of four boxes at once, one box per lane, and the order of the hit
// lanes, for the 4-wide visits of the binary trees (trace/stack.cl, trace/stackless.cl).
#ifndef CLBVH_TRACE_BOX4_H
#define CLBVH_TRACE_BOX4_H

// intersect_box (trace/ray.h) of four boxes at once (lo_a / hi_a: the boxes' lower / upper
// coordinate on axis a): the same operations per lane in the same order, so each lane's hit
// and entry equal intersect_box's for its box.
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

// intersect_box4 of four boxes given as (lo[k].xyz, hi[k].xyz), one per lane.
CLBVH_INLINE int4 intersect_slots4(const TraceRay* ray, const float4* lo, const float4* hi,
                                   float tmin, float tmax, float4* entry) {
  return intersect_box4(
      ray, (float4)(lo[0].x, lo[1].x, lo[2].x, lo[3].x),
      (float4)(lo[0].y, lo[1].y, lo[2].y, lo[3].y), (float4)(lo[0].z, lo[1].z, lo[2].z, lo[3].z),
      (float4)(hi[0].x, hi[1].x, hi[2].x, hi[3].x), (float4)(hi[0].y, hi[1].y, hi[2].y, hi[3].y),
      (float4)(hi[0].z, hi[1].z, hi[2].z, hi[3].z), tmin, tmax, entry);
}

// The lanes set in `bits` (of four) by entry distance, nearest first, into slot[0 .. m - 1]
// (equal entries keep lane order, an insertion sort); returns m.
CLBVH_INLINE uint sort_slots4(uint bits, const float* entry, uint* slot) {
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
  return m;
}

#endif  // CLBVH_TRACE_BOX4_H
