// Stackless traversal with backtracking in constant time (Binder & Keller 2016, "Efficient
// Stackless Hierarchy Traversal on GPUs with Backtracking in Constant Time", HPG 2016) of the
// binary BVH (kernels/types.h), closest hit (trace) and any hit (occluded), and the perfect
// hash it backtracks through, built on the device after each build.
//
// Both live in this one file so that the hash functions exist once: the program gets only
// types.h and common.h prepended, and the builder and the lookup must agree bit for bit.
//
// ---- Traversal state (research/algorithms.md section 5.1) ---------------------------------
//   key:     the current internal node's heap number: a leading 1 (the root's key is 1), then
//            one bit per level from the root down, 0 for a left child and 1 for a right child.
//            The bit is the child's actual side, whichever child is entered first.
//   trail:   bit j set iff the sibling of the node j levels above the current one (j = 0: of
//            the current node itself), i.e. the node (key >> j) ^ 1, is postponed.
//   node:    the current node's index (a descent needs no lookup).
//   pending: the deepest postponed node itself (the next backtracking target) while its box
//            test against the current closest hit is known to pass, else CLBVH_INVALID: set
//            when it is postponed, dropped when a leaf shortens the closest hit (its widened
//            bound, box_tmax) or when backtracking enters it.
// 24 bytes beyond the ray and the closest hit (the stack kernel: 8 + 4 * STACK_SIZE, 264 for
// trees below 64 levels).
//
// A visit is the stack kernel's visit (traverse_stack.cl), operation for operation: test both
// children's boxes against [tmin, closest hit so far] (widened, box_widen_up in common.h);
// intersect the triangles of hit leaf children at once, child 0 first; of the hit internal
// children whose entry is still within the closest hit, go to the nearer (child 0 on a tie):
//   key = key << 1 | side, trail = trail << 1, and when the other one is postponed
//   trail |= 1 and pending = the other one.
// With none to enter, backtrack:
//   while trail != 0: up = ctz(trail); trail = (trail >> up) ^ 1; key = (key >> up) ^ 1;
//     the postponed node is `pending` when cached: enter it, with no read and no test (it was
//     accepted against this very box_tmax, and the box test depends on nothing else). Else
//     it is child (key & 1) of the node with key (key >> 1), from the hash; that child slot
//     holds its box and index. Closest hit: the box is tested again against the current
//     closest hit (the node was accepted against an older one): if it is missed, backtrack
//     on; else enter it. Any hit: enter it (the query's closest hit is its tmax until the
//     first hit ends it, so the re-test would pass).
// Most backtracking goes to the node postponed last (the stack kernel's pop of the entry it
// pushed last), and costs no lookup; a lookup, one or two reads plus the child slot, is needed
// only for a node postponed before a later one was, or after a nearer hit.
// The sequence of useful visits is exactly the stack kernel's (the popped node of the stack
// kernel is the postponed node here), so hits are bit-identical: the re-test only skips a
// subtree whose every box the stack kernel would find missed too (boxes nest, and rounding is
// monotonic, so a child box is never hit where its parent's box is missed).
//
// Measured on PoCL 3.1 (2-core EPYC VM, shared; CPU time, medians of 7 interleaved rounds in
// one process, 384 x 384 camera rays and the shadow and diffuse rays of benchmarks/rays.cpp,
// Apetrei and HLBVH trees of bunny, sponza and sibenik, outside and inside views: 10 pairs),
// stackless / stack speed: primary 1.22-1.35, shadow 1.11-1.26, diffuse 0.98-1.29, where the
// version before (the parent of the deepest postponed node cached, every backtrack re-tested,
// and a look-ahead lookup of the next target's parent after it) gave 0.84-0.97, 0.69-0.80 and
// 0.85-0.97; identical hits. Looking ahead as before, now for the node itself, gained nothing
// (any hit 0.97-0.99 of the speed without, on the five Apetrei views; closest hit, with the
// re-test moved there, 0.91-0.98 on sponza), so there is none.
//
// Depth: a node at internal level L (root 0) has a key of L + 1 bits, so 64-bit keys hold
// trees of up to 64 internal levels; the host runs this kernel only for Stats::depth <= 63
// (lib/stackless.hpp) and falls back to traverse_stack.cl above that.
//
// Lockstep: a lockstep formulation of this kernel (the group steps together, one visit per
// step, three barriers and a local vote per step) was measured on PoCL 3.1 (2-core EPYC VM,
// 512 x 512 primary rays, CPU time of 10 traces, with a hash lookup at every backtrack): 0.77 of
// the stack kernel's speed on bunny and on sponza, where this formulation gave 0.84-0.89 and
// 0.75 in the same session. So one formulation, as traverse_stack.cl has.
//
// Tie rule and miss record: those of traverse_stack.cl (smallest t, then smallest caller
// triangle index; t = +inf, u = v = 0, prim = 0xFFFFFFFF).
//
// ---- The perfect hash (FKS: Fredman, Komlos, Szemeredi 1984, "Storing a Sparse Table with
// O(1) Worst Case Access Time", JACM 31(3)) ------------------------------------------------
// Backtracking looks up only parents of postponed nodes, and a node is postponed only beside
// an internal sibling, so the keys hashed are those of the reachable internal nodes with two
// internal children (k of them; about 0.37 of the internal nodes in the suite's trees, and
// never more than half), each with its node index. h1 puts each key into one of B buckets
// (B = half the internal nodes, rounded up, so k <= B); a bucket of one key keeps the node in
// its head (node, 1): about half the keys. A bucket of s >= 2 keys gets a table of s^2 slots
// (E[sum s^2] < 2k) and a seed, the first in 0, 1, 2, ... whose h2 maps its keys to distinct
// slots (each try succeeds with probability > 1/2), and its head is (table base,
// s | seed << 8). Lookup: heads[h1(key)], then for s >= 2 table[base + h2(key, seed, s^2)]:
// one read, or two dependent ones.
// Construction, all parallel: the keys by a top-down walk split over 2^L work-items
// (traverse_bk_keys), each key put into its bucket by atomic_inc; a three-kernel scan over the
// buckets; the keys scattered into bucket order; one work-item per bucket for its seed. The
// seed found depends only on the set of keys in the bucket, so the table is deterministic.
// A bucket above CLBVH_BK_MAX_BUCKET keys, a seed search that fails, or a table above 4k + 64
// slots makes the host start again from the buckets with another h1 seed.

