// The top levels of HLBVH over the clusters (Pantaleoni & Luebke 2010, section 4; the work
// queues of Garanzha, Pantaleoni & McAllister 2011, "Simpler and Faster HLBVH with Work Queues",
// section 3) by binned SAH (Wald 2007, "On fast Construction of SAH-based Bounding Volume
// Hierarchies", section 3): one work-group's levels and then each remaining task's subtree by
// one work-item (hlbvh_top_group, hlbvh_top_subtrees), or one kernel launch per level of the
// top tree (hlbvh_init, hlbvh_split). Small ranges are finished by a full SAH sweep
// (hlbvh_sweep.h). Writes the links of the top tree; build/hlbvh_finish.cl then fills its
// nodes bottom-up.

#include "hlbvh.h"
#include "hlbvh_sweep.h"
#include "shared.h"

// The clusters in Morton order into entries and the root task (all of them, with their
// centroid box) into tasks[0], by one work-group of any size; status words zeroed. scratch: 6
// floats per work-item of local memory. (hlbvh_init, hlbvh_top_group.)
inline void init_top(__global const HlbvhCluster* clusters, uint count, __global TopEntry* entries,
                     __global HlbvhTask* tasks, __global uint* status, __local float* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  for (uint j = lid; j < count; j += size) {
    const float3 box_lo = vload3(0, clusters[j].lo);
    const float3 box_hi = vload3(0, clusters[j].hi);
    TopEntry e;
    vstore3(box_lo, 0, e.lo);
    vstore3(box_hi, 0, e.hi);
    e.id = j;
    e.unused = 0;
    entries[j] = e;
    const float3 c = box_lo * 0.5f + box_hi * 0.5f;
    lo = fmin(lo, c);
    hi = fmax(hi, c);
  }
  vstore3(lo, 2 * lid, scratch);
  vstore3(hi, 2 * lid + 1, scratch);
  barrier(CLK_LOCAL_MEM_FENCE);
  if (lid == 0) {
    for (uint w = 1; w < size; ++w) {
      lo = fmin(lo, vload3(2 * w, scratch));
      hi = fmax(hi, vload3(2 * w + 1, scratch));
    }
    HlbvhTask root;
    root.begin = 0;
    root.end = count;
    root.parent = CLBVH_INVALID;
    root.side = 0;
    vstore3(lo, 0, root.lo);
    vstore3(hi, 0, root.hi);
    tasks[0] = root;
    status[0] = 0;
    status[1] = 0;
  }
}

// hlbvh_init
// Index space: one work-group of any size.
// In:  [0] clusters (C records from apetrei_build), [1] C >= 2
// Out: [2] entries: the clusters in Morton order with their boxes; [3] tasks: task 0, all
//      clusters, with their centroid box; [4] counts: level 0 has 1 task, level 1 none yet;
//      [5] status: both words 0. [6] scratch: 6 floats per work-item of local memory.
__kernel void hlbvh_init(__global const HlbvhCluster* clusters, uint count,
                         __global TopEntry* entries, __global HlbvhTask* tasks,
                         __global uint* counts, __global uint* status, __local float* scratch) {
  init_top(clusters, count, entries, tasks, status, scratch);
  if (get_local_id(0) == 0) {
    LEVEL_COUNT(counts, 0) = 1;
    LEVEL_COUNT(counts, 1) = 0;
  }
}

