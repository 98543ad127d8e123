#include "tests/support/tree_check.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <sstream>
#include <utility>
#include <vector>

#include "host/bvh_impl.hpp"

namespace clbvh::test {
namespace {

using detail::BvhChild;

struct Box {
  glm::vec3 lo{INFINITY}, hi{-INFINITY};
  void grow(glm::vec3 p) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::fmin(lo[k], p[k]);
      hi[k] = std::fmax(hi[k], p[k]);
    }
  }
  void grow(const Box& b) {
    grow(b.lo);
    grow(b.hi);
  }
  double area() const {
    const double x = std::max(0.0, double(hi.x) - lo.x), y = std::max(0.0, double(hi.y) - lo.y),
                 z = std::max(0.0, double(hi.z) - lo.z);
    return 2.0 * (x * y + y * z + z * x);
  }
};

Box box_of(const BvhChild& c) {
  Box b;
  b.lo = {c.lo[0], c.lo[1], c.lo[2]};
  b.hi = {c.hi[0], c.hi[1], c.hi[2]};
  return b;
}

bool contains(const Box& outer, const Box& inner) {
  for (int k = 0; k < 3; ++k) {
    if (inner.lo[k] < outer.lo[k] || inner.hi[k] > outer.hi[k]) return false;
  }
  return true;
}

bool same(const Box& a, const Box& b) {
  return std::memcmp(&a.lo, &b.lo, sizeof(glm::vec3)) == 0 &&
         std::memcmp(&a.hi, &b.hi, sizeof(glm::vec3)) == 0;
}

// check_tree for a wide tree: every node reached once from node 0, children in later nodes;
// every slot's box enclosing (or, `exact`, equal to) what it holds and an empty slot's box
// (+inf, -inf); leaves of 1 .. width sorted positions, each position in one leaf; the figures
// and the SAH cost (each node's own box, the union of its slots, plus each leaf's area times
// its size, over the root area) as the build reported them.
template <class PrimBox>
std::string check_wide(const HostTree& tree, std::size_t n, const PrimBox& prim_box, bool exact,
                       TreeFigures* out) {
  std::ostringstream err;
  const std::uint32_t w = tree.width;
  const std::size_t count = tree.wide.size() / (7 * std::size_t{w});
  if (count == 0 || tree.wide.size() != 7 * std::size_t{w} * count) return "no wide nodes";
  if (tree.info.root != 0 || tree.info.root_count != 0) return "the wide root is not node 0";
  auto word = [&](std::size_t node, std::uint32_t k, std::uint32_t c) {
    return tree.wide[7 * w * node + k * w + c];
  };
  auto slot_box = [&](std::size_t node, std::uint32_t c) {
    Box b;
    for (int k = 0; k < 3; ++k) {
      b.lo[k] = std::bit_cast<float>(word(node, k, c));
      b.hi[k] = std::bit_cast<float>(word(node, 3 + k, c));
    }
    return b;
  };
  auto node_box = [&](std::size_t node) {
    Box b;
    for (std::uint32_t c = 0; c < w; ++c) {
      if (word(node, 6, c) != CLBVH_INVALID) b.grow(slot_box(node, c));
    }
    return b;
  };
  TreeFigures f;
  std::vector<int> covered(n, 0);
  std::vector<int> visited(count, 0);
  double cost = 0.0;
  std::vector<std::pair<std::size_t, std::size_t>> todo{{0, 1}};  // (node, depth of its slots)
  while (!todo.empty()) {
    const auto [node, depth] = todo.back();
    todo.pop_back();
    if (visited[node]++) {
      err << "wide node " << node << " is reached twice";
      return err.str();
    }
    ++f.inner;
    cost += node_box(node).area();
    std::size_t children = 0;
    for (std::uint32_t c = 0; c < w; ++c) {
      const std::uint32_t ref = word(node, 6, c);
      const Box stored = slot_box(node, c);
      if (ref == CLBVH_INVALID) {
        for (int k = 0; k < 3; ++k) {
          if (stored.lo[k] != INFINITY || stored.hi[k] != -INFINITY) {
            err << "wide node " << node << " slot " << c << ": an empty slot's box is not empty";
            return err.str();
          }
        }
        continue;
      }
      ++children;
      Box content;
      if ((ref & CLBVH_WIDE_LEAF_BIT) != 0) {
        const std::uint32_t first = CLBVH_WIDE_LEAF_FIRST(ref);
        const std::uint32_t size = CLBVH_WIDE_LEAF_COUNT(ref);
        if (size > w || first + std::size_t{size} > n) {
          err << "wide node " << node << " slot " << c << ": leaf [" << first << ", +" << size
              << ") out of range";
          return err.str();
        }
        for (std::uint32_t p = first; p < first + size; ++p) {
          if (covered[p]++) {
            err << "sorted position " << p << " is in two leaves";
            return err.str();
          }
          content.grow(prim_box(p));
        }
        cost += stored.area() * size;
        ++f.leaves;
        f.max_leaf = std::max<std::size_t>(f.max_leaf, size);
        f.depth = std::max(f.depth, depth);
      } else {
        if (ref <= node || ref >= count) {
          err << "wide node " << node << " slot " << c << ": child " << ref << " out of order";
          return err.str();
        }
        content = node_box(ref);
        todo.push_back({ref, depth + 1});
      }
      if (!contains(stored, content) || (exact && !same(stored, content))) {
        err << "wide node " << node << " slot " << c << " box does not "
            << (exact ? "equal" : "enclose") << " its contents";
        return err.str();
      }
    }
    if (children == 0) {
      err << "wide node " << node << " has no child";
      return err.str();
    }
  }
  for (std::size_t p = 0; p < n; ++p) {
    if (!covered[p]) {
      err << "sorted position " << p << " is in no leaf";
      return err.str();
    }
  }
  for (std::size_t node = 0; node < count; ++node) {
    if (!visited[node]) {
      err << "wide node " << node << " is not reachable";
      return err.str();
    }
  }
  Box root_box;
  root_box.lo = {tree.info.root_lo[0], tree.info.root_lo[1], tree.info.root_lo[2]};
  root_box.hi = {tree.info.root_hi[0], tree.info.root_hi[1], tree.info.root_hi[2]};
  if (!same(root_box, node_box(0))) return "the root box is not the union of the root's slots";
  f.sah_cost = root_box.area() > 0 ? cost / root_box.area() : static_cast<double>(f.leaves);
  if (f.inner != tree.info.inner_nodes || f.leaves != tree.info.leaves ||
      f.depth != tree.info.depth) {
    err << "figures disagree: walked " << f.inner << " wide nodes / " << f.leaves
        << " leaves / depth " << f.depth << ", build reported " << tree.info.inner_nodes << " / "
        << tree.info.leaves << " / " << tree.info.depth;
    return err.str();
  }
  if (std::abs(f.sah_cost - tree.info.sah_cost) > 1e-3 * f.sah_cost) {
    err << "SAH cost " << tree.info.sah_cost << " reported, " << f.sah_cost << " recomputed";
    return err.str();
  }
  if (out) *out = f;
  return "";
}

}  // namespace

