// Exclusive prefix sums of uint tables on the device, key-independent: one work-group for a
// table that fits (radix_sort_scan), else three kernels (segment sums, their scan, the
// segments offset by it). Used for the radix sort's [digit][block] tables (build/radix_sort.cl,
// host/radix_sort.cpp).

#include "group_scan.h"

// radix_sort_scan: exclusive prefix sum of a whole table by one work-group.
// Index space: exactly one work-group, of any size L. Work-item i owns the contiguous run
//   [i * run, (i + 1) * run) with run = ceil(count / L), so it is correct for any count and L.
// Inputs: in[0, count). Outputs: out[i] = in[0] + ... + in[i - 1] (out may equal in).
//   Local: tmp, L uints.
__kernel void radix_sort_scan(__global const uint* in, __global uint* out, uint count,
                              __local uint* tmp) {
  const uint size = get_local_size(0);
  const uint run = (count + size - 1) / size;
  const uint begin = min((uint)get_local_id(0) * run, count);
  const uint end = min(begin + run, count);
  uint sum = 0;
  for (uint i = begin; i < end; ++i) sum += in[i];
  uint total;
  uint prefix = radix_sort_group_scan(sum, tmp, &total);
  for (uint i = begin; i < end; ++i) {
    const uint x = in[i];
    out[i] = prefix;
    prefix += x;
  }
}

// radix_sort_scan_reduce: the sum of each segment of a table (first step of a three-kernel
// scan for tables too big for one work-group).
// Index space: one work-group of L items per segment; group g owns in[g * segment, ...).
// Inputs: in[0, count), segment. Outputs: sums[g] = sum of group g's segment.
// Local: tmp, L uints.
__kernel void radix_sort_scan_reduce(__global const uint* in, uint count, uint segment,
                                     __global uint* sums, __local uint* tmp) {
  const uint begin = get_group_id(0) * segment;
  const uint end = min(begin + segment, count);
  uint sum = 0;
  for (uint i = begin + get_local_id(0); i < end; i += get_local_size(0)) sum += in[i];
  uint total;
  radix_sort_group_scan(sum, tmp, &total);
  if (get_local_id(0) == 0) sums[get_group_id(0)] = total;
}

// radix_sort_scan_apply: the exclusive scan of each segment, offset by the scanned segment sums
// (third step, after radix_sort_scan over the sums).
// Index space: as radix_sort_scan_reduce; each group walks its segment in rounds of L entries.
// Inputs: in[0, count), segment, bases[g] = sum of all segments before g.
// Outputs: out[i] = in[0] + ... + in[i - 1] (out must not equal in). Local: tmp, L uints.
__kernel void radix_sort_scan_apply(__global const uint* in, __global uint* out, uint count,
                                    uint segment, __global const uint* bases, __local uint* tmp) {
  const uint begin = get_group_id(0) * segment;
  const uint end = min(begin + segment, count);
  uint base = bases[get_group_id(0)];
  for (uint round = begin; round < end; round += get_local_size(0)) {
    const uint i = round + get_local_id(0);
    const uint x = i < end ? in[i] : 0u;
    uint total;
    const uint prefix = radix_sort_group_scan(x, tmp, &total);
    if (i < end) out[i] = base + prefix;
    base += total;
  }
}