// Bins, splits and partitions one task (see hlbvh_split): writes the task's range of
// entries_out and returns the size of the left part; side_lo/side_hi get the centroid boxes
// of both parts. Boxes here are finite (validated meshes) and empty ones start at +-FLT_MAX,
// so min/max do; fmin/fmax would add NaN handling that costs binning time on PoCL
// (docs/DECISIONS.md).
inline uint split_task(const HlbvhTask task, uint bins, __global const TopEntry* entries_in,
                       __global TopEntry* entries_out, __global const SceneBounds* bounds,
                       __global uint* status, float3* side_lo, float3* side_hi) {
  const float area_unit = area_scale(bounds);
  const uint m = task.end - task.begin;
  const uint nb = min(min(bins, (uint)CLBVH_HLBVH_MAX_BINS), m);
  const float3 clo = vload3(0, task.lo);
  const float3 ext = vload3(0, task.hi) - clo;
  // An axis whose centroids all coincide has scale 0 and is not binned.
  float scale[3];
  for (uint a = 0; a < 3; ++a) {
    const float e = axis_of(ext, a);
    scale[a] = e > 0.0f ? fmin(clbvh_div((float)nb * 0.99999f, e), FLT_MAX) : 0.0f;
  }

  // Bin the clusters on all three axes.
  uint bin_count[3 * CLBVH_HLBVH_MAX_BINS];
  float3 bin_lo[3 * CLBVH_HLBVH_MAX_BINS];
  float3 bin_hi[3 * CLBVH_HLBVH_MAX_BINS];
  for (uint a = 0; a < 3; ++a) {
    for (uint b = a * CLBVH_HLBVH_MAX_BINS; b < a * CLBVH_HLBVH_MAX_BINS + nb; ++b) {
      bin_count[b] = 0;
      bin_lo[b] = (float3)(FLT_MAX);
      bin_hi[b] = (float3)(-FLT_MAX);
    }
  }
  // The three axes' bins in one vector step, lane by lane the operations of bin_of (the
  // partition below bins with bin_of itself). An axis of scale 0 puts everything in its bin
  // 0, which the sweep skips.
  const float3 scale3 = (float3)(scale[0], scale[1], scale[2]);
  for (uint p = task.begin; p < task.end; ++p) {
    const float3 lo = vload3(0, entries_in[p].lo);
    const float3 hi = vload3(0, entries_in[p].hi);
    const float3 center = lo * 0.5f + hi * 0.5f;
    const uint3 bin = min(convert_uint3_sat_rtz((center - clo) * scale3), (uint3)(nb - 1)) +
                      (uint3)(0, CLBVH_HLBVH_MAX_BINS, 2 * CLBVH_HLBVH_MAX_BINS);
    bin_count[bin.x] += 1;
    bin_lo[bin.x] = min(bin_lo[bin.x], lo);
    bin_hi[bin.x] = max(bin_hi[bin.x], hi);
    bin_count[bin.y] += 1;
    bin_lo[bin.y] = min(bin_lo[bin.y], lo);
    bin_hi[bin.y] = max(bin_hi[bin.y], hi);
    bin_count[bin.z] += 1;
    bin_lo[bin.z] = min(bin_lo[bin.z], lo);
    bin_hi[bin.z] = max(bin_hi[bin.z], hi);
  }

  // The cheapest split plane: sweep each axis from the right, then from the left, stopping
  // only at non-empty bins (a plane next to an empty bin makes the same partition as the
  // plane before it). Ties keep the first (lowest axis, lowest plane), so the tree is
  // deterministic. Plane p puts bins < p on the left.
  float best_cost = INFINITY;
  uint best_axis = 3;  // 3: no plane separates the centroids
  uint best_plane = 0;
  uint best_left = 0;
  for (uint a = 0; a < 3; ++a) {
    if (scale[a] == 0.0f) continue;
    float right_area[CLBVH_HLBVH_MAX_BINS];
    uint right_count[CLBVH_HLBVH_MAX_BINS];
    float3 lo = (float3)(FLT_MAX);
    float3 hi = (float3)(-FLT_MAX);
    uint count = 0;
    for (uint b = nb; b-- > 0;) {
      const uint k = a * CLBVH_HLBVH_MAX_BINS + b;
      if (bin_count[k] == 0) continue;
      lo = min(lo, bin_lo[k]);
      hi = max(hi, bin_hi[k]);
      count += bin_count[k];
      right_area[b] = box_area(lo, hi, area_unit);
      right_count[b] = count;
    }
    lo = (float3)(FLT_MAX);
    hi = (float3)(-FLT_MAX);
    count = 0;
    for (uint b = 0; b < nb; ++b) {
      const uint k = a * CLBVH_HLBVH_MAX_BINS + b;
      if (bin_count[k] == 0) continue;
      if (count > 0) {
        const float cost =
            box_area(lo, hi, area_unit) * (float)count + right_area[b] * (float)right_count[b];
        if (cost < best_cost) {
          best_cost = cost;
          best_axis = a;
          best_plane = b;
          best_left = count;
        }
      }
      lo = min(lo, bin_lo[k]);
      hi = max(hi, bin_hi[k]);
      count += bin_count[k];
    }
  }
  uint nl = best_axis < 3 ? best_left : m / 2;

  // Stable partition into entries_out, with the centroid boxes of both sides for their tasks.
  uint next[2] = {task.begin, task.begin + nl};
  side_lo[0] = side_lo[1] = (float3)(FLT_MAX);
  side_hi[0] = side_hi[1] = (float3)(-FLT_MAX);
  for (uint p = task.begin; p < task.end; ++p) {
    const float3 center = entry_center(&entries_in[p]);
    const uint side = best_axis < 3 ? (bin_of(axis_of(center, best_axis), axis_of(clo, best_axis),
                                              scale[best_axis], nb) >= best_plane)
                                    : (p - task.begin >= nl);
    entries_out[next[side]++] = entries_in[p];
    side_lo[side] = min(side_lo[side], center);
    side_hi[side] = max(side_hi[side], center);
  }
  if (next[0] != task.begin + nl || next[1] != task.end) {
    // Binning and partition disagree (a bug): report it, and keep the tree sound by splitting
    // at the object median instead.
    atomic_or(status, CLBVH_STATUS_HLBVH_PARTITION);
    nl = m / 2;
    for (uint side = 0; side < 2; ++side) {
      side_lo[side] = (float3)(FLT_MAX);
      side_hi[side] = (float3)(-FLT_MAX);
    }
    for (uint p = task.begin; p < task.end; ++p) {
      const float3 center = entry_center(&entries_in[p]);
      const uint side = p - task.begin >= nl;
      entries_out[p] = entries_in[p];
      side_lo[side] = min(side_lo[side], center);
      side_hi[side] = max(side_hi[side], center);
    }
  }

  return nl;
}