#ifndef CLBVH_STATS
#define CLBVH_STATS 0
#endif

#if CLBVH_STATS
#define BK_STATS_ARG , __global uint* counters
#define BK_STATS_COUNT(x) (++(x))
#else
#define BK_STATS_ARG
#define BK_STATS_COUNT(x) ((void)0)
#endif

// Seeds tried per bucket before the build gives up on the bucket function (each try succeeds
// with probability > 1/2).
#define BK_SEED_TRIES 256u
// Buckets per work-item of the bucket scan.
#define BK_SCAN_BLOCK 256u

// ---- Hash functions -------------------------------------------------------------------------

// The splitmix64 finaliser (Steele, Lea, Flood 2014): a bijection of ulong with full avalanche.
inline ulong bk_mix64(ulong z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ul;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBul;
  return z ^ (z >> 31);
}

// x * range / 2^32 for the top 32 bits x of a hash: a value in [0, range), without a division.
inline uint bk_reduce(ulong hash, uint range) {
  return (uint)(((hash >> 32) * (ulong)range) >> 32);
}

// h1: the bucket of `key` among `buckets`, under the build's bucket seed.
inline uint bk_bucket(ulong key, uint bucket_seed, uint buckets) {
  return bk_reduce(bk_mix64(key ^ ((ulong)bucket_seed * 0x9E3779B97F4A7C15ul)), buckets);
}

// h2: the slot of `key` in a bucket table of `slots` entries, under the bucket's seed.
inline uint bk_slot(ulong key, uint seed, uint slots) {
  return bk_reduce(bk_mix64(key + (ulong)(seed + 1u) * 0xD1B54A32D192ED03ul), slots);
}

// Where the node of `key` (one of the hashed keys) is stored: a table position, or for a bucket
// of one key the bucket's head itself. Returns the node; *position receives the table
// position, or CLBVH_INVALID for a head.
inline uint bk_find(__global const uint2* heads, __global const uint* table, uint buckets,
                    uint bucket_seed, ulong key, uint* position) {
  const uint2 head = heads[bk_bucket(key, bucket_seed, buckets)];
  const uint size = head.y & 0xFFu;
  if (size == 1) {
    *position = CLBVH_INVALID;
    return head.x;
  }
  *position = head.x + bk_slot(key, head.y >> 8, size * size);
  return table[*position];
}

// The internal node whose key is `key`: one read, or two dependent reads.
inline uint bk_lookup(__global const uint2* heads, __global const uint* table, uint buckets,
                      uint bucket_seed, ulong key) {
  uint position;
  return bk_find(heads, table, buckets, bucket_seed, key, &position);
}

// ---- Hash construction ----------------------------------------------------------------------

// Puts a key into its bucket: the bucket's count is raised, the key's rank in it kept.
inline void bk_insert(ulong key, uint node, uint bucket_seed, uint buckets, __global uint* counts,
                      __global uint* ranks) {
  ranks[node] = atomic_inc(&counts[bk_bucket(key, bucket_seed, buckets)]);
}

// Entries of the private stack of traverse_bk_keys: one per level, and trees deeper than 63
// levels get no hash.
#define BK_KEY_STACK 64

// A node's two child slots: whether each is an internal node, and its index.
typedef struct BkChildren {
  uint ref[2];
  bool inner[2];
} BkChildren;

