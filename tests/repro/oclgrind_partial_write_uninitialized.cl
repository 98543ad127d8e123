// Oclgrind 21.10 (Debian 12): a clEnqueueWriteBuffer of part of a buffer replaces the shadow
// of its uninitialised-value checker for the whole buffer by one as long as the write, from
// offset 0: at an offset the written bytes are lost and everything else reads as never
// written; at offset 0 the rest of the buffer does, and later stores there are not tracked.
// Run with WRITE_AT=1 (run_kernel then writes out[1] = n from the host, 4 bytes at offset 4,
// after creating `out` from zeros with CL_MEM_COPY_HOST_PTR):
//   WRITE_AT=1 oclgrind --uninitialized ./run_kernel oclgrind_partial_write_uninitialized.cl \
//       Oclgrind 4 1 7
// prints 0 7 0 7 but reports "Uninitialized value written to global memory" at the store to
// out[3] (of the value out[1] the host wrote); without WRITE_AT (out[3] = out[1] = 0) nothing
// is reported. clbvh writes whole buffers from offset 0 on Oclgrind (ContextImpl::write, fill).
__kernel void k(__global uint* out, uint n) {
  if (get_global_id(0) != 0) return;
  out[3] = out[1];
}