// Ranges of at most this many clusters are finished by the work-item that makes them: an exact
// SAH sweep over the sorted centroids (no bins to clear), no further tasks and launches.
#define SMALL_RANGE CLBVH_HLBVH_SMALL_RANGE

// Builds the top-level subtree over entries [begin, end) (2 <= end - begin <= SMALL_RANGE) in
// place, below split `parent` on `side`: the cost of split_task evaluated at every plane
// between distinct centroids of each axis (ties keep the lowest axis and plane; where no plane
// separates the centroids, the median of the axis-0 order). Writes the links of its splits
// and clusters and reorders the range into the subtree's cluster order.
inline void finish_small(uint begin, uint end, uint parent, uint side, __global TopEntry* entries,
                         __global uint2* cluster_link, __global uint2* top_link, float area_unit) {
  const uint k = end - begin;
  TopEntry e[SMALL_RANGE];
  float3 blo[SMALL_RANGE];
  float3 bhi[SMALL_RANGE];
  float3 slo[SMALL_RANGE];
  float3 shi[SMALL_RANGE];
  float4 center[SMALL_RANGE];
  for (uint i = 0; i < k; ++i) {
    e[i] = entries[begin + i];
    blo[i] = vload3(0, e[i].lo);
    bhi[i] = vload3(0, e[i].hi);
    center[i] = (float4)(entry_center(&entries[begin + i]), 0.0f);
    slo[i] = blo[i] * area_unit;
    shi[i] = bhi[i] * area_unit;
  }
  uchar sorted[3][SAH_SMALL];
  uchar rank_of[3][SAH_SMALL];
  uchar out[SMALL_RANGE];  // the entry at each position of the subtree's order
  sweep_rank(center, k, sorted, rank_of);
  float4 right_area[SMALL_RANGE];
  SweepNode stack[SWEEP_PENDING];
  stack[0].mask[0] = stack[0].mask[1] = stack[0].mask[2] = (1ul << k) - 1ul;
  stack[0].parent = parent;
  stack[0].begin = 0;
  stack[0].side = (uchar)side;
  uint top = 1;
  while (top > 0) {
    const SweepNode node = stack[--top];
    const ulong mask0 = node.mask[0];
    const ulong mask1 = node.mask[1];
    const ulong mask2 = node.mask[2];
    const uint m = (uint)popcount(mask0);
    uint nl = 0;
    float cost = 0.0f;
    float node_area = 0.0f;
    uint axis = sweep_split(mask0, mask1, mask2, m, sorted, slo, shi, center, true, right_area, &nl,
                            &cost, &node_area);
    if (axis == 3) axis = 0;  // no plane separates the centroids: the median of axis 0
    ulong left_mask[3];
    float3 side_lo[2];
    float3 side_hi[2];
    sweep_partition(axis == 0 ? mask0 : (axis == 1 ? mask1 : mask2), m, axis, nl, sorted, rank_of,
                    blo, bhi, left_mask, side_lo, side_hi);
    const uint s = begin + node.begin + nl - 1;
    top_link[s] = (uint2)(node.parent, node.side);
    ulong side_mask[2][3];
    sweep_sides(&node, left_mask, side_mask);
    const uint child_begin[2] = {node.begin, node.begin + nl};
    const uint child_size[2] = {nl, m - nl};
    for (uint c = 0; c < 2; ++c) {
      if (child_size[c] != 1) continue;
      const uint q = sorted[0][lowest_bit(side_mask[c][0])];
      out[child_begin[c]] = (uchar)q;
      cluster_link[e[q].id] = (uint2)(s, c);
    }
    sweep_push(stack, &top, &node, side_mask, nl, m, s);
  }
  for (uint i = 0; i < k; ++i) entries[begin + i] = e[out[i]];
}

