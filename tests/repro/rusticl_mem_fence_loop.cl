// Mesa Rusticl (llvmpipe, Mesa 22.3.6): mem_fence acts as a work-group barrier.
// Work-item i loops i + 1 times with a mem_fence in the loop, then writes 100 + its trip count.
// Expected out[i] == 101 + i for every i < n. With a work-group larger than llvmpipe's SIMD
// width (8 lanes at 256 bits), e.g. global 16, local 16, n 5, Rusticl leaves out[] = 0 1 2 2 2:
// each work-item stops at the iteration where the first one left the loop, as at a barrier()
// in divergent control flow. barrier(CLK_GLOBAL_MEM_FENCE) in place of the mem_fence gives
// the same output; no mem_fence, or local 8, gives 101 102 103 104 105. PoCL 3.1: correct.
__kernel void k(__global uint* out, uint n) {
  const uint i = get_global_id(0);
  if (i >= n) return;
  uint c = 0;
  while (true) {
    out[i] = c;
    mem_fence(CLK_GLOBAL_MEM_FENCE);
    if (++c > i) break;
  }
  out[i] = 100 + c;
}
