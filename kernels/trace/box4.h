// The robust slab test of four boxes at once, one box per lane, and the order of the hit
// lanes, for the 4-wide visits of the binary trees (trace/stackless.cl; trace/stack.cl has the
// same code).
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
