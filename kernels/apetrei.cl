// Apetrei's agglomerative LBVH build (Apetrei 2014, "Fast and Simple Agglomerative LBVH
// Construction"): topology, boxes, SAH cost, SAH subtree collapse and the tree's figures in one
// bottom-up kernel over Morton-sorted primitives.
//
// Numbering: n leaves (sorted positions 0..n-1) and n-1 internal nodes; internal node k splits
// the keys between k and k + 1, so its children cover [l..k] and [k+1..r]. The root is the node
// whose range is [0..n-1]; it is reported in BuildInfo.
//
// Clusters (HLBVH, kernels/hlbvh.cl): with a cluster prefix, a position k whose key differs from
// key k + 1 in the top bits (key >> shift) acts like an end of the array, so no node merges
// across it and each run of equal prefixes becomes its own subtree (the subtree of the full
// radix tree over that run). Node k of such a boundary is never written here: the C - 1
// boundaries are the free slots of the C - 1 top-level nodes. The work-item that completes a
// cluster's root writes the cluster's record instead of going on.

// One child's figures, stored at its parent for the sibling that merges them.
typedef struct ChildAux {
  float cost;   // SAH cost of the child's subtree (not yet divided by the root area)
  uint height;  // internal levels below and including the child (a leaf: 0)
  uint inner;   // reachable internal nodes in the child's subtree
  uint leaves;  // reachable leaves in the child's subtree
} ChildAux;

// Surface area of a box in units of the scene's largest extent (`scale` = 1 / that extent), so
// that scenes of size 1e30 or 1e-30 neither overflow nor underflow; the SAH cost is a ratio of
// areas and the collapse decisions compare costs, so neither depends on the unit.
inline float box_area(float3 lo, float3 hi, float scale) {
  const float3 e = fmax(hi - lo, (float3)(0.0f)) * scale;
  return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
}

inline float area_scale(__global const SceneBounds* bounds) {
  const float3 e = vload3(0, bounds->scene_hi) - vload3(0, bounds->scene_lo);
  const float m = fmax(fmax(e.x, e.y), e.z);
  const float s = m > 0.0f ? 1.0f / m : 1.0f;
  return isinf(s) ? FLT_MAX : s;
}

// The split value between sorted positions k and k + 1: the XOR of the keys extended by the
// position (key << 32 | k), compared lexicographically. A smaller value means a longer common
// prefix. The position tie-break makes every value distinct, so duplicate Morton codes give a
// balanced split instead of a chain.
inline bool delta_less(__global const uint* keys, uint wide, uint a, uint b) {
  if (wide) {
    __global const ulong* keys64 = (__global const ulong*)keys;
    const ulong da = keys64[a] ^ keys64[a + 1];
    const ulong db = keys64[b] ^ keys64[b + 1];
    if (da != db) return da < db;
  } else {
    const uint da = keys[a] ^ keys[a + 1];
    const uint db = keys[b] ^ keys[b + 1];
    if (da != db) return da < db;
  }
  return (a ^ (a + 1)) < (b ^ (b + 1));
}

// Whether sorted position k (k < n - 1) ends a cluster: the prefixes key >> shift of k and
// k + 1 differ. A shift of the code width (30 or 63) leaves no prefix, so no position does.
inline bool cluster_end_at(__global const uint* keys, uint wide, uint shift, uint k) {
  if (wide) {
    __global const ulong* keys64 = (__global const ulong*)keys;
    return (keys64[k] >> shift) != (keys64[k + 1] >> shift);
  }
  return (keys[k] >> shift) != (keys[k + 1] >> shift);
}

// The index of the cluster that starts at sorted position l: the j with first[j] == l, by
// binary search over the cluster starts first[0..count) (ascending, first[0] == 0).
inline uint cluster_index_of(__global const uint* first, uint count, uint l) {
  uint lo = 0;
  uint hi = count - 1;
  while (lo < hi) {
    const uint mid = lo + (hi - lo + 1) / 2;
    if (first[mid] <= l) {
      lo = mid;
    } else {
      hi = mid - 1;
    }
  }
  return lo;
}

