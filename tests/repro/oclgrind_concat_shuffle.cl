// Oclgrind 21.10 (Debian 12): its uninitialised-value checker dies of a segmentation fault (in
// Uninitialized::instructionExecuted) on a shufflevector whose mask has an undefined lane: it
// takes the lane for Value::UndefValueVal (11) instead of -1, reads the shadow at lane -1, and
// treats a real lane 11 as undefined. Unoptimised, clang builds (float8)(a, b) of two float4
// as two such shuffles (a widened with four undefined lanes, then b put in); optimised it is
// one shuffle with no undefined lane, and __builtin_shufflevector(a, b, 0, 1, ..., 7) is that
// one shuffle unoptimised too.
//   OCLGRIND_BUILD_OPTIONS=-cl-opt-disable oclgrind --uninitialized ./run_kernel \
//       oclgrind_concat_shuffle.cl Oclgrind 16 16 0     (crashes; expected: sixteen zeros)
//   oclgrind --uninitialized ./run_kernel oclgrind_concat_shuffle.cl Oclgrind 16 16 0   (clean)
// clbvh's intersect_box2 (kernels/common.h) joins its float4 pairs by __builtin_shufflevector.
__kernel void k(__global uint* out, uint n) {
  if (get_global_id(0) != 0) return;
  __global float4* f = (__global float4*)out;
  const float8 v = (float8)(f[0], f[1]);
  vstore8(v, 1, (__global float*)out);
}