// The children of a task that split_task split nl clusters from the left: this node is split
// s; a side of one cluster links the cluster here, a side of up to SMALL_RANGE clusters gets
// its whole subtree here, a larger one becomes a task (in children, left first). Returns how
// many tasks it made (child_tasks). (hlbvh_split, hlbvh_top_group, hlbvh_top_subtrees.)
inline uint emit_children(const HlbvhTask task, uint nl, const float3* side_lo,
                          const float3* side_hi, __global TopEntry* entries_out,
                          HlbvhTask* children, __global uint2* cluster_link,
                          __global uint2* top_link, __global const SceneBounds* bounds) {
  uint made = 0;
  const uint s = task.begin + nl - 1;
  top_link[s] = (uint2)(task.parent, task.side);
  const uint child_begin[2] = {task.begin, task.begin + nl};
  const uint child_end[2] = {task.begin + nl, task.end};
  for (uint side = 0; side < 2; ++side) {
    const uint child_size = child_end[side] - child_begin[side];
    if (child_size == 1) {
      cluster_link[entries_out[child_begin[side]].id] = (uint2)(s, side);
    } else if (child_size <= SMALL_RANGE) {
      finish_small(child_begin[side], child_end[side], s, side, entries_out, cluster_link, top_link,
                   area_scale(bounds));
    } else {
      HlbvhTask child;
      child.begin = child_begin[side];
      child.end = child_end[side];
      child.parent = s;
      child.side = side;
      vstore3(side_lo[side], 0, child.lo);
      vstore3(side_hi[side], 0, child.hi);
      children[made++] = child;
    }
  }
  return made;
}

// How many tasks of the next level a task that splits nl clusters from the left makes.
inline uint child_tasks(const HlbvhTask task, uint nl) {
  return (nl > SMALL_RANGE) + (task.end - task.begin - nl > SMALL_RANGE);
}