inline BkChildren bk_children(__global const BvhNode* nodes, uint node) {
  BkChildren c;
  for (uint side = 0; side < 2; ++side) {
    c.ref[side] = nodes[node].child[side].ref;
    c.inner[side] = nodes[node].child[side].count == 0 && c.ref[side] != CLBVH_INVALID;
  }
  return c;
}

// traverse_bk_keys
// Index space: 2^top_levels work-items (any local size). The reachable internal nodes are split
// among them by their path: work-item w follows the path whose sides at levels 0 .. L - 1 are
// the bits of w, most significant first. It owns the node at level d < L on that path when the
// bits of w for levels d .. L - 1 are all 0 (so each such node has one owner), and the whole
// subtree of the node its path reaches at level L, which it walks depth first with a private
// stack. For each node it owns: the key (root 1, children key << 1 | side), and if both
// children are internal, the key goes into its bucket. Only nodes reachable from the root are
// visited, so node slots the tree does not use may hold anything.
// In:  [0] nodes, [1] root (internal), [2] top_levels L, [3] max_up: the most levels an internal
//      node may lie below the root (Stats::depth - 1 <= 62), [5] bucket_seed, [6] buckets.
// Out: [4] keys (ulong per node slot, zeroed by the host: the key of each hashed node),
//      [7] counts (uint per bucket, zeroed by the host: keys per bucket), [8] ranks (uint per
//      hashed node slot: its rank in its bucket), [9] report: reachable += the internal nodes
//      owned; status |= CLBVH_STATUS_BK_TOO_DEEP for a node below max_up levels.
__kernel void traverse_bk_keys(__global const BvhNode* nodes, uint root, uint top_levels,
                               uint max_up, __global ulong* keys, uint bucket_seed, uint buckets,
                               __global uint* counts, __global uint* ranks,
                               __global BkHashReport* report) {
  const uint w = get_global_id(0);
  if (w >= (1u << top_levels)) return;
  uint owned = 0;
  bool too_deep = false;
  uint node = root;
  ulong key = 1;
  // The top levels, along the path of w.
  for (uint d = 0; d < top_levels && node != CLBVH_INVALID; ++d) {
    const BkChildren c = bk_children(nodes, node);
    const uint below = top_levels - d;  // bits of w for levels d .. L - 1
    if ((w & ((1u << below) - 1u)) == 0) {
      ++owned;
      if (c.inner[0] && c.inner[1]) {
        keys[node] = key;
        bk_insert(key, node, bucket_seed, buckets, counts, ranks);
      }
    }
    const uint side = (w >> (below - 1)) & 1u;
    node = c.inner[side] ? c.ref[side] : CLBVH_INVALID;
    key = (key << 1) | side;
  }
  // The subtree below, depth first.
  uint stack_node[BK_KEY_STACK];
  ulong stack_key[BK_KEY_STACK];
  uint sp = 0;
  while (node != CLBVH_INVALID) {
    if (63 - (uint)clz(key) > max_up) {  // the node's level: a tree deeper than reported
      too_deep = true;
      break;
    }
    const BkChildren c = bk_children(nodes, node);
    ++owned;
    if (c.inner[0] && c.inner[1]) {
      keys[node] = key;
      bk_insert(key, node, bucket_seed, buckets, counts, ranks);
      if (sp == BK_KEY_STACK) {
        too_deep = true;
        break;
      }
      stack_node[sp] = c.ref[1];
      stack_key[sp] = (key << 1) | 1ul;
      ++sp;
      node = c.ref[0];
      key <<= 1;
    } else if (c.inner[0] || c.inner[1]) {
      node = c.inner[0] ? c.ref[0] : c.ref[1];
      key = (key << 1) | (c.inner[0] ? 0ul : 1ul);
    } else if (sp > 0) {
      --sp;
      node = stack_node[sp];
      key = stack_key[sp];
    } else {
      node = CLBVH_INVALID;
    }
  }
  if (owned != 0) atomic_add(&report->reachable, owned);
  if (too_deep) atomic_or(&report->status, CLBVH_STATUS_BK_TOO_DEEP);
}

// traverse_bk_bucket
// Index space: node_count work-items, one per node slot. The bucket step of traverse_bk_keys
// again, for another bucket seed after a failed attempt (the keys are kept).
// In:  [0] keys, [1] node_count, [2] bucket_seed, [3] buckets.
// Out: [4] counts (zeroed by the host), [5] ranks.
__kernel void traverse_bk_bucket(__global const ulong* keys, uint node_count, uint bucket_seed,
                                 uint buckets, __global uint* counts, __global uint* ranks) {
  const uint i = get_global_id(0);
  if (i >= node_count) return;
  const ulong key = keys[i];
  if (key != 0) bk_insert(key, i, bucket_seed, buckets, counts, ranks);
}

// What a bucket of s keys adds to the table: s^2 slots, none for one key (kept in the head).
inline ulong bk_slots_of(uint size) { return size < 2 ? 0ul : (ulong)size * (ulong)size; }

