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
// Tie rule and miss record: common.h (RayHit; smallest t, then smallest caller triangle index;
// t = +inf, u = v = 0, prim = 0xFFFFFFFF).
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
// Construction, all parallel, four kernels and one host read: the keys by a top-down walk split
// over 2^L work-items (traverse_bk_keys), each key counted into its bucket by atomic_inc and
// kept in the bucket's stash or its group's pool; a scan over the buckets (bases), whose last
// kernel (traverse_bk_tables) also searches each bucket's seed, in bucket order, and writes
// the table. The seed found depends only on the set of keys in the bucket, so the table is
// deterministic. A bucket above CLBVH_BK_MAX_BUCKET keys, a full pool, a seed search that
// fails, or a table above 4k + 64 slots (or above the scratch table) makes the host start
// again with another h1 seed.

// Seeds tried per bucket before the build gives up on the bucket function (each try succeeds
// with probability > 1/2).
#define BK_SEED_TRIES 256u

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
//
// Where the keys wait for their bucket's seed search, written by traverse_bk_keys and read by
// traverse_bk_tables: the first CLBVH_BK_STASH keys of bucket b (by arrival) in its stash,
// stash_keys / stash_nodes[CLBVH_BK_STASH * b + rank]; the later ones in the pool of its
// group of CLBVH_BK_POOL_BUCKETS buckets, g = b / CLBVH_BK_POOL_BUCKETS, entries
// pool_keys / pool_nodes[CLBVH_BK_POOL_SIZE * g + i] for i below the group's fill count.
// So the keys need no scatter into bucket order (and no scan before it): the buckets lie in
// ascending order in the stash, and a bucket of more than CLBVH_BK_STASH keys (1 bucket in
// 25 at the suite's load of 0.74 keys per bucket) finds the rest among the few entries of its
// group's pool. A pool that fills up (beyond `pool_capacity` <= CLBVH_BK_POOL_SIZE entries;
// 16 buckets add 0.8 entries on average at that load, 1.7 at the largest, 1 key per bucket)
// fails the attempt.
//
// counts: uint[buckets + groups], zeroed by the host: the keys of each bucket, then the
// entries that arrived in each group's pool (beyond pool_capacity: lost, and reported).
// No fences: the counts, stash and pools are read only by traverse_bk_scan_reduce and
// traverse_bk_tables, later kernels on the in-order queue (the kernel boundary makes every
// write visible to them on any device); within the walk only the atomics share data.

// Puts `key` (of node `node`) into its bucket: the bucket's count is raised, and the key goes
// into the bucket's stash or its group's pool.
inline void bk_insert(ulong key, uint node, uint bucket_seed, uint buckets, __global uint* counts,
                      __global ulong* stash_keys, __global uint* stash_nodes,
                      __global ulong* pool_keys, __global uint* pool_nodes, uint pool_capacity) {
  const uint b = bk_bucket(key, bucket_seed, buckets);
  const uint rank = atomic_inc(&counts[b]);
  if (rank < CLBVH_BK_STASH) {
    stash_keys[CLBVH_BK_STASH * b + rank] = key;
    stash_nodes[CLBVH_BK_STASH * b + rank] = node;
    return;
  }
  const uint group = b / CLBVH_BK_POOL_BUCKETS;
  const uint at = atomic_inc(&counts[buckets + group]);
  if (at < pool_capacity) {
    pool_keys[CLBVH_BK_POOL_SIZE * group + at] = key;
    pool_nodes[CLBVH_BK_POOL_SIZE * group + at] = node;
  }
}

// Entries of the private stack of traverse_bk_keys: one per level, and trees deeper than 63
// levels get no hash.
#define BK_KEY_STACK 64

// A node's two child slots: whether each is an internal node, and its index.
typedef struct BkChildren {
  uint ref[2];
  bool inner[2];
} BkChildren;

// The child slots' ref and count fields are read as the words they are (BvhChild: ref is word
// 3 of 8, count word 7): reading them through the struct in a loop over the sides, PoCL 3.1
// kept the children in memory and the key walk took 1.5-1.6x as long (A/B, same launches).
inline BkChildren bk_children(__global const BvhNode* nodes, uint node) {
  __global const uint* words = (__global const uint*)(nodes + node);
  BkChildren c;
  c.ref[0] = words[3];
  c.ref[1] = words[11];
  c.inner[0] = words[7] == 0 && c.ref[0] != CLBVH_INVALID;
  c.inner[1] = words[15] == 0 && c.ref[1] != CLBVH_INVALID;
  return c;
}