// hlbvh_split
// Index space: at least counts[level] work-items (any local size), one per task of this level
// of the top tree; the others only take part in the group's slot count. Work-groups share
// nothing but the atomic counter that hands out the next level's queue slots, and nothing read
// here was written in this launch (a kernel boundary orders the levels).
// One task is binned, split and partitioned serially by its work-item: binned SAH over the
// task's cluster centroids (Wald 2007, "On fast Construction of SAH-based Bounding Volume
// Hierarchies"), min(bins, m) bins per axis for m clusters, cost A_L N_L + A_R N_R with N the
// cluster counts (the clusters' own costs are fixed; what the top tree adds is one node area
// per cluster merge); when every axis has all centroids in one bin, the object median of the
// range (kept in Morton order by the stable partition) instead.
// In:  [0] level, [1] bins (2..CLBVH_HLBVH_MAX_BINS), [2] entries_in (the cluster order as
//      the previous level left it), [4] tasks_in, [6] counts (this level's task count),
//      [9] bounds (the unit of the areas)
// Out: [3] entries_out (each task's range partitioned, left part first), [5] tasks_out (the
//      next level's, counted in [6]; the count after that is zeroed), [7] cluster_link (parent
//      split and side of a cluster that is a child here), [8] top_link (parent split and side
//      of each split made here, CLBVH_INVALID for the root), [10] status: CLBVH_STATUS_HLBVH_*.
//      [11] scratch: local size + 1 uints of local memory.
__kernel void hlbvh_split(uint level, uint bins, __global const TopEntry* entries_in,
                          __global TopEntry* entries_out, __global const HlbvhTask* tasks_in,
                          __global HlbvhTask* tasks_out, __global uint* counts,
                          __global uint2* cluster_link, __global uint2* top_link,
                          __global const SceneBounds* bounds, __global uint* status,
                          __local uint* scratch) {
  const uint t = get_global_id(0);
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  if (t == 0) LEVEL_COUNT(counts, level + 2) = 0;  // the launch after next counts there
  const bool active = t < LEVEL_COUNT(counts, level);
  HlbvhTask task;
  uint nl = 0;
  uint new_tasks = 0;
  float3 side_lo[2];
  float3 side_hi[2];
  if (active) {
    task = tasks_in[t];
    nl = split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
    new_tasks = child_tasks(task, nl);
  }

  // Queue slots for the next level: one atomic per work-group and contiguous slots for each
  // group (on a CPU, contended atomics and two cores writing the same lines of the queue cost
  // as much as the binning itself).
  scratch[lid] = new_tasks;
  barrier(CLK_LOCAL_MEM_FENCE);
  if (lid == 0) {
    uint sum = 0;
    for (uint w = 0; w < size; ++w) {
      const uint k = scratch[w];
      scratch[w] = sum;
      sum += k;
    }
    scratch[size] = sum > 0 ? atomic_add(&LEVEL_COUNT(counts, level + 1), sum) : 0;
  }
  barrier(CLK_LOCAL_MEM_FENCE);
  if (!active) return;
  HlbvhTask children[2];
  const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children, cluster_link,
                                  top_link, bounds);
  const uint slot = scratch[size] + scratch[lid];
  for (uint c = 0; c < made; ++c) tasks_out[slot + c] = children[c];
}

// hlbvh_top_group
// Index space: one work-group of any size. The top levels of few clusters without a launch
// per level (lib/hlbvh.cpp picks this path): hlbvh_init, then the levels of hlbvh_split, the
// group's work-items taking each level's tasks in turn, until a level has at least `spread`
// tasks; hlbvh_top_subtrees then finishes each of them. The same tree as hlbvh_split's, as
// every task writes only its own range of the entries and its own links.
// In:  [0] clusters, [1] C >= 2, [2] bins, [3] spread >= 1, [10] bounds
// Out: [8] cluster_link, [9] top_link, [11] status (as hlbvh_init and hlbvh_split); [12]
//      queue: queue[0] the tasks left (0: the tree is done), queue[1] their level's parity
//      (their tasks in tasks_b and their entries in entries_b when 1), queue[2] zero.
// Scratch: [4] [5] entries (C each) and [6] [7] tasks (C / 2 each), ping-pong between levels;
//      [13] local memory of 6 floats per work-item.
__kernel void hlbvh_top_group(__global const HlbvhCluster* clusters, uint count, uint bins,
                              uint spread, __global TopEntry* entries_a,
                              __global TopEntry* entries_b, __global HlbvhTask* tasks_a,
                              __global HlbvhTask* tasks_b, __global uint2* cluster_link,
                              __global uint2* top_link, __global const SceneBounds* bounds,
                              __global uint* status, __global uint* queue, __local float* scratch) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  __local uint* next_count = (__local uint*)scratch;
  init_top(clusters, count, entries_a, tasks_a, status, scratch);
  // The next level reads what this work-group's other work-items wrote: a global fence (on a
  // CPU work-items run in sequence and would see it anyway; a GPU's need not).
  barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
  uint tasks = 1;
  uint level = 0;
  for (; tasks > 0 && tasks < spread; ++level) {
    __global const TopEntry* entries_in = level & 1 ? entries_b : entries_a;
    __global TopEntry* entries_out = level & 1 ? entries_a : entries_b;
    __global const HlbvhTask* tasks_in = level & 1 ? tasks_b : tasks_a;
    __global HlbvhTask* tasks_out = level & 1 ? tasks_a : tasks_b;
    if (lid == 0) *next_count = 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint t = lid; t < tasks; t += size) {
      const HlbvhTask task = tasks_in[t];
      float3 side_lo[2];
      float3 side_hi[2];
      const uint nl =
          split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
      HlbvhTask children[2];
      const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children,
                                      cluster_link, top_link, bounds);
      const uint slot = made > 0 ? atomic_add(next_count, made) : 0;
      for (uint c = 0; c < made; ++c) tasks_out[slot + c] = children[c];
    }
    barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
    tasks = *next_count;  // the same for every work-item: the loop's barriers stay uniform
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0) {
    queue[0] = tasks;
    queue[1] = level & 1;
    queue[2] = 0;
  }
}