std::vector<float> implicit_boxes(Context& context, const Bvh& bvh) {
  using namespace detail;
  auto& ctx = context.impl();
  const auto& impl = bvh.impl();
  if (impl.prim_count == 0) return {};
  const ImplicitTree& tree = *impl.implicit();
  const OibvhShape shape = oibvh_shape(impl.prim_count, tree.shift);
  if (!tree.quantized) {
    return ctx.download<float>(tree.boxes, 6 * std::size_t{shape.node_count}, "boxes");
  }
  const auto q = ctx.download<std::uint8_t>(
      tree.boxes, 12 * std::size_t{shape.node_count - shape.leaves}, "quantised boxes");
  const OibvhFrames at = oibvh_frames(shape);
  const auto records =
      ctx.download<std::uint32_t>(tree.frames, 4 * std::size_t{at.count}, "frame records");
  std::vector<float> boxes(6 * std::size_t{shape.node_count});
  for (int k = 0; k < 3; ++k) {  // the root (memory index 0): its exact box, in the build info
    boxes[k] = impl.info.root_lo[k];
    boxes[3 + k] = impl.info.root_hi[k];
  }
  for (uint m = 1; m < shape.node_count; ++m) {
    const uint i = oibvh_implicit(shape, m);
    const uint r = oibvh_frame_record(shape, &at, i, oibvh_level(i));
    for (int k = 0; k < 6; ++k) {
      const uint axis = k % 3;
      boxes[6 * std::size_t{m} + k] =
          oibvh_dequantize(std::bit_cast<float>(records[4 * std::size_t{r} + axis]),
                           (records[4 * std::size_t{r} + 3] >> (8 * axis)) & 0xFFu,
                           q[oibvh_qbox_offset(shape, i) + k]);
    }
  }
  return boxes;
}

