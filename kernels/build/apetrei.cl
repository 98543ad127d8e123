// Apetrei's agglomerative LBVH build (Apetrei 2014, "Fast and Simple Agglomerative LBVH
// Construction"): topology, boxes, SAH cost, SAH subtree collapse and the tree's figures in one
// bottom-up kernel over Morton-sorted primitives.
//
// Numbering: n leaves (sorted positions 0..n-1) and n-1 internal nodes; internal node k splits
// the keys between k and k + 1, so its children cover [l..k] and [k+1..r]. The root is the node
// whose range is [0..n-1]; it is reported in BuildInfo.
//
// Clusters (HLBVH, build/hlbvh_clusters.cl): with a cluster prefix, a position k whose key differs
// from key k + 1 in the top bits (key >> shift) acts like an end of the array, so no node merges
// across it and each run of equal prefixes becomes its own subtree (the subtree of the full
// radix tree over that run). Node k of such a boundary is never written here: the C - 1
// boundaries are the free slots of the C - 1 top-level nodes. The work-item that completes a
// cluster's root writes the cluster's record instead of going on.

#include "handshake.h"
#include "shared.h"

// One child's figures, stored at its parent for the sibling that merges them.
typedef struct ChildAux {
  float cost;   // SAH cost of the child's subtree (not yet divided by the root area)
  uint height;  // internal levels below and including the child (a leaf: 0)
  uint inner;   // reachable internal nodes in the child's subtree
  uint leaves;  // reachable leaves in the child's subtree
} ChildAux;

// Boxes here use min/max, not fmin/fmax: the vertices are finite (validate), so the NaN
// handling of fmin/fmax would only cost time.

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

// A node on its way up: its box, its sorted range [l, r], its reference in its parent
// (BvhChild ref and count) and its figures.
typedef struct ApetreiNode {
  float3 lo, hi;
  uint l, r, ref, count;
  ChildAux aux;
} ApetreiNode;

// A child's words in its mailbox (handshake.h, mail_put): box, SAH cost and figures.
#define APETREI_MAIL_WORDS 10u

// The fenced form (handshake.h) leaves the box out: the sibling reads it from the child slot in
// the parent node, stored before the same fence.
CLBVH_INLINE void mail_put_child(__global uint* box, const ApetreiNode* node) {
#if !CLBVH_FENCED_HANDSHAKE
  mail_put(box, 0, as_uint(node->lo.x));
  mail_put(box, 1, as_uint(node->lo.y));
  mail_put(box, 2, as_uint(node->lo.z));
  mail_put(box, 3, as_uint(node->hi.x));
  mail_put(box, 4, as_uint(node->hi.y));
  mail_put(box, 5, as_uint(node->hi.z));
#endif
  mail_put(box, 6, as_uint(node->aux.cost));
  mail_put(box, 7, node->aux.height);
  mail_put(box, 8, node->aux.inner);
  mail_put(box, 9, node->aux.leaves);
}

CLBVH_INLINE void mail_take_child(__global uint* box, __global const BvhChild* slot, float3* lo,
                                  float3* hi, ChildAux* a) {
#if CLBVH_FENCED_HANDSHAKE
  volatile __global const BvhChild* sib = (volatile __global const BvhChild*)slot;
  *lo = (float3)(sib->lo[0], sib->lo[1], sib->lo[2]);
  *hi = (float3)(sib->hi[0], sib->hi[1], sib->hi[2]);
#else
  *lo = (float3)(as_float(mail_take(box, 0)), as_float(mail_take(box, 1)),
                 as_float(mail_take(box, 2)));
  *hi = (float3)(as_float(mail_take(box, 3)), as_float(mail_take(box, 4)),
                 as_float(mail_take(box, 5)));
#endif
  a->cost = as_float(mail_take(box, 6));
  a->height = mail_take(box, 7);
  a->inner = mail_take(box, 8);
  a->leaves = mail_take(box, 9);
}

