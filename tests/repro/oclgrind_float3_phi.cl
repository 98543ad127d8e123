// Oclgrind 21.10 (Debian 12): its uninitialised-value checker dies of a segmentation fault
// (in Uninitialized::instructionExecuted) on a float3 carried around a loop. The optimised
// build turns `lo` into a phi of <3 x float>; float and float4 run clean, and so does the same
// kernel built with -cl-opt-disable (the value then lives in memory, no phi).
//   oclgrind --uninitialized ./run_kernel oclgrind_float3_phi.cl Oclgrind 1 1 3   (crashes)
//   OCLGRIND_BUILD_OPTIONS=-cl-opt-disable oclgrind --uninitialized ./run_kernel \
//       oclgrind_float3_phi.cl Oclgrind 1 1 3                                       (clean)
__kernel void k(__global uint* out, uint n) {
  __global float* f = (__global float*)out;
  float3 lo = (float3)(INFINITY);
  for (uint i = 0; i < n; ++i) lo = min(lo, vload3(i, f));
  vstore3(lo, 3, f);
}
