// Serial CPU references of the device stages, the ground truth of the kernel tests. They share
// the device's *types* (kernels/types.h) but not its code: each is written out again here, with
// the same floating-point operations in the same order where results must match bit for bit.
#pragma once

#include <cstdint>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "kernels/types.h"

namespace clbvh::ref {

/// The box of all triangles and the box of their centroids ((a + b + c) * (1/3)).
detail::SceneBounds scene_bounds(const Mesh& mesh);

/// Spreads the low 10 (21) bits of x so that two zeros separate consecutive bits.
std::uint32_t expand_bits10(std::uint32_t x);
std::uint64_t expand_bits21(std::uint64_t x);

/// The Morton code of every triangle's centroid over the centroid box of `bounds`:
/// x in the highest bit of each triple. A flat axis quantises to cell 0.
std::vector<std::uint32_t> morton_codes30(const Mesh& mesh, const detail::SceneBounds& bounds);
std::vector<std::uint64_t> morton_codes63(const Mesh& mesh, const detail::SceneBounds& bounds);

/// How many primitives share their Morton code with an earlier one (after sorting).
template <class Key>
std::size_t duplicate_count(std::vector<Key> codes);

}  // namespace clbvh::ref

namespace clbvh::ref {

/// One internal node of a binary radix tree over sorted keys: it covers sorted positions
/// [first..last] and its children cover [first..split] and [split+1..last].
struct RadixNode {
  std::uint32_t first;
  std::uint32_t last;
  std::uint32_t split;
};

/// Karras' top-down binary radix tree (Karras 2012) over sorted keys extended by the position
/// (key, i), built serially: a node's split is where the highest bit below the range's common
/// prefix changes. Nodes in depth-first order, the root first; n - 1 of them (none for n < 2).
/// `keys` are the low `bits` bits of each key (bits 30: uint values, 63: ulong values).
std::vector<RadixNode> karras_tree(const std::vector<std::uint64_t>& keys);

}  // namespace clbvh::ref