// Merges two sibling nodes into their parent, internal node `parent` with range [l, r] and box
// [lo, hi]: the SAH decision (cT = cI = 1) to keep the node or to collapse its subtree into
// one leaf where that is no dearer, or in a refit the decision the build stored. The left
// child's cost is added first whatever the arrival order, so the figures are deterministic.
// Written through `m` rather than returned, as make_trace_ray in trace/ray.h (Oclgrind).
CLBVH_INLINE void apetrei_merge(ChildAux left, ChildAux right, uint parent, uint l, uint r,
                                float3 lo, float3 hi, float scale, __global const uint* keys,
                                uint wide, uint n, uint max_leaf, uint leaf_lanes, uint refit,
                                __global const BvhNode* nodes, __global const BuildInfo* info,
                                bool clustered, uint cluster_shift,
                                __global const uint* cluster_first, uint cluster_count,
                                __global const HlbvhCluster* clusters, ApetreiNode* m) {
  m->lo = lo;
  m->hi = hi;
  m->l = l;
  m->r = r;
  const float area = box_area(lo, hi, scale);
  const uint prims = r - l + 1;
  const float inner_cost = area + (left.cost + right.cost);
  const float leaf_cost = leaf_sah_cost(area, prims, leaf_lanes);
  bool collapse;
  if (refit) {
    // The decision of the build: the slot this node fills in its parent says it (this node
    // writes that slot only later, on its own way up).
    const bool left_end = l == 0 || (clustered && cluster_end_at(keys, wide, cluster_shift, l - 1));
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
    m->ref = l;
    m->count = prims;
    m->aux.cost = leaf_cost;
    m->aux.height = 0;
    m->aux.inner = 0;
    m->aux.leaves = 1;
  } else {
    m->ref = parent;
    m->count = 0;
    m->aux.cost = inner_cost;
    m->aux.height = 1 + max(left.height, right.height);
    m->aux.inner = 1 + left.inner + right.inner;
    m->aux.leaves = left.leaves + right.leaves;
  }
}

// Leaves per work-item of apetrei_build (its `chunk`) and so its private stack: at most
// CLBVH_APETREI_MAX_CHUNK on CPU devices, 1 on GPUs (where the stack would cost registers and
// the sweep would serialise what the GPU runs in parallel; the host passes 1 there).
#if CLBVH_GPU
#define APETREI_STACK 1
#else
#define APETREI_STACK CLBVH_APETREI_MAX_CHUNK
#endif

