// The robust slab test's distances (Ize 2013, "Robust BVH Ray Traversal", JCGT 2(2), section
// 3), written once for every layout of the traversals. No include guard: math/slab.h includes
// this file once per lane type, with CLBVH_SL_T (float3, float4, float8), CLBVH_SL_M (int3,
// int4, int8), CLBVH_SL_NAME(n) and CLBVH_SL_AS_INT(x) defined; it undefines them at its end.
// A lane is one (axis, box, ray) triple: the one-box test puts the three axes in lanes, the
// two-box test two boxes' axes, the 4-wide visit four boxes on one axis, the packets eight
// rays on one axis.

#define T CLBVH_SL_T
#define M CLBVH_SL_M

// The entry and exit distances of the slab [lo, hi]: the near and far planes chosen by the
// sign bit of inv (neg: that bit in the MSB, as_int of inv), so that a -0 direction component
// reads its planes in the order its reciprocal -inf does (the tinybvh #282 bug); then
//   tn = (near - org) * inv,   tf = (far - org) * (inv_far, or inv_back where tf < 0)
// inv_far and inv_back are inv 2 ulps larger and smaller in magnitude (make_trace_ray): the
// widened reciprocal moves tf up on either side of the origin, so rounding never makes a
// touched box look missed.
CLBVH_SHARED_FN void CLBVH_SL_NAME(slab_distances)(T lo, T hi, T org, T inv, T inv_far, T inv_back,
                                                   M neg, T* tn, T* tf) {
  const T near = select(lo, hi, neg);
  const T far = select(hi, lo, neg);
  *tn = (near - org) * inv;
  const T to_far = far - org;
  // The sign of tf is the sign of to_far times that of inv: pick the reciprocal that moves tf up.
  *tf = to_far * select(inv_far, inv_back, CLBVH_SL_AS_INT(to_far) ^ neg);
}

#undef T
#undef M
#undef CLBVH_SL_T
#undef CLBVH_SL_M
#undef CLBVH_SL_NAME
#undef CLBVH_SL_AS_INT