// traverse_bk_scan_reduce
// Index space: ceil(buckets / BK_SCAN_BLOCK) work-items, one per block of buckets.
// In:  [0] counts, [1] buckets.
// Out: [2] sums (ulong2 per block: the block's keys and table slots).
__kernel void traverse_bk_scan_reduce(__global const uint* counts, uint buckets,
                                      __global ulong2* sums) {
  const uint block = get_global_id(0);
  const uint begin = block * BK_SCAN_BLOCK;
  if (begin >= buckets) return;
  const uint end = min(begin + BK_SCAN_BLOCK, buckets);
  ulong2 sum = (ulong2)(0ul, 0ul);
  for (uint b = begin; b < end; ++b) {
    const uint size = counts[b];
    sum += (ulong2)((ulong)size, bk_slots_of(size));
  }
  sums[block] = sum;
}

// traverse_bk_scan_top
// Index space: exactly one work-group of any size L (Hillis-Steele over the group); work-item
//   i owns the contiguous run [i * run, (i + 1) * run) of blocks, run = ceil(blocks / L).
// In/out: [0] sums: block sums in, the exclusive prefix sums of the blocks out.
// Out: [2] report: entries (all keys) and table_size (all slots, saturated at 2^32 - 1).
// Local: [3] L ulong2.
__kernel void traverse_bk_scan_top(__global ulong2* sums, uint blocks,
                                   __global BkHashReport* report, __local ulong2* tmp) {
  const uint lid = get_local_id(0);
  const uint size = get_local_size(0);
  const uint run = (blocks + size - 1) / size;
  const uint begin = min(lid * run, blocks);
  const uint end = min(begin + run, blocks);
  ulong2 mine = (ulong2)(0ul, 0ul);
  for (uint k = begin; k < end; ++k) mine += sums[k];
  tmp[lid] = mine;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (uint offset = 1; offset < size; offset <<= 1) {
    const ulong2 add = lid >= offset ? tmp[lid - offset] : (ulong2)(0ul, 0ul);
    barrier(CLK_LOCAL_MEM_FENCE);
    tmp[lid] += add;
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  ulong2 prefix = tmp[lid] - mine;
  for (uint k = begin; k < end; ++k) {
    const ulong2 x = sums[k];
    sums[k] = prefix;
    prefix += x;
  }
  if (lid == size - 1) {
    const ulong2 total = tmp[lid];
    report->entries = (uint)total.x;
    report->table_size = total.y > 0xFFFFFFFFul ? 0xFFFFFFFFu : (uint)total.y;
  }
}

// traverse_bk_scan_apply
// Index space: ceil(buckets / BK_SCAN_BLOCK) work-items, one per block of buckets.
// In:  [0] counts, [1] buckets, [2] sums (scanned by traverse_bk_scan_top).
// Out: [3] heads (uint2 per bucket: table base, size; the seed is added by traverse_bk_seeds),
//      [4] offsets (uint per bucket: first position of its keys in bucket order),
//      [5] report->status |= CLBVH_STATUS_BK_BUCKET_OVERSIZE for a bucket above
//      CLBVH_BK_MAX_BUCKET keys. Bases are meaningful only when report->table_size is below
//      2^32 - 1 (the host checks before going on).
__kernel void traverse_bk_scan_apply(__global const uint* counts, uint buckets,
                                     __global const ulong2* sums, __global uint2* heads,
                                     __global uint* offsets, __global BkHashReport* report) {
  const uint block = get_global_id(0);
  const uint begin = block * BK_SCAN_BLOCK;
  if (begin >= buckets) return;
  const uint end = min(begin + BK_SCAN_BLOCK, buckets);
  ulong2 prefix = sums[block];
  bool oversize = false;
  for (uint b = begin; b < end; ++b) {
    const uint size = counts[b];
    oversize |= size > CLBVH_BK_MAX_BUCKET;
    heads[b] = (uint2)((uint)prefix.y, size);
    offsets[b] = (uint)prefix.x;
    prefix += (ulong2)((ulong)size, bk_slots_of(size));
  }
  if (oversize) atomic_or(&report->status, CLBVH_STATUS_BK_BUCKET_OVERSIZE);
}

// traverse_bk_scatter
// Index space: node_count work-items. Each key moves to its bucket's run.
// In:  [0] keys, [1] ranks, [2] node_count, [3] bucket_seed, [4] buckets, [5] offsets.
// Out: [6] bucket_keys (ulong per key, in bucket order), [7] bucket_nodes (the node of each).
__kernel void traverse_bk_scatter(__global const ulong* keys, __global const uint* ranks,
                                  uint node_count, uint bucket_seed, uint buckets,
                                  __global const uint* offsets, __global ulong* bucket_keys,
                                  __global uint* bucket_nodes) {
  const uint i = get_global_id(0);
  if (i >= node_count) return;
  const ulong key = keys[i];
  if (key == 0) return;
  const uint pos = offsets[bk_bucket(key, bucket_seed, buckets)] + ranks[i];
  bucket_keys[pos] = key;
  bucket_nodes[pos] = i;
}

// traverse_bk_seeds
// Index space: buckets work-items, one per bucket. Tries seeds 0, 1, ... until h2 puts the
// bucket's keys into distinct slots of its s^2-slot table (pairwise check), then writes the
// table and the seed.
// In:  [1] offsets, [2] bucket_keys, [3] bucket_nodes, [4] buckets.
// In/out: [0] heads (the seed is added: (base, size | seed << 8)).
// Out: [5] table (the node of each used slot; the host fills it with CLBVH_INVALID first),
//      [6] report->status |= CLBVH_STATUS_BK_NO_SEED when BK_SEED_TRIES seeds all collide.
__kernel void traverse_bk_seeds(__global uint2* heads, __global const uint* offsets,
                                __global const ulong* bucket_keys,
                                __global const uint* bucket_nodes, uint buckets,
                                __global uint* table, __global BkHashReport* report) {
  const uint b = get_global_id(0);
  if (b >= buckets) return;
  const uint2 head = heads[b];
  const uint size = head.y;
  if (size == 0) return;
  const uint first = offsets[b];
  if (size == 1) {
    heads[b].x = bucket_nodes[first];
    return;
  }
  const uint slots = size * size;
  ulong keys[CLBVH_BK_MAX_BUCKET];
  uint at[CLBVH_BK_MAX_BUCKET];
  for (uint k = 0; k < size; ++k) keys[k] = bucket_keys[first + k];
  for (uint seed = 0; seed < BK_SEED_TRIES; ++seed) {
    bool distinct = true;
    for (uint k = 0; k < size && distinct; ++k) {
      at[k] = bk_slot(keys[k], seed, slots);
      for (uint j = 0; j < k; ++j) distinct &= at[j] != at[k];
    }
    if (distinct) {
      for (uint k = 0; k < size; ++k) table[head.x + at[k]] = bucket_nodes[first + k];
      heads[b].y = size | (seed << 8);
      return;
    }
  }
  atomic_or(&report->status, CLBVH_STATUS_BK_NO_SEED);
}

// traverse_bk_lookup
// Index space: count work-items, one per key (tests and diagnostics).
// In:  [0] keys (each one of the hashed keys), [1] count, [2] heads, [3] table, [4] buckets,
//      [5] bucket_seed.
// Out: [6] found (uint2 per key: the node, and the table position it was read from, or
//      CLBVH_INVALID when it came from the bucket's head).
__kernel void traverse_bk_lookup(__global const ulong* keys, uint count,
                                 __global const uint2* heads, __global const uint* table,
                                 uint buckets, uint bucket_seed, __global uint2* found) {
  const uint i = get_global_id(0);
  if (i >= count) return;
  uint position;
  const uint node = bk_find(heads, table, buckets, bucket_seed, keys[i], &position);
  found[i] = (uint2)(node, position);
}

// ---- Traversal ------------------------------------------------------------------------------

// The traversal state of one ray.
typedef struct BkTraversal {
  float t;         // closest hit so far; starts at the ray's tmax
  float u, v;      // its barycentrics
  uint prim;       // its caller triangle index, CLBVH_INVALID while none
  float box_tmax;  // t widened for the box test (box_widen_up in common.h)
  uint node;       // the internal node to visit next
  uint pending;    // the deepest postponed node while known to pass its test, else CLBVH_INVALID
  ulong key;       // its key (see the top of the file)
  ulong trail;     // postponed siblings, one bit per level above (see the top of the file)
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
  uint tests;   // ray/triangle tests
#endif
} BkTraversal;

// The key -> node hash as the traversal kernels get it.
typedef struct BkHash {
  __global const uint2* heads;
  __global const uint* table;
  uint buckets;
  uint bucket_seed;
} BkHash;

inline void bk_init(BkTraversal* s, float tmax) {
  s->t = tmax;
  s->box_tmax = box_widen_up(tmax);
  s->u = 0.0f;
  s->v = 0.0f;
  s->prim = CLBVH_INVALID;
  s->node = CLBVH_INVALID;
  s->pending = CLBVH_INVALID;
  s->key = 1;
  s->trail = 0;
#if CLBVH_STATS
  s->visits = 0;
  s->tests = 0;
#endif
}

// Tests the triangles at sorted positions first .. first + count - 1, as traverse_stack.cl's
// intersect_leaf. Closest hit: keeps the nearest (tie rule above) and returns false. Any hit:
// returns true at the first hit.
inline bool bk_intersect_leaf(const TraceRay* ray, BkTraversal* s, __global const float* tris,
                              __global const uint* order, uint first, uint count, bool any) {
  for (uint k = 0; k < count; ++k) {
    const uint pos = first + k;
    __global const float* tv = tris + 9 * (size_t)pos;
    const float3 a = vload3(0, tv);
    const float3 b = vload3(1, tv);
    const float3 c = vload3(2, tv);
    float t, u, v;
    BK_STATS_COUNT(s->tests);
    if (intersect_triangle(ray, a, b, c, s->t, &t, &u, &v)) {
      if (any) {
        s->prim = order[pos];
        return true;
      }
      // t <= s->t here, so this is "nearer, or as near with a smaller index".
      const uint prim = order[pos];
      if (t < s->t || prim < s->prim) {
        s->t = t;
        s->box_tmax = box_widen_up(t);
        s->u = u;
        s->v = v;
        s->prim = prim;
      }
    }
  }
  return false;
}

// Backtracking in constant time per postponed node: climbs to the deepest postponed node and
// enters it, or goes on with the next one when it is missed now. Returns false when nothing is
// postponed any more. The deepest one is `pending` when cached (its box test against the
// current closest hit is known to pass: nothing to read or test); else its parent comes from
// the hash and its child slot gives its index, after a re-test of its box against the current
// closest hit (closest hit only: an any-hit query's closest hit is still its tmax, against
// which the node was accepted, so the re-test would pass).
inline bool bk_backtrack(const TraceRay* ray, BkTraversal* s, __global const float4* nodes,
                         const BkHash* hash, bool any) {
  while (s->trail != 0) {
    const uint up = (uint)clbvh_ctz64(s->trail);
    s->trail = (s->trail >> up) ^ 1ul;
    s->key = (s->key >> up) ^ 1ul;
    if (s->pending != CLBVH_INVALID) {
      s->node = s->pending;
      s->pending = CLBVH_INVALID;
      return true;
    }
    const uint parent =
        bk_lookup(hash->heads, hash->table, hash->buckets, hash->bucket_seed, s->key >> 1);
    // The postponed node's child slot in its parent: (lo.xyz, ref), (hi.xyz, count = 0).
    __global const float4* slot = nodes + 4 * (size_t)parent + 2 * (size_t)(s->key & 1ul);
    const float4 lo = slot[0];
    float entry;
    if (any || intersect_box(ray, lo.xyz, slot[1].xyz, ray->box_tmin, s->box_tmax, &entry)) {
      s->node = as_uint(lo.w);
      return true;
    }
  }
  return false;
}

// One visit of internal node s->node (see the top of the file). Returns false when the ray is
// done: nothing postponed is left, or an any-hit was found. Forced inline, and so is bk_start:
// the speed measured at the top of the file needs both (with bk_start left to the compiler it
// was 0.93-1.06 of the version before).
CLBVH_INLINE bool bk_visit(const TraceRay* ray, BkTraversal* s, __global const float4* nodes,
                           __global const float* tris, __global const uint* order, bool any,
                           const BkHash* hash) {
  // BvhChild as float4 pairs: (lo.xyz, ref) and (hi.xyz, count).
  __global const float4* node = nodes + 4 * (size_t)s->node;
  const float4 lo0 = node[0];
  const float4 hi0 = node[1];
  const float4 lo1 = node[2];
  const float4 hi1 = node[3];
  BK_STATS_COUNT(s->visits);
  const uint ref0 = as_uint(lo0.w);
  const uint count0 = as_uint(hi0.w);
  const uint ref1 = as_uint(lo1.w);
  const uint count1 = as_uint(hi1.w);
  float entry0, entry1;
  const bool hit0 = (count0 != 0 || ref0 != CLBVH_INVALID) &&
                    intersect_box(ray, lo0.xyz, hi0.xyz, ray->box_tmin, s->box_tmax, &entry0);
  const bool hit1 = (count1 != 0 || ref1 != CLBVH_INVALID) &&
                    intersect_box(ray, lo1.xyz, hi1.xyz, ray->box_tmin, s->box_tmax, &entry1);

  const bool leaf0 = hit0 && count0 != 0;
  const bool leaf1 = hit1 && count1 != 0;
  if (leaf0 || leaf1) {
    const float box_tmax = s->box_tmax;
    if (leaf0 && bk_intersect_leaf(ray, s, tris, order, ref0, count0, any)) return false;
    if (leaf1 && bk_intersect_leaf(ray, s, tris, order, ref1, count1, any)) return false;
    // A nearer closest hit: the cached postponed node may be missed now, so it is dropped and
    // backtracking re-tests it.
    if (s->box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  }

  // Internal children, re-checked against a closest hit the leaves may just have shortened.
  const bool go0 = hit0 && count0 == 0 && entry0 <= s->box_tmax;
  const bool go1 = hit1 && count1 == 0 && entry1 <= s->box_tmax;
  if (go0 || go1) {
    // Both: the nearer first (child 0 on a tie), the other postponed and cached.
    const bool first1 = go0 && go1 ? entry1 < entry0 : go1;
    s->key = (s->key << 1) | (first1 ? 1ul : 0ul);
    s->trail = (s->trail << 1) | (go0 && go1 ? 1ul : 0ul);
    if (go0 && go1) s->pending = first1 ? ref0 : ref1;
    s->node = first1 ? ref1 : ref0;
    return true;
  }
  return bk_backtrack(ray, s, nodes, hash, any);
}

// Sets up a ray: loads it, tests a leaf root at once. Returns true when internal nodes remain
// to visit (s->node is the root, s->key 1). Forced inline (see bk_visit); the implicit kernels
// below share it, and measured the same speed either way (0.97-1.06, five views).
CLBVH_INLINE bool bk_start(float8 r, TraceRay* ray, BkTraversal* s, __global const float* tris,
                           __global const uint* order, uint root, uint root_count, bool any) {
  bk_init(s, r.s7);
  if (!ray_is_valid(r.s012, r.s3, r.s456, r.s7) || root == CLBVH_INVALID) return false;
  *ray = make_trace_ray(r);
  if (root_count > 0) {
    bk_intersect_leaf(ray, s, tris, order, root, root_count, any);
    return false;
  }
  s->node = root;
  return true;
}

inline void bk_traverse_ray(float8 r, __global const float4* nodes, __global const float* tris,
                            __global const uint* order, uint root, uint root_count, bool any,
                            const BkHash* hash, BkTraversal* s) {
  TraceRay ray;
  if (!bk_start(r, &ray, s, tris, order, root, root_count, any)) return;
  while (bk_visit(&ray, s, nodes, tris, order, any, hash)) {
  }
}

#if CLBVH_STATS
#define BK_WRITE_COUNTERS(i, s) vstore2((uint2)((s).visits, (s).tests), (i), counters)
#else
#define BK_WRITE_COUNTERS(i, s) ((void)0)
#endif

// traverse_bk_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays (float8: origin.xyz, tmin, dir.xyz, tmax; clbvh::Ray), [1] ray_count,
//      [2] nodes (BvhNode as 4 float4 each), [3] tris (TriVerts: 9 floats per sorted
//      position), [4] order (caller triangle index per sorted position), [5] root and
//      [6] root_count (BuildInfo), [7] heads, [8] table, [9] buckets, [10] bucket_seed: the
//      key -> node hash (traverse_bk_seeds; unused when the root is a leaf).
// Out: [11] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [12] counters (CLBVH_STATS
//      only: uint2 node visits, triangle tests per ray).
__kernel void traverse_bk_closest(__global const float8* rays, uint ray_count,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, uint root, uint root_count,
                                  __global const uint2* heads, __global const uint* table,
                                  uint buckets, uint bucket_seed,
                                  __global float4* hits BK_STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, root, root_count, false, &hash, &s);
  hits[i] = s.prim == CLBVH_INVALID ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                                    : (float4)(s.t, s.u, s.v, as_float(s.prim));
  BK_WRITE_COUNTERS(i, s);
}

// traverse_bk_any
// Index space and inputs [0]-[10] as traverse_bk_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [11] occluded (uchar: 1 hit, 0 none), [12] counters as above.
__kernel void traverse_bk_any(__global const float8* rays, uint ray_count,
                              __global const float4* nodes, __global const float* tris,
                              __global const uint* order, uint root, uint root_count,
                              __global const uint2* heads, __global const uint* table, uint buckets,
                              uint bucket_seed, __global uchar* occluded BK_STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, root, root_count, true, &hash, &s);
  occluded[i] = s.prim != CLBVH_INVALID ? 1 : 0;
  BK_WRITE_COUNTERS(i, s);
}

