// Work-group prefix sums in local memory (Hillis & Steele 1986, "Data Parallel Algorithms",
// CACM 29(12)), shared by the table scans (build/scan.cl) and the gpu shape of the radix sort
// (build/radix_sort.cl). Any group size.
#ifndef CLBVH_BUILD_GROUP_SCAN_H
#define CLBVH_BUILD_GROUP_SCAN_H

// Exclusive prefix sum of x over the work-group (Hillis-Steele in local memory). Every
// work-item of the group must call it. tmp holds get_local_size(0) uints; *total receives the
// sum over the group. Returns the sum of x over the work-items before this one.
inline uint radix_sort_group_scan(uint x, __local uint* tmp, uint* total) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  tmp[lid] = x;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (uint offset = 1; offset < size; offset <<= 1) {
    const uint add = lid >= offset ? tmp[lid - offset] : 0u;
    barrier(CLK_LOCAL_MEM_FENCE);
    tmp[lid] += add;
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  const uint inclusive = tmp[lid];
  *total = tmp[size - 1];
  barrier(CLK_LOCAL_MEM_FENCE);  // tmp may be reused at once
  return inclusive - x;
}

// In-place exclusive prefix sum of data[0, count) in local memory by the whole work-group:
// each work-item scans one contiguous run of ceil(count / local size) entries. The caller puts a
// barrier between writing data and this call; the result is visible to the group on return.
inline void radix_sort_local_scan(__local uint* data, uint count, __local uint* tmp) {
  const uint size = get_local_size(0);
  const uint run = (count + size - 1) / size;
  const uint begin = min((uint)get_local_id(0) * run, count);
  const uint end = min(begin + run, count);
  uint sum = 0;
  for (uint i = begin; i < end; ++i) sum += data[i];
  uint total;
  uint prefix = radix_sort_group_scan(sum, tmp, &total);
  for (uint i = begin; i < end; ++i) {
    const uint x = data[i];
    data[i] = prefix;
    prefix += x;
  }
  barrier(CLK_LOCAL_MEM_FENCE);
}

#endif  // CLBVH_BUILD_GROUP_SCAN_H