inline void store_child(__global BvhChild* slot, float3 lo, float3 hi, uint ref, uint count) {
  vstore3(lo, 0, slot->lo);
  vstore3(hi, 0, slot->hi);
  slot->ref = ref;
  slot->count = count;
}

// apetrei_build
// Index space: n work-items (any local size), one per sorted leaf; n >= 1.
// In:  [0] keys (uint, or ulong when [1] wide != 0), sorted; [2] n; [3] tris: each triangle's
//      vertices in sorted order (morton_gather_triangles); [4] max_leaf: collapse subtrees of
//      at most this many primitives into one leaf where that lowers the SAH cost (<= 1: never);
//      [5] refit: nonzero keeps the collapse decisions already stored in [6] (and in [14] for
//      cluster roots) and only recomputes boxes (same keys and order as the build that made
//      the tree); [10] bounds: the scene box, the unit of the SAH areas; [11] cluster_shift,
//      [12] cluster_first (the first sorted position of each cluster, ascending), [13]
//      cluster_count: with cluster_count >= 2, positions where key >> cluster_shift changes
//      end clusters as described above; cluster_count <= 1 builds the one tree over [0..n-1].
// In/out: [7] flags: n - 1 words, CLBVH_INVALID on entry and again on exit.
// Out: [6] nodes (n - 1), [8] aux (2 per node, scratch), [9] info (root, depth, counts, SAH
//      cost; not written with clusters), [14] clusters (cluster_count records, written only
//      with clusters).
__kernel void apetrei_build(__global const uint* keys, uint wide, uint n,
                            __global const TriVerts* tris, uint max_leaf, uint refit,
                            __global BvhNode* nodes, __global uint* flags, __global ChildAux* aux,
                            __global BuildInfo* info, __global const SceneBounds* bounds,
                            uint cluster_shift, __global const uint* cluster_first,
                            uint cluster_count, __global HlbvhCluster* clusters) {
  const uint i = get_global_id(0);
  if (i >= n) return;
  const float scale = area_scale(bounds);
  const bool clustered = cluster_count > 1;

  // The leaf: its triangle's box and figures.
  const float3 a = vload3(0, tris[i].v);
  const float3 b = vload3(1, tris[i].v);
  const float3 c = vload3(2, tris[i].v);
  float3 lo = fmin(fmin(a, b), c);
  float3 hi = fmax(fmax(a, b), c);
  uint l = i;
  uint r = i;
  uint ref = i;
  uint count = 1;
  ChildAux mine = {box_area(lo, hi, scale), 0u, 0u, 1u};

  while (true) {
    // The ends the node cannot grow past: the array's, and with clusters the cluster's.
    const bool at_left_end =
        l == 0 || (clustered && cluster_end_at(keys, wide, cluster_shift, l - 1));
    const bool at_right_end =
        r == n - 1 || (clustered && cluster_end_at(keys, wide, cluster_shift, r));
    if (at_left_end && at_right_end) break;
    // The parent is the boundary split with the longer common prefix (Apetrei's rule).
    const bool parent_is_right_boundary =
        at_left_end || (!at_right_end && delta_less(keys, wide, r, l - 1));
    const uint parent = parent_is_right_boundary ? r : l - 1;
    const uint side = parent_is_right_boundary ? 0u : 1u;  // we are its left / right child
    store_child(&nodes[parent].child[side], lo, hi, ref, count);
    aux[2 * parent + side] = mine;

    // Publish our child slot before the exchange, so the sibling that arrives second sees it
    // in every work-group of every device (OpenCL 1.2 atomics are relaxed; x86 would hide a
    // missing fence, a GPU's non-coherent L1 would not).
    mem_fence(CLK_GLOBAL_MEM_FENCE);
    // The first arrival stores the range end its sibling lacks and stops; the second gets it.
    const uint other = atomic_xchg(&flags[parent], parent_is_right_boundary ? l : r);
    if (other == CLBVH_INVALID) return;
    // Order the reads of the sibling's slot after the exchange that proved it was written.
    mem_fence(CLK_GLOBAL_MEM_FENCE);
    flags[parent] = CLBVH_INVALID;  // ready for the next build; nobody reads it again now
    if (parent_is_right_boundary) {
      r = other;
    } else {
      l = other;
    }

    // Merge the two children, reading the sibling's slot through volatile pointers so no
    // stale copy is used.
    volatile __global BvhChild* sib = (volatile __global BvhChild*)&nodes[parent].child[1 - side];
    volatile __global ChildAux* sib_aux = (volatile __global ChildAux*)&aux[2 * parent + 1 - side];
    const float3 sib_lo = (float3)(sib->lo[0], sib->lo[1], sib->lo[2]);
    const float3 sib_hi = (float3)(sib->hi[0], sib->hi[1], sib->hi[2]);
    const ChildAux sa = {sib_aux->cost, sib_aux->height, sib_aux->inner, sib_aux->leaves};
    lo = fmin(lo, sib_lo);
    hi = fmax(hi, sib_hi);

    // SAH (cT = cI = 1): keep the node, or collapse its subtree into one leaf where that is
    // no dearer. The left child's cost is added first whatever the arrival order, so the
    // figures are deterministic.
    const ChildAux left = side == 0 ? mine : sa;
    const ChildAux right = side == 0 ? sa : mine;
    const float area = box_area(lo, hi, scale);
    const uint prims = r - l + 1;
    const float inner_cost = area + (left.cost + right.cost);
    const float leaf_cost = area * (float)prims;
    bool collapse;
    if (refit) {
      // The decision of the build: the slot this node fills in its parent says it.
      const bool left_end =
          l == 0 || (clustered && cluster_end_at(keys, wide, cluster_shift, l - 1));
      const bool right_end =
          r == n - 1 || (clustered && cluster_end_at(keys, wide, cluster_shift, r));
      if (!left_end || !right_end) {
        const bool up_right = left_end || (!right_end && delta_less(keys, wide, r, l - 1));
        const uint up = up_right ? r : l - 1;
        collapse = nodes[up].child[up_right ? 0 : 1].count > 0;
      } else if (clustered) {
        collapse = clusters[cluster_index_of(cluster_first, cluster_count, l)].count > 0;
      } else {
        collapse = info->root_count > 0;
      }
    } else {
      collapse = prims <= max_leaf && leaf_cost <= inner_cost;
    }
    if (collapse) {
      ref = l;
      count = prims;
      mine.cost = leaf_cost;
      mine.height = 0;
      mine.inner = 0;
      mine.leaves = 1;
    } else {
      ref = parent;
      count = 0;
      mine.cost = inner_cost;
      mine.height = 1 + max(left.height, right.height);
      mine.inner = 1 + left.inner + right.inner;
      mine.leaves = left.leaves + right.leaves;
    }
  }

  if (clustered) {
    // The work-item that completed a cluster's root (or a one-primitive cluster's leaf).
    __global HlbvhCluster* record = &clusters[cluster_index_of(cluster_first, cluster_count, l)];
    vstore3(lo, 0, record->lo);
    vstore3(hi, 0, record->hi);
    record->ref = ref;
    record->count = count;
    record->cost = mine.cost;
    record->height = mine.height;
    record->inner = mine.inner;
    record->leaves = mine.leaves;
    return;
  }

  // Only the work-item that completed the root gets here (or the single leaf when n == 1).
  info->root = ref;
  info->root_count = count;
  info->depth = mine.height;
  info->inner_nodes = mine.inner;
  info->leaves = mine.leaves;
  vstore3(lo, 0, info->root_lo);
  vstore3(hi, 0, info->root_hi);
  const float root_area = box_area(lo, hi, scale);
  info->sah_cost = root_area > 0.0f ? mine.cost / root_area : (float)mine.leaves;
  info->status = 0;
}