// ---- Ostensibly-implicit trees (kernels/oibvh.cl; the index map in types.h) -----------------
//
// On an implicit tree the key IS the node: the heap number of implicit index i is i + 1 (root
// 1, children key << 1 | side), so backtracking needs no hash: the postponed node is implicit
// index key - 1, and its box lies at oibvh_mem(key - 1). The visit is traverse_stack.cl's
// traverse_implicit_visit, operation for operation (the same hits, bit for bit); a missing
// right child (the right edge of the tree) is never hit, so it is never entered or postponed.
// State: node, key, trail and `pending`, the node postponed last while its box test is known
// to pass (as for the other trees; it spares the re-test, which costs a decode on quantised
// boxes).

// Backtracking: climbs to the deepest postponed sibling and enters it, or goes on with the
// next one when it is missed now. Returns false when nothing is left. As in bk_backtrack, the
// box is re-tested against the current closest hit only where that can cull: not for the node
// in `pending` (postponed last, and no hit has shortened the ray since), not for any-hit (its
// bound is still the ray's tmax, against which the node was accepted), and not on quantised
// boxes, where the decode costs more than the visits the cull saves (closest hit 0.87-0.90x
// the stack kernel's speed with the re-test, bench --quick on the shared scenes); the next
// visit tests the node's children anyway, as the stack kernel does after a pop.
inline bool bk_implicit_backtrack(const TraceRay* ray, BkTraversal* s, const OibvhTree* tree,
                                  bool any) {
  while (s->trail != 0) {
    const uint up = (uint)clbvh_ctz64(s->trail);
    s->trail = (s->trail >> up) ^ 1ul;
    s->key = (s->key >> up) ^ 1ul;
    const uint node = (uint)s->key - 1u;
    if (any || s->pending == node || CLBVH_OIBVH_QUANTIZED) {
      s->node = node;
      s->pending = CLBVH_INVALID;
      return true;
    }
    const uint level = oibvh_level(node);
    float3 lo, hi;
    oibvh_node_box(tree, node, level, node - oibvh_virtual_above(tree->shape, level), &lo, &hi);
    float entry;
    if (intersect_box(ray, lo, hi, ray->box_tmin, s->box_tmax, &entry)) {
      s->node = node;
      return true;
    }
  }
  return false;
}

