// Reproducer of Mesa llvmpipe's loop limit (Rusticl and Clover on Mesa 22.3.6, LLVM 15): one
// work-group of 8 items, item 7 loops trips[7] times in its first loop, every item then loops
// 100 times. llvmpipe runs a group's items as the lanes of one loop nest and leaves every loop
// once the group has made 65535 iterations in all, without an error: item 7's first loop stops
// at 65535 and the second loop of every item is cut short. Elsewhere out[2i] = trips[i] and
// out[2i + 1] = 100. Run by tests/portability_test.cpp (Portability.LoopLimitAsReproduced).
__kernel void mesa_loop_limit(__global uint* out, __global const uint* trips, uint salt) {
  const uint i = get_global_id(0);
  uint first = 0;
  for (uint k = 0; k < trips[i]; ++k) first += 1u + (salt & k);
  uint second = 0;
  for (uint k = 0; k < 100u; ++k) second += 1u + (salt & k);
  out[2 * i] = first;
  out[2 * i + 1] = second;
}
