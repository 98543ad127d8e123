// A validator for every tree the library builds: each primitive exactly once, boxes that
// enclose their contents, figures that match the build's report.
#pragma once

#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "kernels/types.h"

namespace clbvh::test {

/// A BVH downloaded from the device.
struct HostTree {
  detail::BuildInfo info;
  std::vector<detail::BvhNode> nodes;
  std::vector<detail::TriVerts> tris;
  std::vector<std::uint32_t> order;
  bool implicit = false;  // an implicit tree: nodes at the right edge may lack child 1
  /// Quantised boxes (BuildOptions::implicit.quantize), decoded: each encloses its contents
  /// but need not enclose its children's decoded boxes, so the validator checks each against
  /// the exact union of its primitives (never `exact`).
  bool quantized = false;
  /// A wide tree (BuildOptions::width 4, 8): `width` and its node words (kernels/types.h, "Wide
  /// BVHs"); `nodes` is then empty and `tris` is read back from the leaf triangles' lanes
  /// (positions no leaf holds are NaN).
  unsigned width = 2;
  std::vector<std::uint32_t> wide;
};

/// The boxes of an implicit tree (Builder::Implicit), 6 floats per real node (lo.xyz, hi.xyz)
/// in memory order: as stored, or decoded by their frame records where quantised (the root,
/// not stored then, from its exact box in the build info).
std::vector<float> implicit_boxes(Context& context, const Bvh& bvh);

/// The BVH as explicit nodes. An implicit tree (Builder::Implicit, boxes only) is turned into
/// one: its internal nodes in memory order, each child from the index map of kernels/types.h,
/// quantised boxes decoded by the frame records (types.h). A wide tree keeps its node words.
HostTree download(Context& context, const Bvh& bvh);

/// What the validator measured by walking the tree from the root.
struct TreeFigures {
  std::size_t inner = 0;
  std::size_t leaves = 0;
  std::size_t depth = 0;
  std::size_t max_leaf = 0;
  double sah_cost = 0.0;  // recomputed in double
};

/// Walks the tree and returns the first broken invariant, or "" when it is sound. `exact`
/// additionally requires every box to equal the union of what it holds (true for builders that
/// store full-precision boxes).
std::string check_tree(const Mesh& mesh, const HostTree& tree, bool exact,
                       TreeFigures* figures = nullptr);

}  // namespace clbvh::test
