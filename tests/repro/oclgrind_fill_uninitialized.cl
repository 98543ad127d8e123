// Oclgrind 21.10 (Debian 12): memory filled by clEnqueueFillBuffer counts as never written for
// its uninitialised-value checker. Run with FILL=1 (run_kernel then fills `out` with all ones
// by clEnqueueFillBuffer instead of copying zeros from the host):
//   FILL=1 oclgrind --uninitialized ./run_kernel oclgrind_fill_uninitialized.cl Oclgrind 2 2 1
// reports "Uninitialized value written" at the atomic_xchg (whose old value it blames) and at
// the store of that old value; without FILL=1 nothing is reported. clbvh fills through
// ContextImpl::fill, which writes from the host on Oclgrind instead.
__kernel void k(__global uint* out, uint n) {
  if (get_global_id(0) != 0) return;
  const uint old = atomic_xchg(&out[0], n);
  out[1] = old;
}
