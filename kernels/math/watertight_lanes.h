// The watertight ray/triangle test (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle
// Intersection", JCGT 2(1), section 3), steps 2 to 8, written once for one ray and for lanes.
// No include guard: math/watertight.h includes this file once per lane type, with
//   CLBVH_WT_T       the float type (float, or float4 / float8 in OpenCL C)
//   CLBVH_WT_M       its comparison type (int, int4, int8)
//   CLBVH_WT_NAME(n) the function name n with the type's suffix
//   CLBVH_WT_SELECT(a, b, m), CLBVH_WT_ANY(m), CLBVH_WT_DIV(a, b), CLBVH_WT_PLUS_ZERO(x)
// defined; it undefines them at its end. A lane is one (ray, triangle) pair: the packets put
// 8 rays against one triangle, a wide leaf puts one ray against 4 or 8 triangles; every lane
// runs exactly the scalar statements, so each lane's hit is the scalar test's, bit for bit.

#define T CLBVH_WT_T
#define M CLBVH_WT_M

// a * b - c * d with the sign of the exact value (0 only when it is exactly 0): Kahan's
// algorithm, within 2 ulps (Jeannerod, Louvet, Muller 2013, "Further analysis of Kahan's
// algorithm for the accurate computation of 2x2 determinants", Math. Comp. 82). The fma calls
// are explicit, so they are fused whatever the contraction setting.
CLBVH_SHARED_FN T CLBVH_WT_NAME(difference_of_products)(T a, T b, T c, T d) {
  const T w = c * d;
  const T e = CLBVH_FMA(-c, d, w);  // exactly w - c * d
  const T f = CLBVH_FMA(a, b, -w);
  return f + e;
}

// Steps 2 to 8 for a triangle (a, b, c) already translated to the ray origin and permuted into
// the ray's frame (kx, ky, kz) (step 1, exact but for the subtraction's one rounding; the
// callers do it from their own layouts), sheared by (sx, sy, sz) of watertight_frame:
//   2. shear:      ax = ax - sx * az;  ay = ay - sy * az  (each product rounded first)
//   3. U = cx * by - cy * bx;  V = ax * cy - ay * cx;  W = bx * ay - by * ax
//   3b. if U, V or W == 0 on an active lane: all three again as difference_of_products, whose
//       signs are exact (a plain difference has the exact sign or is 0: rounding is monotonic)
//   4. outside if (U < 0 || V < 0 || W < 0) && (U > 0 || V > 0 || W > 0)  (0 counts as inside)
//   5. det = (U + V) + W; outside if det == 0
//   6. T = ((U * (sz * az)) + (V * (sz * bz))) + (W * (sz * cz))
//   7. t = T / det; outside unless tmin <= t <= tmax (both included; a NaN t is outside)
//   8. u = V / det; v = W / det (the weights of b and c); a zero t, u or v is +0
// Returns the lanes of `active` that hit; on them *t, *u, *v hold the hit (elsewhere they are
// unspecified, and untouched when no lane hits).
//
// Why there are no holes: an edge function has the form E(P, Q) = (Qx * Py) - (Qy * Px) for
// the directed edge P->Q; the neighbour across the edge computes E(Q, P) from the same sheared
// vertices, with commuted products and a negated difference, which is exactly -E(P, Q). So a
// triangle whose sheared projection contains the ray's point is never rejected in step 4;
// zeros count as inside, which may add hits on edges and vertices but never removes one. It
// fails only where a projected area underflows to det == 0 or a value overflows (T grows with
// the cube of the distance from the origin).
CLBVH_SHARED_FN M CLBVH_WT_NAME(watertight_hit)(T sx, T sy, T sz, T pax, T pay, T az, T pbx, T pby,
                                                T bz, T pcx, T pcy, T cz, T tmin, T tmax, M active,
                                                T* t, T* u, T* v) {
  // 2. Shear so that the ray runs along +z.
  const T sx_az = sx * az;
  const T ax = pax - sx_az;
  const T sy_az = sy * az;
  const T ay = pay - sy_az;
  const T sx_bz = sx * bz;
  const T bx = pbx - sx_bz;
  const T sy_bz = sy * bz;
  const T by = pby - sy_bz;
  const T sx_cz = sx * cz;
  const T cx = pcx - sx_cz;
  const T sy_cz = sy * cz;
  const T cy = pcy - sy_cz;

  // 3. Scaled barycentrics: the 2D edge functions of the origin.
  const T cx_by = cx * by;
  const T cy_bx = cy * bx;
  T edge_u = cx_by - cy_bx;
  const T ax_cy = ax * cy;
  const T ay_cx = ay * cx;
  T edge_v = ax_cy - ay_cx;
  const T bx_ay = bx * ay;
  const T by_ax = by * ax;
  T edge_w = bx_ay - by_ax;
  // 3b. A zero may be a nonzero value lost to rounding (two nearly equal products): the paper
  // retries in double; Kahan's difference of products does it in float.
  const M zero = (edge_u == 0.0f) | (edge_v == 0.0f) | (edge_w == 0.0f);
  if (CLBVH_WT_ANY(zero & active)) {
    edge_u = CLBVH_WT_SELECT(edge_u, CLBVH_WT_NAME(difference_of_products)(cx, by, cy, bx), zero);
    edge_v = CLBVH_WT_SELECT(edge_v, CLBVH_WT_NAME(difference_of_products)(ax, cy, ay, cx), zero);
    edge_w = CLBVH_WT_SELECT(edge_w, CLBVH_WT_NAME(difference_of_products)(bx, ay, by, ax), zero);
  }

  // 4. Mixed signs: outside. 5. The determinant: zero when seen edge-on or degenerate.
  const M negative = (edge_u < 0.0f) | (edge_v < 0.0f) | (edge_w < 0.0f);
  const M positive = (edge_u > 0.0f) | (edge_v > 0.0f) | (edge_w > 0.0f);
  const T uv = edge_u + edge_v;
  const T det = uv + edge_w;
  M hit = active & ((negative & positive) == 0) & (det != 0.0f);
  if (!CLBVH_WT_ANY(hit)) return hit;

  // 6. Scaled distance.
  const T sz_az = sz * az;
  const T sz_bz = sz * bz;
  const T sz_cz = sz * cz;
  const T ua = edge_u * sz_az;
  const T vb = edge_v * sz_bz;
  const T wc = edge_w * sz_cz;
  const T uavb = ua + vb;
  const T scaled_t = uavb + wc;

  // 7. Distance, range checked with both ends included.
  const T hit_t = CLBVH_WT_DIV(scaled_t, det);
  hit = hit & (tmin <= hit_t) & (hit_t <= tmax);
  if (!CLBVH_WT_ANY(hit)) return hit;

  // 8. Barycentric weights of b and c; +0 for a zero, which a compiler that does not keep
  // signed zeros may flip.
  *t = CLBVH_WT_PLUS_ZERO(hit_t);
  *u = CLBVH_WT_PLUS_ZERO(CLBVH_WT_DIV(edge_v, det));
  *v = CLBVH_WT_PLUS_ZERO(CLBVH_WT_DIV(edge_w, det));
  return hit;
}

#undef T
#undef M
#undef CLBVH_WT_T
#undef CLBVH_WT_M
#undef CLBVH_WT_NAME
#undef CLBVH_WT_SELECT
#undef CLBVH_WT_ANY
#undef CLBVH_WT_DIV
#undef CLBVH_WT_PLUS_ZERO
