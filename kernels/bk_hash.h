// The Binder-Keller key -> node hash of a binary BVH (Binder & Keller 2016, "Efficient
// Stackless Hierarchy Traversal on GPUs with Backtracking in Constant Time", HPG 2016, section
// 3): the hash functions and the lookup, written once for the kernels that build the hash
// (build/bk_hash.cl) and the stackless traversal that reads it (trace/stackless.cl), which
// must agree bit for bit.
#ifndef CLBVH_BK_HASH_H
#define CLBVH_BK_HASH_H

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

#endif  // CLBVH_BK_HASH_H