HostTree download(Context& context, const Bvh& bvh) {
  auto& ctx = context.impl();
  const auto& impl = bvh.impl();
  HostTree t;
  t.info = impl.info;
  const std::size_t n = impl.prim_count;
  if (n == 0) return t;
  if (const detail::ImplicitTree* tree = impl.implicit()) {
    using namespace detail;
    t.implicit = true;
    const OibvhShape shape = oibvh_shape(static_cast<uint>(n), tree->shift);
    t.quantized = tree->quantized;
    const std::vector<float> boxes = implicit_boxes(context, bvh);
    const uint internal = shape.node_count - shape.leaves;  // the levels above the leaves
    t.nodes.resize(internal);
    for (uint m = 0; m < internal; ++m) {
      const uint i = oibvh_implicit(shape, m);
      for (uint side = 0; side < 2; ++side) {
        const uint c = oibvh_left(i) + side;
        BvhChild& slot = t.nodes[m].child[side];
        if (!oibvh_is_real(shape, c)) {
          slot = BvhChild{{0, 0, 0}, CLBVH_INVALID, {0, 0, 0}, 0};
          continue;
        }
        const uint mem = oibvh_mem(shape, c);
        for (int k = 0; k < 3; ++k) {
          slot.lo[k] = boxes[6 * std::size_t{mem} + k];
          slot.hi[k] = boxes[6 * std::size_t{mem} + 3 + k];
        }
        const bool leaf = oibvh_is_leaf(shape, c);
        slot.ref = leaf ? oibvh_first_prim(shape, c) : mem;
        slot.count = leaf ? oibvh_end_prim(shape, c) - oibvh_first_prim(shape, c) : 0;
      }
    }
  } else if (const detail::WideTree* wide = impl.wide()) {
    const std::uint32_t w = wide->width;
    t.width = w;
    t.wide = ctx.download<std::uint32_t>(wide->nodes, 7 * std::size_t{w} * wide->level_first.back(),
                                         "wide nodes");
    const std::vector<float> leaf =
        ctx.download<float>(wide->leaf_tris, 9 * n + CLBVH_WIDE_LEAF_PAD, "wide leaf triangles");
    t.tris.assign(n, detail::TriVerts{{NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN}});
    for (std::size_t i = 0; i < t.wide.size(); i += 7 * w) {
      for (std::uint32_t c = 0; c < w; ++c) {
        const std::uint32_t word = t.wide[i + 6 * w + c];
        if (word == CLBVH_INVALID || (word & CLBVH_WIDE_LEAF_BIT) == 0) continue;
        const std::uint32_t first = CLBVH_WIDE_LEAF_FIRST(word);
        const std::uint32_t count = CLBVH_WIDE_LEAF_COUNT(word);
        for (std::uint32_t j = 0; j < count && first + j < n; ++j) {
          for (std::uint32_t k = 0; k < 9; ++k) {
            t.tris[first + j].v[k] = leaf[9 * std::size_t{first} + k * count + j];
          }
        }
      }
    }
  } else {
    t.nodes = ctx.download<detail::BvhNode>(impl.binary()->nodes, n - 1, "nodes");
  }
  if (t.width == 2) t.tris = ctx.download<detail::TriVerts>(impl.tris, n, "tris");
  t.order = ctx.download<std::uint32_t>(impl.order, n, "order");
  return t;
}

