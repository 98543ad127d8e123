// The perfect hash of the Binder-Keller stackless traversal (Binder & Keller 2016, "Efficient
// Stackless Hierarchy Traversal on GPUs with Backtracking in Constant Time", HPG 2016, section
// 3), built on the device after each build of a binary BVH: the keys (heap numbers) of the
// reachable internal nodes with two internal children, bucketed by h1, then a two-level FKS
// table (Fredman, Komlos, Szemeredi 1984, "Storing a Sparse Table with O(1) Worst Case Access
// Time", JACM 31(3)); the hash functions and the lookup are in bk_hash.h, shared with
// trace/stackless.cl.
//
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

#include "bk_hash.h"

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
// kept the children in memory and the key walk took longer (docs/DECISIONS.md).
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
// In:  [0] params (BkHashParams): root (internal), top_levels L, max_up: the most levels an
//      internal node may lie below the root (Stats::depth - 1 <= 62), bucket_seed, buckets,
//      pool_capacity (<= CLBVH_BK_POOL_SIZE); [1] nodes.
// Out: [2] counts (zeroed by the host; see above), [3] stash_keys, [4] stash_nodes,
//      [5] pool_keys, [6] pool_nodes (see above), [7] report: reachable += the internal
//      nodes owned; status |= CLBVH_STATUS_BK_TOO_DEEP for a node below max_up levels.
__kernel void traverse_bk_keys(BkHashParams params, __global const BvhNode* nodes,
                               __global uint* counts, __global ulong* stash_keys,
                               __global uint* stash_nodes, __global ulong* pool_keys,
                               __global uint* pool_nodes, __global BkHashReport* report) {
  const uint w = get_global_id(0);
  if (w >= (1u << params.top_levels)) return;
  uint owned = 0;
  bool too_deep = false;
  uint node = params.root;
  ulong key = 1;
  // The top levels, along the path of w.
  for (uint d = 0; d < params.top_levels && node != CLBVH_INVALID; ++d) {
    const BkChildren c = bk_children(nodes, node);
    const uint below = params.top_levels - d;  // bits of w for levels d .. L - 1
    if ((w & ((1u << below) - 1u)) == 0) {
      ++owned;
      if (c.inner[0] && c.inner[1]) {
        bk_insert(key, node, params.bucket_seed, params.buckets, counts, stash_keys, stash_nodes,
                  pool_keys, pool_nodes, params.pool_capacity);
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
  const ulong too_deep_key = 2ul << params.max_up;
  while (node != CLBVH_INVALID) {
    if (key >= too_deep_key) {  // a tree deeper than reported
      too_deep = true;
      break;
    }
    const BkChildren c = bk_children(nodes, node);
    ++owned;
    if (c.inner[0] && c.inner[1]) {
      bk_insert(key, node, params.bucket_seed, params.buckets, counts, stash_keys, stash_nodes,
                pool_keys, pool_nodes, params.pool_capacity);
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
// In:  [0] params (BkHashParams: buckets, block, pool_capacity, bucket_seed, capacity: the
//      slots of the table), [1] counts, [2] sums (scanned by traverse_bk_scan_top),
//      [3] stash_keys, [4] stash_nodes, [5] pool_keys, [6] pool_nodes.
// Out: [7] heads (uint2 per bucket: (node, 1) for one key, (table base, s | seed << 8) for
//      s >= 2, (table base, 0) for none), [8] table (every slot below the total of
//      traverse_bk_scan_top, when within capacity), [9] report->status |=
//      CLBVH_STATUS_BK_BUCKET_OVERSIZE for a bucket above CLBVH_BK_MAX_BUCKET keys,
//      CLBVH_STATUS_BK_POOL_FULL for a pool group that lost entries, CLBVH_STATUS_BK_NO_SEED
//      when BK_SEED_TRIES seeds all collide, CLBVH_STATUS_BK_TABLE_LARGE for a bucket whose
//      slots end past capacity (traverse_bk_scan_top has then set it already). Such a bucket
//      writes no table slot, and the host starts the attempt again.
__kernel void traverse_bk_tables(BkHashParams params, __global const uint* counts,
                                 __global const ulong2* sums, __global const ulong* stash_keys,
                                 __global const uint* stash_nodes, __global const ulong* pool_keys,
                                 __global const uint* pool_nodes, __global uint2* heads,
                                 __global uint* table, __global BkHashReport* report) {
  const uint index = get_global_id(0);
  if (index >= (params.buckets + params.block - 1) / params.block) return;
  const uint begin = index * params.block;
  const uint end = min(begin + params.block, params.buckets);
  ulong2 prefix = sums[index];
  uint status = 0;
  uint pool_fill = 0;  // usable entries in the pool of the current group
  for (uint b = begin; b < end; ++b) {
    const uint size = counts[b];
    const uint base = (uint)prefix.y;  // meaningful while the table is within capacity
    prefix += (ulong2)((ulong)size, bk_slots_of(size));
    if (b % CLBVH_BK_POOL_BUCKETS == 0) {
      const uint arrived = counts[params.buckets + b / CLBVH_BK_POOL_BUCKETS];
      if (arrived > params.pool_capacity) status |= CLBVH_STATUS_BK_POOL_FULL;
      pool_fill = min(arrived, params.pool_capacity);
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
    if (prefix.y > (ulong)params.capacity) {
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
      if (bk_bucket(key, params.bucket_seed, params.buckets) == b) {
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