// Tasks pending in one work-item's depth-first walk of hlbvh_top_subtrees. The walk takes the
// smaller child of each split first and every task holds more than SMALL_RANGE clusters, so
// at most log2(C / SMALL_RANGE) + 1 < 32 tasks pend for C < 2^32.
#define TOP_PENDING 32

// Finishes the subtree of task t of the tasks that hlbvh_top_group left (hlbvh_top_subtrees).
inline void finish_subtree(uint t, uint parity0, uint bins, __global TopEntry* entries_a,
                           __global TopEntry* entries_b, __global const HlbvhTask* tasks_a,
                           __global const HlbvhTask* tasks_b, __global uint2* cluster_link,
                           __global uint2* top_link, __global const SceneBounds* bounds,
                           __global uint* status) {
  HlbvhTask pending[TOP_PENDING];
  uchar parity[TOP_PENDING];  // 1: the task's entries are in entries_b
  parity[0] = (uchar)parity0;
  pending[0] = parity[0] ? tasks_b[t] : tasks_a[t];
  uint top = 1;
  while (top > 0) {
    --top;
    const HlbvhTask task = pending[top];
    const uint p = parity[top];
    __global const TopEntry* entries_in = p ? entries_b : entries_a;
    __global TopEntry* entries_out = p ? entries_a : entries_b;
    float3 side_lo[2];
    float3 side_hi[2];
    const uint nl =
        split_task(task, bins, entries_in, entries_out, bounds, status, side_lo, side_hi);
    HlbvhTask children[2];
    const uint made = emit_children(task, nl, side_lo, side_hi, entries_out, children, cluster_link,
                                    top_link, bounds);
    // The larger child pends below the smaller, which is taken next.
    const uint first =
        made == 2 && children[0].end - children[0].begin < children[1].end - children[1].begin ? 1
                                                                                               : 0;
    for (uint c = 0; c < made; ++c) {
      if (top == TOP_PENDING) {  // not reached (see TOP_PENDING); reported, never overrun
        atomic_or(status, CLBVH_STATUS_HLBVH_PENDING);
        return;
      }
      pending[top] = children[c == 0 ? first : 1 - first];
      parity[top++] = (uchar)(1 - p);
    }
  }
}

// hlbvh_top_subtrees
// Index space: any number of work-items (any local size), each taking the tasks that
// hlbvh_top_group left one by one from the atomic counter queue[2] (zero on entry), so that
// the subtrees spread over the work-items whatever their sizes and however the device hands
// out work-groups (PoCL gives each core a run of neighbouring groups, so one task per
// work-item ran two tasks on one core). Each task's subtree is finished alone, depth first:
// split_task and emit_children as the levels of hlbvh_split, the entries ping-pong by depth (a
// task's range is its own in both arrays). No work-item waits for another.
// In:  [0] bins, [7] bounds, [3] [4] tasks, [9] queue (queue[0] tasks, queue[1] their parity,
//      from hlbvh_top_group)
// In/out: [1] [2] entries, [9] queue[2]. Out: [5] cluster_link, [6] top_link, [8] status.
__kernel void hlbvh_top_subtrees(uint bins, __global TopEntry* entries_a,
                                 __global TopEntry* entries_b, __global const HlbvhTask* tasks_a,
                                 __global const HlbvhTask* tasks_b, __global uint2* cluster_link,
                                 __global uint2* top_link, __global const SceneBounds* bounds,
                                 __global uint* status, __global uint* queue) {
  const uint count = queue[0];
  for (uint t = atomic_inc(&queue[2]); t < count; t = atomic_inc(&queue[2])) {
    finish_subtree(t, queue[1], bins, entries_a, entries_b, tasks_a, tasks_b, cluster_link,
                   top_link, bounds, status);
  }
}
