// Binder-Keller stackless traversal (kernels/trace/stackless.cl): the key -> node perfect hash
// that build() (or the first Stackless query) makes for it, with its scratch; the traversal's
// launch plan is in lib/trace.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"

namespace clbvh::detail {

struct Workspace;

/// The scratch of the hash build (one attempt per bucket seed reuses it).
struct HashScratch {
  Buffer counts;       // uint per bucket (its keys), then per pool group (its entries)
  Buffer sums;         // ulong2 per block of buckets: keys and slots, then their prefix sums
  Buffer stash_keys;   // ulong[CLBVH_BK_STASH] per bucket
  Buffer stash_nodes;  // uint[CLBVH_BK_STASH] per bucket
  Buffer pool_keys;    // ulong[CLBVH_BK_POOL_SIZE] per pool group
  Buffer pool_nodes;   // uint[CLBVH_BK_POOL_SIZE] per pool group
  Buffer table;        // uint per slot of the scratch table
  Buffer report;       // BkHashReport
};

/// The deepest tree (Bvh::Stats::depth, internal levels) the stackless kernel takes: a node at
/// internal level L has a key of L + 1 bits, so 64-bit keys would hold 64 levels; 63 keeps one
/// level of margin.
inline constexpr std::uint32_t kMaxStacklessDepth = 63;

/// Bytes of traversal state per work-item beyond the ray and the closest hit: the stackless
/// kernel's node index, key, trail and cached postponed node (BkTraversal in trace/stackless.h).
inline constexpr std::size_t kStacklessStateBytes = 4 + 8 + 8 + 4;

/// The same for the stack kernel on a tree of `depth` levels with the visit of
/// TraceOptions::stack_width `width` (2 or 4): node index, stack pointer and the stack
/// (trace/stack.cl; 4 bytes per entry for width 2, 12 for width 4).
std::size_t stack_state_bytes(std::uint32_t depth, unsigned width);

/// Test hooks of build_stackless_hash: the first `failed_attempts` attempts count as failed (8
/// or more: the fallback); a nonzero `table_capacity` makes the scratch table hold
/// table_capacity - 1 slots instead of the default (1: none, so any bucket of two or more keys
/// fails the attempt); a nonzero `pool_capacity` makes each pool of later keys hold
/// pool_capacity - 1 entries (at most CLBVH_BK_POOL_SIZE; 1: none, so any bucket of more than
/// CLBVH_BK_STASH keys fails the attempt).
struct HashTestHooks {
  std::uint32_t failed_attempts = 0;
  std::uint32_t table_capacity = 0;
  std::uint32_t pool_capacity = 0;
};

/// Builds the key -> node perfect hash of `bvh` (a binary tree; bvh.info must be the finished
/// tree's) on the device and fills stats.stackless. Needs no hash for a leaf root or an empty BVH;
/// sets the fallback without building anything when the depth exceeds kMaxStacklessDepth. One host
/// round trip per attempt; blocks until done.
void build_stackless_hash(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh,
                          const HashTestHooks& hooks = {});

/// The end of build() for the hash: builds it now when `now`
/// (BuildOptions::stackless.hash_at_build, or a device where Traversal::Auto means Stackless), else
/// leaves it to the first Stackless query (StacklessHash::pending). Either way a tree deeper
/// than kMaxStacklessDepth gets the fallback at once. `bvh` is a binary tree.
void plan_stackless_hash(ContextImpl& ctx, Workspace& ws, BvhImpl& bvh, bool now);

/// Builds a hash that build() left pending (the first Stackless query on the tree): the hash
/// is a cache of the topology, so a const tree may gain it. Updates stats.stackless and
/// stats.bytes. Nothing when none is pending or the tree has no hash (implicit, empty).
void ensure_stackless_hash(ContextImpl& ctx, Workspace& ws, const BvhImpl& bvh);

/// Whether Traversal::Stackless runs the stackless kernel on `bvh` (else the stack kernel);
/// meaningful once ensure_stackless_hash has run.
inline bool stackless_available(const BvhImpl& bvh) { return !bvh.stats.stackless.fallback; }

/// What the hash says for each key (each must be a hashed key: that of a reachable internal
/// node with two internal children): the node, and the table position it was read from
/// (CLBVH_INVALID: from the bucket's head, the bucket's only key). For tests.
struct HashLookup {
  std::uint32_t node;
  std::uint32_t position;
};
std::vector<HashLookup> stackless_lookup(ContextImpl& ctx, const BvhImpl& bvh,
                                         std::span<const std::uint64_t> keys);

}  // namespace clbvh::detail