// One visit of internal node s->node (implicit index s->key - 1). Returns false when the ray
// is done: nothing postponed is left, or an any-hit was found.
CLBVH_INLINE bool bk_implicit_visit(const TraceRay* ray, BkTraversal* s, const OibvhTree* tree,
                                    __global const float* tris, __global const uint* order,
                                    bool any) {
  bool hit0, hit1, leaves;
  float entry0, entry1;
  const uint c0 =
      oibvh_test_children(ray, tree, s->node, s->box_tmax, &hit0, &hit1, &entry0, &entry1, &leaves);
  const OibvhShape shape = tree->shape;
  BK_STATS_COUNT(s->visits);
  if (leaves) {
    const float box_tmax = s->box_tmax;
    if (hit0 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0),
                                  oibvh_leaf_count(shape, c0), any)) {
      return false;
    }
    if (hit1 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0 + 1u),
                                  oibvh_leaf_count(shape, c0 + 1u), any)) {
      return false;
    }
    // A nearer closest hit: the cached postponed node may be missed now.
    if (s->box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  } else {
    const bool go0 = hit0 && entry0 <= s->box_tmax;
    const bool go1 = hit1 && entry1 <= s->box_tmax;
    if (go0 || go1) {
      // Both: the nearer first (child 0 on a tie), the other postponed and cached.
      const bool first1 = go0 && go1 ? entry1 < entry0 : go1;
      s->key = (s->key << 1) | (first1 ? 1ul : 0ul);
      s->trail = (s->trail << 1) | (go0 && go1 ? 1ul : 0ul);
      if (go0 && go1) s->pending = first1 ? c0 : c0 + 1u;
      s->node = first1 ? c0 + 1u : c0;
      return true;
    }
  }
  return bk_implicit_backtrack(ray, s, tree, any);
}