// apetrei_build
// Index space: ceil(n / chunk) work-items (any local size); work-item w owns the sorted leaves
//   [w * chunk, min((w + 1) * chunk, n)); n >= 1, 1 <= chunk <= APETREI_STACK.
// In:  [0] params (ApetreiParams): wide, n, max_leaf: collapse subtrees of at most this many
//      primitives into one leaf where that lowers the SAH cost (<= 1: never); refit: nonzero
//      keeps the collapse decisions already stored in [3] (and in [9] for cluster roots) and
//      only recomputes boxes (same keys and order as the build that made the tree);
//      cluster_shift, cluster_count: with cluster_count >= 2, positions where
//      key >> cluster_shift changes end clusters as described above; cluster_count <= 1 builds
//      the one tree over [0..n-1]; chunk. [1] keys (uint, or ulong when wide != 0), sorted;
//      [2] tris: each triangle's vertices in sorted order (morton_gather_triangles);
//      [7] bounds: the scene box, the unit of the SAH areas; [8] cluster_first (the first
//      sorted position of each cluster, ascending).
// In/out: [4] flags: n - 1 words, CLBVH_INVALID on entry and again on exit; [5] aux: the
//      mailboxes (2 per node, CLBVH_MAIL_WORDS words each; build/handshake.h, mail_put), empty
//      on entry and again on exit.
// Out: [3] nodes (n - 1), [6] info (root, depth, counts, SAH cost; not written with
//      clusters), [9] clusters (cluster_count records, written only with clusters).
//
// Apetrei's rule makes a node's parent the boundary split (l - 1 or r) with the longer common
// prefix; the two children of a node meet there. In the paper every leaf climbs on its own
// and the sibling that arrives second (an atomic exchange on the parent's flag) goes on. Here
// each work-item sweeps its leaves left to right and climbs from each as far as it can without
// waiting, keeping the nodes whose parent is to their right, with the right sibling still to
// come from its own chunk, on a private stack. The stack always holds adjacent ranges, the top
// one ending at the current node's l - 1 (a node is pushed with r = the current leaf; a pop
// gives the left neighbour; l moves left past the stack only through an exchange, which is taken
// only when the stack is empty). So a node whose parent is to its left merges with the stack
// top directly when there is one. Only a node whose sibling may come from another work-item
// takes the paper's exchange: its parent to the left with an empty stack, or to the right past
// the chunk's last leaf; at the end of the sweep the stack's nodes, whose right siblings reach
// into the next chunk, climb the same way. A sibling from the stack is never one another
// work-item can reach: that one would find its own stack empty or adjacent (the same argument),
// and so meets this node only through the exchange. The nodes, their boxes and figures are
// those of the paper's order-free rule, so every chunk gives the same tree bit for bit (the
// exchange's direction of merging never changes which child is left; tests/apetrei_test.cpp
// compares chunks 1 to 128). On PoCL an exchange (a locked instruction on x86) waits for every
// store before it, the child slots just written: with one leaf per work-item that wait was the
// kernel's largest cost, which the sweep mostly avoids. The exchange's data travels through
// the mailboxes of handshake.h (mail_put), atomic words except where the host chose the fenced
// form.
__kernel void apetrei_build(ApetreiParams params, __global const uint* keys,
                            __global const TriVerts* tris, __global BvhNode* nodes,
                            __global uint* flags, __global uint* aux, __global BuildInfo* info,
                            __global const SceneBounds* bounds, __global const uint* cluster_first,
                            __global HlbvhCluster* clusters) {
  const uint wide = params.wide;
  const uint n = params.n;
  const uint max_leaf = params.max_leaf;
  const uint leaf_lanes = params.leaf_lanes;
  const uint refit = params.refit;
  const uint cluster_shift = params.cluster_shift;
  const uint cluster_count = params.cluster_count;
  const uint chunk = params.chunk;
  const ulong first_leaf = (ulong)get_global_id(0) * chunk;
  if (first_leaf >= n) return;
  const uint begin = (uint)first_leaf;
  const uint end = (uint)min(first_leaf + chunk, (ulong)n);
  const float scale = area_scale(bounds);
  const bool clustered = cluster_count > 1;

  ApetreiNode stack[APETREI_STACK];
  uint sp = 0;
  uint next_leaf = begin;
  while (true) {
    // The next leaf of the sweep, else the next node left on the stack.
    const bool sweeping = next_leaf < end;
    ApetreiNode cur;
    if (sweeping) {
      const uint i = next_leaf++;
      const float3 a = vload3(0, tris[i].v);
      const float3 b = vload3(1, tris[i].v);
      const float3 c = vload3(2, tris[i].v);
      cur.lo = min(min(a, b), c);
      cur.hi = max(max(a, b), c);
      cur.l = cur.r = cur.ref = i;
      cur.count = 1;
      cur.aux.cost = box_area(cur.lo, cur.hi, scale);
      cur.aux.height = 0;
      cur.aux.inner = 0;
      cur.aux.leaves = 1;
    } else if (sp > 0) {
      cur = stack[--sp];
    } else {
      break;
    }

    bool root = false;
    while (true) {
      // The ends the node cannot grow past: the array's, and with clusters the cluster's.
      const uint l = cur.l;
      const uint r = cur.r;
      const bool at_left_end =
          l == 0 || (clustered && cluster_end_at(keys, wide, cluster_shift, l - 1));
      const bool at_right_end =
          r == n - 1 || (clustered && cluster_end_at(keys, wide, cluster_shift, r));
      if (at_left_end && at_right_end) {
        root = true;
        break;
      }
      // The parent is the boundary split with the longer common prefix (Apetrei's rule).
      const bool parent_is_right_boundary =
          at_left_end || (!at_right_end && delta_less(keys, wide, r, l - 1));
      const uint parent = parent_is_right_boundary ? r : l - 1;
      if (parent_is_right_boundary && sweeping && r + 1 < end) {
        stack[sp++] = cur;  // its right sibling starts at the next leaf of this sweep
        break;
      }
      ChildAux left, right;
      float3 sib_lo, sib_hi;
      uint new_l = l, new_r = r;
      if (!parent_is_right_boundary && sp > 0) {
        // The left sibling is the stack top: both children are this work-item's.
        const ApetreiNode sib = stack[--sp];
        store_child(&nodes[parent].child[0], sib.lo, sib.hi, sib.ref, sib.count);
        store_child(&nodes[parent].child[1], cur.lo, cur.hi, cur.ref, cur.count);
        sib_lo = sib.lo;
        sib_hi = sib.hi;
        left = sib.aux;
        right = cur.aux;
        new_l = sib.l;
      } else {
        const uint side = parent_is_right_boundary ? 0u : 1u;  // we are its left / right child
        store_child(&nodes[parent].child[side], cur.lo, cur.hi, cur.ref, cur.count);
        __global uint* mine = aux + (2 * parent + side) * CLBVH_MAIL_WORDS;
        mail_put_child(mine, &cur);
        mail_publish();
        // The first arrival stores the range end its sibling lacks and stops; the second gets
        // it.
        const uint other = atomic_xchg(&flags[parent], parent_is_right_boundary ? l : r);
        if (other == CLBVH_INVALID) break;
        flag_reset(&flags[parent]);  // ready for the next build; nobody reads it again now
        mail_acquire();
        mail_clear(mine, APETREI_MAIL_WORDS);
        if (parent_is_right_boundary) {
          new_r = other;
        } else {
          new_l = other;
        }
        ChildAux sa;
        mail_take_child(aux + (2 * parent + 1 - side) * CLBVH_MAIL_WORDS,
                        &nodes[parent].child[1 - side], &sib_lo, &sib_hi, &sa);
        left = side == 0 ? cur.aux : sa;
        right = side == 0 ? sa : cur.aux;
      }
      apetrei_merge(left, right, parent, new_l, new_r, min(cur.lo, sib_lo), max(cur.hi, sib_hi),
                    scale, keys, wide, n, max_leaf, leaf_lanes, refit, nodes, info, clustered, cluster_shift,
                    cluster_first, cluster_count, clusters, &cur);
    }
    if (!root) continue;

    if (clustered) {
      // The work-item that completed a cluster's root (or a one-primitive cluster's leaf).
      __global HlbvhCluster* record =
          &clusters[cluster_index_of(cluster_first, cluster_count, cur.l)];
      vstore3(cur.lo, 0, record->lo);
      vstore3(cur.hi, 0, record->hi);
      record->ref = cur.ref;
      record->count = cur.count;
      record->cost = cur.aux.cost;
      record->height = cur.aux.height;
      record->inner = cur.aux.inner;
      record->leaves = cur.aux.leaves;
      continue;
    }

    // Only the work-item that completed the root gets here (or the single leaf when n == 1).
    info->root = cur.ref;
    info->root_count = cur.count;
    info->depth = cur.aux.height;
    info->inner_nodes = cur.aux.inner;
    info->leaves = cur.aux.leaves;
    vstore3(cur.lo, 0, info->root_lo);
    vstore3(cur.hi, 0, info->root_hi);
    const float root_area = box_area(cur.lo, cur.hi, scale);
    info->sah_cost = root_area > 0.0f ? clbvh_div(cur.aux.cost, root_area) : (float)cur.aux.leaves;
    info->status = 0;
  }
}