// traverse_bk_keys
// Index space: 2^top_levels work-items (any local size). The reachable internal nodes are split
// among them by their path: work-item w follows the path whose sides at levels 0 .. L - 1 are
// the bits of w, most significant first. It owns the node at level d < L on that path when the
// bits of w for levels d .. L - 1 are all 0 (so each such node has one owner), and the whole
// subtree of the node its path reaches at level L, which it walks depth first with a private
// stack. For each node it owns: the key (root 1, children key << 1 | side), and if both
// children are internal, the key goes into its bucket (bk_insert). Only nodes reachable from
// the root are visited, so node slots the tree does not use may hold anything.
// In:  [0] nodes, [1] root (internal), [2] top_levels L, [3] max_up: the most levels an internal
//      node may lie below the root (Stats::depth - 1 <= 62), [4] bucket_seed, [5] buckets,
//      [11] pool_capacity (<= CLBVH_BK_POOL_SIZE).
// Out: [6] counts (zeroed by the host; see above), [7] stash_keys, [8] stash_nodes,
//      [9] pool_keys, [10] pool_nodes (see above), [12] report: reachable += the internal
//      nodes owned; status |= CLBVH_STATUS_BK_TOO_DEEP for a node below max_up levels.
__kernel void traverse_bk_keys(__global const BvhNode* nodes, uint root, uint top_levels,
                               uint max_up, uint bucket_seed, uint buckets, __global uint* counts,
                               __global ulong* stash_keys, __global uint* stash_nodes,
                               __global ulong* pool_keys, __global uint* pool_nodes,
                               uint pool_capacity, __global BkHashReport* report) {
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
        bk_insert(key, node, bucket_seed, buckets, counts, stash_keys, stash_nodes, pool_keys,
                  pool_nodes, pool_capacity);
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
  // The first key below max_up levels (max_up <= 62, so no shift wraps).
  const ulong too_deep_key = 2ul << max_up;
  while (node != CLBVH_INVALID) {
    if (key >= too_deep_key) {  // a tree deeper than reported
      too_deep = true;
      break;
    }
    const BkChildren c = bk_children(nodes, node);
    ++owned;
    if (c.inner[0] && c.inner[1]) {
      bk_insert(key, node, bucket_seed, buckets, counts, stash_keys, stash_nodes, pool_keys,
                pool_nodes, pool_capacity);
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

// What a bucket of s keys adds to the table: s^2 slots, none for one key (kept in the head).
inline ulong bk_slots_of(uint size) { return size < 2 ? 0ul : (ulong)size * (ulong)size; }

// traverse_bk_scan_reduce
// Index space: ceil(buckets / block) work-items, one per block of buckets.
// In:  [0] counts, [1] buckets, [2] block (buckets per work-item).
// Out: [3] sums (ulong2 per block: the block's keys and table slots).
__kernel void traverse_bk_scan_reduce(__global const uint* counts, uint buckets, uint block,
                                      __global ulong2* sums) {
  const uint index = get_global_id(0);
  if (index >= (buckets + block - 1) / block) return;
  const uint begin = index * block;
  const uint end = min(begin + block, buckets);
  ulong2 sum = (ulong2)(0ul, 0ul);
  for (uint b = begin; b < end; ++b) {
    const uint size = counts[b];
    sum += (ulong2)((ulong)size, bk_slots_of(size));
  }
  sums[index] = sum;
}

// traverse_bk_scan_top
// Index space: exactly one work-group of any size L (Hillis-Steele over the group); work-item
//   i owns the contiguous run [i * run, (i + 1) * run) of blocks, run = ceil(blocks / L).
// In/out: [0] sums: block sums in, the exclusive prefix sums of the blocks out.
// In:  [4] capacity: the slots of the scratch table traverse_bk_tables writes.
// Out: [2] report: entries (all keys) and table_size (all slots, saturated at 2^32 - 1);
//      status |= CLBVH_STATUS_BK_TABLE_LARGE when the table needs more than 4 * entries + 64
//      slots (the memory bound) or more than capacity.
// Local: [3] L ulong2.
__kernel void traverse_bk_scan_top(__global ulong2* sums, uint blocks,
                                   __global BkHashReport* report, __local ulong2* tmp,
                                   uint capacity) {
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
    if (total.y > 4ul * total.x + 64ul || total.y > (ulong)capacity) {
      atomic_or(&report->status, CLBVH_STATUS_BK_TABLE_LARGE);
    }
  }
}

// Tries seeds 0, 1, ... until h2 puts the `size` >= 3 keys into distinct slots of a table of
// size^2 slots (pairwise check); returns the seed, or BK_SEED_TRIES when all collide.
inline uint bk_search_seed(const ulong* keys, uint size, uint* at) {
  const uint slots = size * size;
  for (uint seed = 0; seed < BK_SEED_TRIES; ++seed) {
    bool distinct = true;
    for (uint k = 0; k < size && distinct; ++k) {
      at[k] = bk_slot(keys[k], seed, slots);
      for (uint j = 0; j < k; ++j) distinct &= at[j] != at[k];
    }
    if (distinct) return seed;
  }
  return BK_SEED_TRIES;
}

// traverse_bk_tables
// Index space: ceil(buckets / block) work-items, one per block of buckets (block a multiple
//   of CLBVH_BK_POOL_BUCKETS, so each pool group lies in one block). For each bucket in order:
//   its table base from the scanned sums; its keys from its stash and its group's pool (see
//   above); for s >= 2 keys, the first seed 0, 1, ... for which h2 puts them into distinct
//   slots of an s^2-slot table, and that whole table (CLBVH_INVALID where no key went). The
//   seed found depends only on the set of keys in the bucket (not on their arrival order), so
//   the table is deterministic. Each bucket writes only its own slots: the table needs no fill.
// In:  [0] counts, [1] buckets, [2] block, [3] sums (scanned by traverse_bk_scan_top),
//      [4] stash_keys, [5] stash_nodes, [6] pool_keys, [7] pool_nodes, [8] pool_capacity,
//      [9] bucket_seed, [12] capacity: the slots of the table.
// Out: [10] heads (uint2 per bucket: (node, 1) for one key, (table base, s | seed << 8) for
//      s >= 2, (table base, 0) for none), [11] table (every slot below the total of
//      traverse_bk_scan_top, when within capacity), [13] report->status |=
//      CLBVH_STATUS_BK_BUCKET_OVERSIZE for a bucket above CLBVH_BK_MAX_BUCKET keys,
//      CLBVH_STATUS_BK_POOL_FULL for a pool group that lost entries, CLBVH_STATUS_BK_NO_SEED
//      when BK_SEED_TRIES seeds all collide, CLBVH_STATUS_BK_TABLE_LARGE for a bucket whose
//      slots end past capacity (traverse_bk_scan_top has then set it already). Such a bucket
//      writes no table slot, and the host starts the attempt again.
__kernel void traverse_bk_tables(__global const uint* counts, uint buckets, uint block,
                                 __global const ulong2* sums, __global const ulong* stash_keys,
                                 __global const uint* stash_nodes, __global const ulong* pool_keys,
                                 __global const uint* pool_nodes, uint pool_capacity,
                                 uint bucket_seed, __global uint2* heads, __global uint* table,
                                 uint capacity, __global BkHashReport* report) {
  const uint index = get_global_id(0);
  if (index >= (buckets + block - 1) / block) return;
  const uint begin = index * block;
  const uint end = min(begin + block, buckets);
  ulong2 prefix = sums[index];
  uint status = 0;
  uint pool_fill = 0;  // usable entries in the pool of the current group
  for (uint b = begin; b < end; ++b) {
    const uint size = counts[b];
    const uint base = (uint)prefix.y;  // meaningful while the table is within capacity
    prefix += (ulong2)((ulong)size, bk_slots_of(size));
    if (b % CLBVH_BK_POOL_BUCKETS == 0) {
      const uint arrived = counts[buckets + b / CLBVH_BK_POOL_BUCKETS];
      if (arrived > pool_capacity) status |= CLBVH_STATUS_BK_POOL_FULL;
      pool_fill = min(arrived, pool_capacity);
    }
    if (size < 2) {
      heads[b] = size == 1 ? (uint2)(stash_nodes[CLBVH_BK_STASH * b], 1u) : (uint2)(base, 0u);
      continue;
    }
    heads[b] = (uint2)(base, size);  // no seed yet: never read unless the attempt succeeds
    if (size > CLBVH_BK_MAX_BUCKET) {
      status |= CLBVH_STATUS_BK_BUCKET_OVERSIZE;
      continue;
    }
    const uint slots = size * size;
    if (prefix.y > (ulong)capacity) {
      status |= CLBVH_STATUS_BK_TABLE_LARGE;
      continue;
    }
    __global const ulong* stashed = stash_keys + CLBVH_BK_STASH * b;
    __global const uint* stashed_nodes = stash_nodes + CLBVH_BK_STASH * b;
    if (size == 2) {
      // Most buckets with a table (3 in 4 at the suite's load): no private arrays.
      const ulong k0 = stashed[0];
      const ulong k1 = stashed[1];
      uint seed = 0;
      uint a0 = bk_slot(k0, 0u, 4u);
      uint a1 = bk_slot(k1, 0u, 4u);
      while (a0 == a1 && seed + 1 < BK_SEED_TRIES) {
        ++seed;
        a0 = bk_slot(k0, seed, 4u);
        a1 = bk_slot(k1, seed, 4u);
      }
      if (a0 == a1) {
        status |= CLBVH_STATUS_BK_NO_SEED;
        continue;
      }
      vstore4((uint4)(CLBVH_INVALID), 0, table + base);
      table[base + a0] = stashed_nodes[0];
      table[base + a1] = stashed_nodes[1];
      heads[b].y = 2u | (seed << 8);
      continue;
    }
    ulong keys[CLBVH_BK_MAX_BUCKET];
    uint nodes[CLBVH_BK_MAX_BUCKET];
    uint at[CLBVH_BK_MAX_BUCKET];
    for (uint k = 0; k < CLBVH_BK_STASH; ++k) {
      keys[k] = stashed[k];
      nodes[k] = stashed_nodes[k];
    }
    // The rest from the group's pool: the entries whose bucket is this one.
    uint found = CLBVH_BK_STASH;
    const uint pool = CLBVH_BK_POOL_SIZE * (b / CLBVH_BK_POOL_BUCKETS);
    for (uint i = 0; i < pool_fill && found < size; ++i) {
      const ulong key = pool_keys[pool + i];
      if (bk_bucket(key, bucket_seed, buckets) == b) {
        keys[found] = key;
        nodes[found] = pool_nodes[pool + i];
        ++found;
      }
    }
    if (found < size) continue;  // lost in a full pool: reported above
    const uint seed = bk_search_seed(keys, size, at);
    if (seed == BK_SEED_TRIES) {
      status |= CLBVH_STATUS_BK_NO_SEED;
      continue;
    }
    for (uint j = 0; j < slots; ++j) table[base + j] = CLBVH_INVALID;
    for (uint k = 0; k < size; ++k) table[base + at[k]] = nodes[k];
    heads[b].y = size | (seed << 8);
  }
  if (status != 0) atomic_or(&report->status, status);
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
  RayHit hit;    // the closest hit so far (common.h)
  uint node;     // the internal node to visit next
  uint pending;  // the deepest postponed node while known to pass its test, else CLBVH_INVALID
  ulong key;     // its key (see the top of the file)
  ulong trail;   // postponed siblings, one bit per level above (see the top of the file)
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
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
  ray_hit_init(&s->hit, tmax);
  s->node = CLBVH_INVALID;
  s->pending = CLBVH_INVALID;
  s->key = 1;
  s->trail = 0;
#if CLBVH_STATS
  s->visits = 0;
#endif
}

// common.h's intersect_leaf, left to the compiler to inline or not, as this kernel always had
// it (forced inline at its four call sites, the stackless kernels' code grows by 15-30%).
inline bool bk_intersect_leaf(const TraceRay* ray, BkTraversal* s, __global const float* tris,
                              __global const uint* order, uint first, uint count, bool any) {
  return intersect_leaf(ray, &s->hit, tris, order, first, count, any);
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
    if (any || intersect_box(ray, lo.xyz, slot[1].xyz, ray->box_tmin, s->hit.box_tmax, &entry)) {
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
  STATS_COUNT(s->visits);
  NodeVisit n;
  visit_node(ray, nodes, s->node, s->hit.box_tmax, &n);
  const uint ref0 = n.ref0, count0 = n.count0, ref1 = n.ref1, count1 = n.count1;
  const float entry0 = n.entry0, entry1 = n.entry1;
  const bool hit0 = n.hit0, hit1 = n.hit1;

  const bool leaf0 = hit0 && count0 != 0;
  const bool leaf1 = hit1 && count1 != 0;
  if (leaf0 || leaf1) {
    const float box_tmax = s->hit.box_tmax;
    if (leaf0 && bk_intersect_leaf(ray, s, tris, order, ref0, count0, any)) return false;
    if (leaf1 && bk_intersect_leaf(ray, s, tris, order, ref1, count1, any)) return false;
    // A nearer closest hit: the cached postponed node may be missed now, so it is dropped and
    // backtracking re-tests it.
    if (s->hit.box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  }

  // Internal children, re-checked against a closest hit the leaves may just have shortened.
  const bool go0 = hit0 && count0 == 0 && entry0 <= s->hit.box_tmax;
  const bool go1 = hit1 && count1 == 0 && entry1 <= s->hit.box_tmax;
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
  make_trace_ray(r, ray);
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

// traverse_bk_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays (float8: origin.xyz, tmin, dir.xyz, tmax; clbvh::Ray), [1] ray_count,
//      [2] nodes (BvhNode as 4 float4 each), [3] tris (TriVerts: 9 floats per sorted
//      position), [4] order (caller triangle index per sorted position), [5] root and
//      [6] root_count (BuildInfo), [7] heads, [8] table, [9] buckets, [10] bucket_seed: the
//      key -> node hash (traverse_bk_tables; unused when the root is a leaf).
// Out: [11] hits (float4: t, u, v, prim as uint bits; clbvh::Hit), [12] counters (CLBVH_STATS
//      only: uint2 node visits, triangle tests per ray).
__kernel void traverse_bk_closest(__global const float8* rays, uint ray_count,
                                  __global const float4* nodes, __global const float* tris,
                                  __global const uint* order, uint root, uint root_count,
                                  __global const uint2* heads, __global const uint* table,
                                  uint buckets, uint bucket_seed, __global float4* hits STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, root, root_count, false, &hash, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_bk_any
// Index space and inputs [0]-[10] as traverse_bk_closest; the search stops at the first hit
// within [tmin, tmax].
// Out: [11] occluded (uchar: 1 hit, 0 none), [12] counters as above.
__kernel void traverse_bk_any(__global const float8* rays, uint ray_count,
                              __global const float4* nodes, __global const float* tris,
                              __global const uint* order, uint root, uint root_count,
                              __global const uint2* heads, __global const uint* table, uint buckets,
                              uint bucket_seed, __global uchar* occluded STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const BkHash hash = {heads, table, buckets, bucket_seed};
  BkTraversal s;
  bk_traverse_ray(rays[i], nodes, tris, order, root, root_count, true, &hash, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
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
    if (intersect_box(ray, lo, hi, ray->box_tmin, s->hit.box_tmax, &entry)) {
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
  const uint c0 = oibvh_test_children(ray, tree, s->node, s->hit.box_tmax, &hit0, &hit1, &entry0,
                                      &entry1, &leaves);
  const OibvhShape shape = tree->shape;
  STATS_COUNT(s->visits);
  if (leaves) {
    const float box_tmax = s->hit.box_tmax;
    if (hit0 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0),
                                  oibvh_leaf_count(shape, c0), any)) {
      return false;
    }
    if (hit1 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0 + 1u),
                                  oibvh_leaf_count(shape, c0 + 1u), any)) {
      return false;
    }
    // A nearer closest hit: the cached postponed node may be missed now.
    if (s->hit.box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  } else {
    const bool go0 = hit0 && entry0 <= s->hit.box_tmax;
    const bool go1 = hit1 && entry1 <= s->hit.box_tmax;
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
                                           __global float4* hits STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, false, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_bk_implicit_any
// Index space and inputs [0]-[7] as traverse_bk_implicit_closest; the search stops at the
// first hit within [tmin, tmax].
// Out: [8] occluded (uchar: 1 hit, 0 none), [9] counters as above.
__kernel void traverse_bk_implicit_any(__global const float8* rays, uint ray_count,
                                       __global const float* boxes, __global const float* tris,
                                       __global const uint* order, OibvhShape shape,
                                       __global const uint4* frames, OibvhFrames at,
                                       __global uchar* occluded STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, true, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