inline void bk_implicit_traverse_ray(float8 r, const OibvhTree* tree, __global const float* tris,
                                     __global const uint* order, bool any, BkTraversal* s) {
  TraceRay ray;
  // The root is implicit index 0 (key 1); a tree of one leaf holds all n primitives in it.
  const uint root_count = tree->shape.leaf_level == 0u ? tree->shape.n : 0u;
  if (!bk_start(r, &ray, s, tris, order, 0u, root_count, any)) return;
  while (bk_implicit_visit(&ray, s, tree, tris, order, any)) {
  }
}

// traverse_bk_implicit_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays, [1] ray_count (as traverse_bk_closest), [2] boxes (the implicit tree's,
//      memory order: 6 floats per real node, or 6 bytes with CLBVH_OIBVH_QUANTIZED), [3] tris,
//      [4] order (as traverse_bk_closest), [5] shape (OibvhShape, n >= 1), [6] frames (the
//      frame records; quantised only, else unused), [7] at (OibvhFrames of the shape).
// Out: [8] hits, [9] counters (CLBVH_STATS only), as traverse_bk_closest.
__kernel void traverse_bk_implicit_closest(__global const float8* rays, uint ray_count,
                                           __global const float* boxes, __global const float* tris,
                                           __global const uint* order, OibvhShape shape,
                                           __global const uint4* frames, OibvhFrames at,
                                           __global float4* hits BK_STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, false, &s);
  hits[i] = s.prim == CLBVH_INVALID ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                                    : (float4)(s.t, s.u, s.v, as_float(s.prim));
  BK_WRITE_COUNTERS(i, s);
}

// traverse_bk_implicit_any
// Index space and inputs [0]-[7] as traverse_bk_implicit_closest; the search stops at the
// first hit within [tmin, tmax].
// Out: [8] occluded (uchar: 1 hit, 0 none), [9] counters as above.
__kernel void traverse_bk_implicit_any(__global const float8* rays, uint ray_count,
                                       __global const float* boxes, __global const float* tris,
                                       __global const uint* order, OibvhShape shape,
                                       __global const uint4* frames, OibvhFrames at,
                                       __global uchar* occluded BK_STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, true, &s);
  occluded[i] = s.prim != CLBVH_INVALID ? 1 : 0;
  BK_WRITE_COUNTERS(i, s);
}