std::string check_tree(const Mesh& mesh, const HostTree& tree, bool exact, TreeFigures* out) {
  const std::size_t n = mesh.triangles.size();
  std::ostringstream err;
  if (n == 0) return tree.info.root == CLBVH_INVALID ? "" : "empty mesh with a root";
  if (tree.order.size() != n || tree.tris.size() != n) return "wrong array sizes";
  // order is a permutation and tris hold the vertices of order[p].
  std::vector<int> seen(n, 0);
  for (std::size_t p = 0; p < n; ++p) {
    const std::uint32_t prim = tree.order[p];
    if (prim >= n || seen[prim]++) {
      err << "order[" << p << "] = " << prim << " is out of range or repeated";
      return err.str();
    }
    const auto& t = mesh.triangles[prim];
    const glm::vec3 v[3] = {mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z]};
    for (int k = 0; k < 9; ++k) {
      if (tree.tris[p].v[k] != v[k / 3][k % 3]) {
        err << "tris[" << p << "] does not hold triangle " << prim;
        return err.str();
      }
    }
  }
  auto prim_box = [&](std::uint32_t p) {
    Box b;
    for (int k = 0; k < 3; ++k) {
      b.grow(
          glm::vec3(tree.tris[p].v[3 * k], tree.tris[p].v[3 * k + 1], tree.tris[p].v[3 * k + 2]));
    }
    return b;
  };

  // Quantised trees: the exact union of the primitives under each internal node (children lie
  // after their parents in an implicit tree's memory order).
  std::vector<Box> exact_content;
  if (tree.quantized) {
    exact_content.resize(tree.nodes.size());
    for (std::size_t m = tree.nodes.size(); m-- > 0;) {
      for (const BvhChild& c : tree.nodes[m].child) {
        if (c.count > 0) {
          if (c.ref + std::size_t{c.count} > n) return "leaf range past the end";
          for (std::uint32_t p = c.ref; p < c.ref + c.count; ++p) {
            exact_content[m].grow(prim_box(p));
          }
        } else if (c.ref != CLBVH_INVALID) {
          if (c.ref <= m || c.ref >= tree.nodes.size()) return "child reference out of order";
          exact_content[m].grow(exact_content[c.ref]);
        }
      }
    }
  }

  if (tree.width > 2) return check_wide(tree, n, prim_box, exact, out);

  TreeFigures f;
  std::vector<int> covered(n, 0);
  std::vector<int> visited(tree.nodes.size(), 0);
  double cost = 0.0;
  // Returns the box of a child after checking its subtree (iterative would be kinder to deep
  // trees, but the validator's trees stay below a few hundred levels).
  struct Item {
    std::uint32_t ref, count;
    std::size_t depth;
  };
  std::vector<Item> todo{{tree.info.root, tree.info.root_count, 0}};
  Box root_box;
  root_box.lo = {tree.info.root_lo[0], tree.info.root_lo[1], tree.info.root_lo[2]};
  root_box.hi = {tree.info.root_hi[0], tree.info.root_hi[1], tree.info.root_hi[2]};
  std::vector<Box> expected_child_box;  // unused for simplicity
  while (!todo.empty()) {
    const Item it = todo.back();
    todo.pop_back();
    if (it.count > 0) {
      if (it.ref + std::size_t{it.count} > n) return "leaf range past the end";
      for (std::uint32_t p = it.ref; p < it.ref + it.count; ++p) {
        if (covered[p]++) {
          err << "sorted position " << p << " is in two leaves";
          return err.str();
        }
      }
      ++f.leaves;
      f.max_leaf = std::max<std::size_t>(f.max_leaf, it.count);
      f.depth = std::max(f.depth, it.depth);
      continue;
    }
    if (it.ref >= tree.nodes.size()) {
      err << "node reference " << it.ref << " out of range";
      return err.str();
    }
    if (visited[it.ref]++) {
      err << "node " << it.ref << " is reached twice";
      return err.str();
    }
    ++f.inner;
    const auto& node = tree.nodes[it.ref];
    for (int side = 0; side < 2; ++side) {
      const BvhChild& c = node.child[side];
      if (c.count == 0 && c.ref == CLBVH_INVALID) {
        if (tree.implicit && side == 1) continue;  // the right edge of an implicit tree
        err << "node " << it.ref << " has no child " << side;
        return err.str();
      }
      // The box must enclose (or equal) what the child holds.
      Box content;
      if (c.count > 0) {
        if (c.ref + std::size_t{c.count} > n) return "leaf range past the end";
        for (std::uint32_t p = c.ref; p < c.ref + c.count; ++p) content.grow(prim_box(p));
        cost += box_of(c).area() * c.count;
      } else {
        if (c.ref >= tree.nodes.size()) return "child reference out of range";
        if (tree.quantized) {
          content = exact_content[c.ref];
        } else {
          for (const auto& g : tree.nodes[c.ref].child) {
            if (g.count > 0 || g.ref != CLBVH_INVALID) content.grow(box_of(g));
          }
        }
        cost += box_of(c).area();
      }
      const Box stored = box_of(c);
      if (!contains(stored, content) || (exact && !tree.quantized && !same(stored, content))) {
        err << "node " << it.ref << " child " << side << " box does not "
            << (exact ? "equal" : "enclose") << " its contents";
        return err.str();
      }
      todo.push_back({c.ref, c.count, it.depth + 1});
    }
  }
  for (std::size_t p = 0; p < n; ++p) {
    if (!covered[p]) {
      err << "sorted position " << p << " is in no leaf";
      return err.str();
    }
  }
  // The root box and the SAH cost (the root counts as an inner node when it is one).
  if (tree.info.root_count == 0) {
    cost += root_box.area();
  } else {
    cost += root_box.area() * tree.info.root_count;
  }
  f.sah_cost = root_box.area() > 0 ? cost / root_box.area() : static_cast<double>(f.leaves);
  if (f.inner != tree.info.inner_nodes || f.leaves != tree.info.leaves ||
      f.depth != tree.info.depth) {
    err << "figures disagree: walked " << f.inner << " inner / " << f.leaves << " leaves / depth "
        << f.depth << ", build reported " << tree.info.inner_nodes << " / " << tree.info.leaves
        << " / " << tree.info.depth;
    return err.str();
  }
  if (std::abs(f.sah_cost - tree.info.sah_cost) > 1e-3 * f.sah_cost) {
    err << "SAH cost " << tree.info.sah_cost << " reported, " << f.sah_cost << " recomputed";
    return err.str();
  }
  if (out) *out = f;
  return "";
}

}  // namespace clbvh::test
