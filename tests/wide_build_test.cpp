// The wide collapse (BuildOptions::width 4 and 8, kernels/build/wide.cl) against a host
// collapse of the same binary tree, node for node and bit for bit, and a validator of the
// wide format (kernels/types.h, "Wide BVHs") on the inputs that break builders; its
// determinism, its refit, its figures in Stats and its option errors. The compressed 8-wide
// nodes (BuildOptions::wide.compress) decoded on the host as the traversal decodes them, against
// the full tree of the same topology: every decoded box contains the exact one, by the
// format's rounding rule; their bytes, determinism, refit, fallback and option errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <glm/glm.hpp>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/reference.hpp"
#include "lib/wide.hpp"
#include "lib/workspace.hpp"
#include "tests/support/far_triangles.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

using detail::BvhNode;
using detail::TriVerts;
using test::test_context;

constexpr float kInf = std::numeric_limits<float>::infinity();

struct Variant {
  Builder builder;
  bool cluster_sah;
  const char* name;
};
constexpr Variant kVariants[] = {{Builder::Apetrei, false, "Apetrei"},
                                 {Builder::Hlbvh, false, "Hlbvh"},
                                 {Builder::Hlbvh, true, "Hlbvh cluster_sah"}};

BuildOptions options(const Variant& v, unsigned width, unsigned max_leaf = 4,
                     std::size_t local = 0) {
  BuildOptions o;
  o.builder = v.builder;
  o.hlbvh.cluster_sah = v.cluster_sah;
  o.width = width;
  o.max_leaf_size = max_leaf;
  o.local_size = local;
  return o;
}

Mesh coincident_triangles(std::size_t n) {
  Mesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.triangles.assign(n, glm::uvec3(0, 1, 2));
  return m;
}

struct NamedMesh {
  std::string name;
  Mesh mesh;
};

std::vector<NamedMesh> meshes() {
  std::vector<NamedMesh> out;
  for (std::size_t n = 1; n <= 9; ++n) {
    out.push_back({std::to_string(n) + " random triangles",
                   scenes::random_soup(n, static_cast<std::uint32_t>(100 + n), 0.5f)});
  }
  out.push_back({"64 coincident triangles", coincident_triangles(64)});
  out.push_back({"icosphere 2", scenes::icosphere(2)});
  out.push_back({"icosphere 4", scenes::icosphere(4)});
  out.push_back({"soup of 3001", scenes::random_soup(3001, 5)});
  out.push_back({"teapot in a stadium", scenes::dense_object_in_room(3)});
  return out;
}

// A wide tree downloaded from the device.
struct HostWide {
  unsigned width = 0;
  std::vector<std::uint32_t> level_first;
  std::vector<std::uint32_t> words;  // the nodes
  std::vector<float> leaf_tris;
  std::vector<std::uint32_t> order;
  detail::BuildInfo info{};

  std::size_t node_count() const { return level_first.empty() ? 0 : level_first.back(); }
  std::size_t at(std::size_t w) const { return w * 7 * width; }
  float coord(std::size_t w, unsigned s, unsigned k) const {  // k: lo.xyz 0-2, hi.xyz 3-5
    return std::bit_cast<float>(words[at(w) + k * width + s]);
  }
  std::uint32_t word(std::size_t w, unsigned s) const { return words[at(w) + 6 * width + s]; }
};

HostWide download_wide(const Bvh& bvh) {
  auto& ctx = test_context().impl();
  const auto& impl = bvh.impl();
  HostWide h;
  const detail::WideTree* tree = impl.wide();
  if (tree == nullptr) {
    ADD_FAILURE() << "not a wide tree";
    return h;
  }
  const std::size_t n = impl.prim_count;
  h.width = tree->width;
  h.level_first = tree->level_first;
  h.info = impl.info;
  h.words = ctx.download<std::uint32_t>(tree->nodes, h.node_count() * 7 * h.width, "wide nodes");
  h.leaf_tris = ctx.download<float>(tree->leaf_tris, 9 * n + CLBVH_WIDE_LEAF_PAD, "leaf tris");
  h.order = ctx.download<std::uint32_t>(impl.order, n, "order");
  return h;
}

struct Box {
  glm::vec3 lo{kInf};
  glm::vec3 hi{-kInf};
  void grow(const Box& b) {
    lo = glm::min(lo, b.lo);
    hi = glm::max(hi, b.hi);
  }
  double area() const {  // unscaled, in double: the validator's own SAH
    const glm::dvec3 e = glm::max(glm::dvec3(hi) - glm::dvec3(lo), glm::dvec3(0.0));
    return 2.0 * (e.x * e.y + e.y * e.z + e.z * e.x);
  }
};

bool same_bits(float a, float b) {
  return std::bit_cast<std::uint32_t>(a) == std::bit_cast<std::uint32_t>(b);
}

// The vertices of the triangle at sorted position p.
TriVerts sorted_triangle(const Mesh& mesh, const std::vector<std::uint32_t>& order, std::size_t p) {
  TriVerts t;
  const glm::uvec3 tri = mesh.triangles[order[p]];
  for (int v = 0; v < 3; ++v) {
    for (int k = 0; k < 3; ++k) t.v[3 * v + k] = mesh.vertices[tri[v]][k];
  }
  return t;
}

Box triangle_box(const TriVerts& t) {
  const glm::vec3 a(t.v[0], t.v[1], t.v[2]), b(t.v[3], t.v[4], t.v[5]), c(t.v[6], t.v[7], t.v[8]);
  return {glm::min(glm::min(a, b), c), glm::max(glm::max(a, b), c)};
}

struct WideFigures {
  std::size_t nodes = 0;
  std::size_t leaves = 0;
  std::size_t depth = 0;
  double sah_cost = 0.0;
  Box root;
};

// The first broken invariant of the wide tree over `mesh`, or "": every sorted position in
// exactly one leaf of 1..W primitives whose lane-wise triangles are the mesh's at those
// positions; every child box the exact union of what it holds (as numbers); every node but the root
// named by exactly one slot of the level above; a node of fewer than W children only where none of
// them could be opened; missing children as (+inf, -inf) with CLBVH_INVALID.
std::string check_wide(const Mesh& mesh, const HostWide& h, WideFigures* out) {
  std::ostringstream err;
  const std::size_t n = mesh.triangles.size();
  const unsigned width = h.width;
  const std::size_t nodes = h.node_count();
  if (width != 4 && width != 8) return "width " + std::to_string(width);
  if (h.level_first.size() < 2 || h.level_first[0] != 0 || h.level_first[1] != 1) {
    return "level 0 is not the root alone";
  }
  if (h.order.size() != n || h.leaf_tris.size() != 9 * n + CLBVH_WIDE_LEAF_PAD) {
    return "wrong array sizes";
  }
  std::vector<int> seen(n, 0);
  for (const std::uint32_t prim : h.order) {
    if (prim >= n || seen[prim]++ != 0) return "order is not a permutation";
  }
  std::fill(seen.begin(), seen.end(), 0);
  for (std::size_t k = 9 * n; k < h.leaf_tris.size(); ++k) {
    if (!std::isfinite(h.leaf_tris[k])) return "padding is not finite";
  }
  std::vector<Box> box(nodes);
  std::vector<int> parents(nodes, 0);
  double cost = 0.0;
  WideFigures f;
  f.nodes = nodes;
  f.depth = h.level_first.size() - 1;
  for (std::size_t l = f.depth; l-- > 0;) {
    const std::size_t next_begin = h.level_first[l + 1];
    const std::size_t next_end = l + 2 < h.level_first.size() ? h.level_first[l + 2] : nodes;
    for (std::size_t w = h.level_first[l]; w < h.level_first[l + 1]; ++w) {
      unsigned children = 0;
      bool any_internal = false;
      for (unsigned s = 0; s < width; ++s) {
        const std::uint32_t word = h.word(w, s);
        Box slot;
        for (unsigned k = 0; k < 3; ++k) {
          slot.lo[k] = h.coord(w, s, k);
          slot.hi[k] = h.coord(w, s, 3 + k);
        }
        err << "node " << w << " (level " << l << ") slot " << s << ": ";
        Box want;
        if (word == CLBVH_INVALID) {
          for (unsigned k = 0; k < 3; ++k) {
            if (slot.lo[k] != kInf || slot.hi[k] != -kInf)
              return err.str() + "empty, not (+inf, -inf)";
          }
          continue;
        }
        ++children;
        if ((word & CLBVH_WIDE_LEAF_BIT) != 0) {
          const std::uint32_t first = CLBVH_WIDE_LEAF_FIRST(word);
          const std::uint32_t count = CLBVH_WIDE_LEAF_COUNT(word);
          if (count > width || first + count > n) return err.str() + "leaf out of range";
          for (std::uint32_t j = 0; j < count; ++j) {
            if (seen[first + j]++ != 0) return err.str() + "position in two leaves";
            const TriVerts t = sorted_triangle(mesh, h.order, first + j);
            for (unsigned k = 0; k < 9; ++k) {
              if (!same_bits(h.leaf_tris[9 * std::size_t{first} + k * count + j], t.v[k])) {
                return err.str() + "leaf triangle " + std::to_string(j) + " component " +
                       std::to_string(k) + " differs";
              }
            }
            want.grow(triangle_box(t));
          }
          ++f.leaves;
          cost += want.area() * count;
        } else {
          any_internal = true;
          if (word < next_begin || word >= next_end)
            return err.str() + "child not in the next level";
          if (parents[word]++ != 0) return err.str() + "node named twice";
          want = box[word];
        }
        for (unsigned k = 0; k < 3; ++k) {
          if (slot.lo[k] != want.lo[k] || slot.hi[k] != want.hi[k]) {
            return err.str() + "box is not the exact union of its contents";
          }
        }
        box[w].grow(want);
        err.str("");
      }
      err.str("");
      if (children == 0) return "node " + std::to_string(w) + " has no child";
      if (children < width && any_internal) {
        return "node " + std::to_string(w) + " has free slots and an internal child";
      }
      cost += box[w].area();
    }
  }
  for (std::size_t p = 0; p < n; ++p) {
    if (seen[p] != 1) return "position " + std::to_string(p) + " in no leaf";
  }
  for (std::size_t w = 1; w < nodes; ++w) {
    if (parents[w] != 1) return "node " + std::to_string(w) + " has no parent";
  }
  f.root = box[0];
  f.sah_cost = f.root.area() > 0 ? cost / f.root.area() : static_cast<double>(f.leaves);
  if (out) *out = f;
  return "";
}

// Validates the wide tree of `bvh` and its figures (Stats, the build info).
void expect_sound(const Mesh& mesh, const Bvh& bvh, unsigned width) {
  const HostWide h = download_wide(bvh);
  WideFigures f;
  ASSERT_EQ(check_wide(mesh, h, &f), "");
  const Bvh::Stats& st = bvh.stats();
  EXPECT_EQ(st.width, width);
  EXPECT_EQ(h.width, width);
  EXPECT_EQ(st.nodes, f.nodes);
  EXPECT_EQ(st.leaves, f.leaves);
  EXPECT_EQ(st.depth, f.depth);
  EXPECT_NEAR(st.sah_cost, f.sah_cost, 1e-4 * f.sah_cost);
  EXPECT_EQ(h.info.root, 0u);
  EXPECT_EQ(h.info.root_count, 0u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(h.info.root_lo[k], f.root.lo[k]) << "root box";
    EXPECT_EQ(h.info.root_hi[k], f.root.hi[k]) << "root box";
  }
  // Stats::bytes: the order, the wide nodes and the leaf triangles; no binary node, no keys,
  // no sorted triangles.
  const auto& impl = bvh.impl();
  EXPECT_EQ(impl.binary(), nullptr);
  EXPECT_EQ(impl.tris.capacity, 0u);
  const detail::WideTree& tree = *impl.wide();
  const std::size_t n = mesh.triangles.size();
  EXPECT_EQ(tree.nodes.capacity, std::max<std::size_t>(16, f.nodes * 7 * width * 4));
  EXPECT_EQ(tree.leaf_tris.capacity, (9 * n + CLBVH_WIDE_LEAF_PAD) * 4);
  EXPECT_EQ(st.bytes, sizeof(detail::BuildInfo) + impl.order.capacity + tree.nodes.capacity +
                          tree.leaf_tris.capacity);
}

// The area of kernels/build/shared.h (box_area, area_scale), the collapse's choice.
float area_scale(const detail::SceneBounds& b) {
  const float m = std::max({b.scene_hi[0] - b.scene_lo[0], b.scene_hi[1] - b.scene_lo[1],
                            b.scene_hi[2] - b.scene_lo[2]});
  const float s = m > 0.0f ? 1.0f / m : 1.0f;
  return std::isinf(s) ? std::numeric_limits<float>::max() : s;
}
float box_area(const detail::BvhChild& c, float scale) {
  float e[3];
  for (int k = 0; k < 3; ++k) e[k] = std::max(c.hi[k] - c.lo[k], 0.0f) * scale;
  return 2.0f * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0]);
}

// The collapse of the binary tree `bin` on the host (its rule: build/wide.cl), as words and
// lane-wise triangles in the device's layout.
HostWide host_collapse(const Mesh& mesh, const test::HostTree& bin, unsigned width) {
  using detail::BvhChild;
  const float scale = area_scale(ref::scene_bounds(mesh));
  const std::size_t n = mesh.triangles.size();
  HostWide h;
  h.width = width;
  h.order = bin.order;
  h.leaf_tris.assign(9 * n + CLBVH_WIDE_LEAF_PAD, 0.0f);
  h.level_first = {0};
  const auto missing = [](const BvhChild& c) { return c.count == 0 && c.ref == CLBVH_INVALID; };
  std::vector<std::uint32_t> level = {bin.info.root};
  while (!level.empty()) {
    std::vector<std::uint32_t> next;
    const std::uint32_t next_first =
        h.level_first.back() + static_cast<std::uint32_t>(level.size());
    for (std::size_t i = 0; i < level.size(); ++i) {
      std::vector<BvhChild> slots;
      if (h.level_first.size() == 1 && bin.info.root_count > 0) {
        slots.push_back(BvhChild{{0, 0, 0}, bin.info.root, {0, 0, 0}, bin.info.root_count});
      } else {
        for (const BvhChild& c : bin.nodes[level[i]].child) {
          if (!missing(c)) slots.push_back(c);
        }
        while (slots.size() < width) {
          std::size_t best = slots.size();
          float best_area = -1.0f;
          for (std::size_t s = 0; s < slots.size(); ++s) {
            const float a = box_area(slots[s], scale);
            if (slots[s].count == 0 && a > best_area) {
              best = s;
              best_area = a;
            }
          }
          if (best == slots.size()) break;
          const BvhNode& opened = bin.nodes[slots[best].ref];
          slots[best] = opened.child[0];
          slots.push_back(opened.child[1]);
        }
      }
      const std::size_t base = h.words.size();
      h.words.resize(base + 7 * width);
      for (unsigned s = 0; s < width; ++s) {
        Box b;
        std::uint32_t word = CLBVH_INVALID;
        if (s < slots.size()) {
          const BvhChild& c = slots[s];
          if (c.count > 0) {
            word = CLBVH_WIDE_LEAF(c.ref, c.count);
            for (std::uint32_t j = 0; j < c.count; ++j) {
              const TriVerts t = sorted_triangle(mesh, bin.order, c.ref + j);
              for (unsigned k = 0; k < 9; ++k) {
                h.leaf_tris[9 * std::size_t{c.ref} + k * c.count + j] = t.v[k];
              }
              b.grow(triangle_box(t));
            }
          } else {
            word = next_first + static_cast<std::uint32_t>(next.size());
            next.push_back(c.ref);
            b.lo = glm::vec3(c.lo[0], c.lo[1], c.lo[2]);
            b.hi = glm::vec3(c.hi[0], c.hi[1], c.hi[2]);
          }
        }
        for (unsigned k = 0; k < 3; ++k) {
          h.words[base + k * width + s] = std::bit_cast<std::uint32_t>(b.lo[k]);
          h.words[base + (3 + k) * width + s] = std::bit_cast<std::uint32_t>(b.hi[k]);
        }
        h.words[base + 6 * width + s] = word;
      }
    }
    h.level_first.push_back(next_first);
    level = std::move(next);
  }
  return h;
}

// How first_difference compares box coordinates: bit for bit (two device runs), or as numbers
// (the device against the host: which zero min(+0, -0) returns is the implementation's).
enum class Boxes { Bits, Numbers };

// The first word, or float of the leaf triangles, where two wide trees differ, or "".
std::string first_difference(const HostWide& a, const HostWide& b, Boxes boxes = Boxes::Bits) {
  if (a.level_first != b.level_first) return "the levels differ";
  if (a.words.size() != b.words.size()) return "the node counts differ";
  for (std::size_t i = 0; i < a.words.size(); ++i) {
    const bool box = i % (7 * a.width) < 6 * a.width;
    const bool same = box && boxes == Boxes::Numbers
                          ? std::bit_cast<float>(a.words[i]) == std::bit_cast<float>(b.words[i])
                          : a.words[i] == b.words[i];
    if (!same) {
      return "node " + std::to_string(i / (7 * a.width)) + " word " +
             std::to_string(i % (7 * a.width)) + ": " + std::to_string(a.words[i]) + " vs " +
             std::to_string(b.words[i]);
    }
  }
  const std::size_t tri_floats = a.leaf_tris.size() - CLBVH_WIDE_LEAF_PAD;
  if (a.leaf_tris.size() != b.leaf_tris.size() ||
      std::memcmp(a.leaf_tris.data(), b.leaf_tris.data(), tri_floats * sizeof(float)) != 0) {
    return "the leaf triangles differ";
  }
  return "";
}

// The wide build of `mesh` is sound, and the collapse stage (detail::build_wide) of the same
// builder's binary tree of the same leaf size equals the host collapse of that tree, word for
// word. build() does not keep the binary tree it collapses, and makes its leaves by the SAH of
// vector leaf tests (leaf_sah_cost with lanes = width), which no width-2 build reproduces: the
// stage runs here on a width-2 build.
void expect_collapse(const Mesh& mesh, const Variant& v, unsigned width, unsigned max_leaf) {
  const Bvh wide = build(test_context(), mesh, options(v, width, max_leaf));
  expect_sound(mesh, wide, width);
  Bvh binary = build(test_context(), mesh, options(v, 2, std::min(max_leaf, width)));
  const HostWide want = host_collapse(mesh, test::download(test_context(), binary), width);
  auto& ctx = test_context().impl();
  detail::build_wide(ctx, detail::workspace(ctx), binary.impl(), width, false);
  EXPECT_EQ(first_difference(download_wide(binary), want, Boxes::Numbers), "");
}

TEST(WideBuild, CollapseMatchesTheHostCollapseAndIsSound) {
  for (const NamedMesh& m : meshes()) {
    for (const Variant& v : kVariants) {
      for (const unsigned width : {4u, 8u}) {
        // Leaves of up to 4 and, at width 8, of up to 8 (the widest leaf word).
        for (const unsigned max_leaf : {4u, width}) {
          SCOPED_TRACE(m.name + ", " + v.name + ", width " + std::to_string(width) +
                       ", max_leaf_size " + std::to_string(max_leaf));
          expect_collapse(m.mesh, v, width, max_leaf);
          if (HasFailure()) return;
          if (width == 4) break;  // max_leaf 4 only
        }
      }
    }
  }
}

// Local size 4 also scans the levels of more than 64 nodes in segments (host/radix_sort.hpp,
// scan_uints).
TEST(WideBuild, BytesAreTheSameEveryRunAndEveryWorkGroupSize) {
  const Mesh mesh = scenes::random_soup(20000, 31);
  for (const Variant& v : kVariants) {
    for (const unsigned width : {4u, 8u}) {
      SCOPED_TRACE(std::string(v.name) + ", width " + std::to_string(width));
      const Bvh first = build(test_context(), mesh, options(v, width));
      expect_sound(mesh, first, width);
      const HostWide a = download_wide(first);
      const HostWide b = download_wide(build(test_context(), mesh, options(v, width)));
      EXPECT_EQ(first_difference(a, b), "") << "two builds";
      for (const std::size_t local : {4u, 32u}) {  // 32: within llvmpipe's morton_codes30
        const HostWide c = download_wide(build(test_context(), mesh, options(v, width, 4, local)));
        EXPECT_EQ(first_difference(a, c), "") << "local size " << local;
      }
    }
  }
}

// Refit of the wide build of `mesh` to a twisted copy: the same topology with the exact boxes
// of the moved triangles; refit back to `mesh`: the build's bytes and figures.
void expect_refit(const Mesh& mesh, const Variant& v, unsigned width) {
  Bvh bvh = build(test_context(), mesh, options(v, width));
  const HostWide built = download_wide(bvh);
  const Bvh::Stats before = bvh.stats();
  Mesh moved = mesh;
  for (auto& p : moved.vertices) {  // stretch and twist
    const float a = 2.0f * p.y;
    p = {p.x * std::cos(a) - p.z * std::sin(a), 3.0f * p.y, p.x * std::sin(a) + p.z * std::cos(a)};
  }
  refit(test_context(), bvh, moved.vertices);
  const HostWide after = download_wide(bvh);
  EXPECT_EQ(after.level_first, built.level_first);
  for (std::size_t w = 0; w < built.node_count(); ++w) {
    for (unsigned s = 0; s < width; ++s) {
      ASSERT_EQ(after.word(w, s), built.word(w, s)) << "the topology changed at node " << w;
    }
  }
  expect_sound(moved, bvh, width);
  EXPECT_EQ(bvh.stats().nodes, before.nodes);
  refit(test_context(), bvh, mesh.vertices);
  EXPECT_EQ(first_difference(download_wide(bvh), built), "") << "refit to the original";
  EXPECT_EQ(bvh.stats().sah_cost, before.sah_cost);
  EXPECT_EQ(bvh.stats().bytes, before.bytes);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(bvh.impl().info.root_lo[k], built.info.root_lo[k]);
    EXPECT_EQ(bvh.impl().info.root_hi[k], built.info.root_hi[k]);
  }
}

TEST(WideBuild, RefitGivesTheExactBoxesOfTheSameTopologyAndRestoresTheBuild) {
  const Mesh mesh = scenes::icosphere(4);
  for (const Variant& v : kVariants) {
    for (const unsigned width : {4u, 8u}) {
      SCOPED_TRACE(std::string(v.name) + ", width " + std::to_string(width));
      expect_refit(mesh, v, width);
    }
  }
}

// Small inputs of the tests above, for the slow implementations (Oclgrind, Rusticl on
// llvmpipe): a leaf root, a few levels, coincident triangles; both widths, every builder.
TEST(WideBuild, SmallMeshesCollapseAndRefit) {
  const NamedMesh small[] = {{"1 triangle", scenes::random_soup(1, 3, 0.5f)},
                             {"6 triangles", scenes::random_soup(6, 4, 0.5f)},
                             {"16 coincident triangles", coincident_triangles(16)},
                             {"icosphere 1", scenes::icosphere(1)},
                             {"soup of 300", scenes::random_soup(300, 8)}};
  for (const NamedMesh& m : small) {
    for (const Variant& v : kVariants) {
      for (const unsigned width : {4u, 8u}) {
        SCOPED_TRACE(m.name + ", " + v.name + ", width " + std::to_string(width));
        expect_collapse(m.mesh, v, width, width);
        expect_refit(m.mesh, v, width);
        if (HasFailure()) return;
      }
    }
  }
}

TEST(WideBuild, ReportsTheCollapseTime) {
  const Mesh mesh = scenes::icosphere(3);
  const Bvh wide = build(test_context(), mesh, options(kVariants[0], 4));
  EXPECT_GT(wide.stats().stages.collapse_ms, 0.0);
  const Bvh binary = build(test_context(), mesh, options(kVariants[0], 2));
  EXPECT_EQ(binary.stats().stages.collapse_ms, 0.0);
  EXPECT_EQ(binary.stats().width, 2u);
}

// build() of `o` throws an InvalidArgument Error naming `option`.
void expect_option_error(const Mesh& mesh, const BuildOptions& o, const std::string& option,
                         const std::string& what) {
  try {
    build(test_context(), mesh, o);
    ADD_FAILURE() << what << " built";
  } catch (const Error& e) {
    EXPECT_EQ(e.option, option) << e.what();
    EXPECT_EQ(e.kind, ErrorKind::InvalidArgument) << e.what();
  }
}

TEST(WideBuild, WidthsOtherThan2_4_8AndImplicitWideTreesAreErrors) {
  const Mesh mesh = scenes::icosphere(1);
  for (const unsigned width : {1u, 3u, 16u}) {
    expect_option_error(mesh, options(kVariants[0], width), "BuildOptions::width",
                        "width " + std::to_string(width));
  }
  BuildOptions o;
  o.builder = Builder::Implicit;
  o.width = 4;
  expect_option_error(mesh, o, "BuildOptions::width", "an implicit tree of width 4");
}

// A caller who asks for the Stackless hash at build gets the binary tree it needs when the
// width is Auto, and an explicit wide tree without a hash (the wide kernel runs Stackless).
TEST(WideBuild, HashAtBuildKeepsAutoBinaryAndAnExplicitWidthWide) {
  const Mesh mesh = scenes::icosphere(2);
  BuildOptions o;
  o.stackless.hash_at_build = true;
  const Bvh auto_width = build(test_context(), mesh, o);
  EXPECT_EQ(auto_width.stats().width, 2u);
  EXPECT_FALSE(auto_width.stats().stackless.fallback);
  EXPECT_GT(auto_width.stats().stackless.hash_bytes, 0u);
  o.width = 4;
  const Bvh wide = build(test_context(), mesh, o);
  EXPECT_EQ(wide.stats().width, 4u);
  EXPECT_TRUE(wide.stats().stackless.fallback);
}

// ---- Compressed 8-wide nodes (kernels/types.h, "Compressed 8-wide nodes") -----------------

// A compressed tree downloaded from the device; planes decoded as trace/wide.cl's wide_fetch
// does: p_a + (float)q * 2^e_a, the product exact (8-bit q, a power of two), so whether the
// host compiler fuses it does not matter while the product is finite (checked below).
struct HostCompressed {
  std::vector<std::uint32_t> level_first;
  std::vector<std::uint32_t> words;
  std::vector<float> leaf_tris;

  std::size_t node_count() const { return level_first.empty() ? 0 : level_first.back(); }
  const std::uint32_t* node(std::size_t w) const {
    return words.data() + w * CLBVH_WIDE_COMPRESSED_WORDS;
  }
  float origin(std::size_t w, unsigned a) const { return std::bit_cast<float>(node(w)[a]); }
  std::uint32_t biased(std::size_t w, unsigned a) const { return (node(w)[3] >> (8 * a)) & 0xFF; }
  std::uint8_t q(std::size_t w, unsigned k, unsigned c) const {  // k: lo.xyz 0-2, hi.xyz 3-5
    std::uint8_t b;
    std::memcpy(&b, reinterpret_cast<const std::uint8_t*>(node(w) + 4) + 8 * k + c, 1);
    return b;
  }
  float plane(std::size_t w, unsigned k, unsigned c) const {
    return decode(origin(w, k % 3), biased(w, k % 3), q(w, k, c));
  }
  std::uint32_t word(std::size_t w, unsigned c) const { return node(w)[16 + c]; }
  static float decode(float p, std::uint32_t biased, unsigned q) {
    return p + static_cast<float>(q) * std::bit_cast<float>(biased << 23);
  }
};

HostCompressed download_compressed(const Bvh& bvh) {
  auto& ctx = test_context().impl();
  const auto& impl = bvh.impl();
  HostCompressed h;
  const detail::WideTree* tree = impl.wide();
  if (tree == nullptr || !tree->compressed || tree->width != 8) {
    ADD_FAILURE() << "not a compressed 8-wide tree";
    return h;
  }
  h.level_first = tree->level_first;
  h.words = ctx.download<std::uint32_t>(tree->nodes, h.node_count() * CLBVH_WIDE_COMPRESSED_WORDS,
                                        "compressed wide nodes");
  h.leaf_tris = ctx.download<float>(
      tree->leaf_tris, 9 * std::size_t{impl.prim_count} + CLBVH_WIDE_LEAF_PAD, "leaf tris");
  return h;
}

// The first broken rule of compressed tree `c` against the full tree `full` of the same
// topology and exact boxes, or "": the same levels, child words and leaf triangles; each node's
// origin the lower corner of the union of its exact child boxes, each exponent byte in
// [1, 247] (2^e normal, 255 * 2^e finite) and the least from ilogb(extent) - 8 up whose plane
// 255 reaches the union's upper corner; each child's lo byte the largest whose plane is <= the
// exact lo, its hi byte the smallest whose plane is >= the exact hi (so the decoded box
// contains the exact one), the planes finite; missing children zero bytes. `sah` gets the SAH
// of the decoded boxes (cT = cI = 1, the root's exact box, over its area), in double.
std::string check_compressed(const HostCompressed& c, const HostWide& full, double* sah) {
  if (full.width != 8) return "the full tree is not 8-wide";
  if (c.level_first != full.level_first) return "the levels differ";
  if (c.words.size() != c.node_count() * CLBVH_WIDE_COMPRESSED_WORDS) return "wrong node words";
  if (c.leaf_tris.size() != full.leaf_tris.size() ||
      std::memcmp(c.leaf_tris.data(), full.leaf_tris.data(),
                  (c.leaf_tris.size() - CLBVH_WIDE_LEAF_PAD) * sizeof(float)) != 0) {
    return "the leaf triangles differ";
  }
  double cost = 0.0;
  Box root;
  for (std::size_t w = 0; w < c.node_count(); ++w) {
    const std::string at = "node " + std::to_string(w);
    Box u;
    for (unsigned s = 0; s < 8; ++s) {
      if (c.word(w, s) != full.word(w, s)) return at + " slot " + std::to_string(s) + ": word";
      if (full.word(w, s) == CLBVH_INVALID) continue;
      Box b;
      for (unsigned k = 0; k < 3; ++k) {
        b.lo[k] = full.coord(w, s, k);
        b.hi[k] = full.coord(w, s, 3 + k);
      }
      u.grow(b);
    }
    if (w == 0) root = u;
    if ((c.node(w)[3] >> 24) != 0) return at + ": byte 3 of word 3 is not 0";
    for (unsigned a = 0; a < 3; ++a) {
      const std::string axis = at + " axis " + std::to_string(a) + ": ";
      if (c.origin(w, a) != u.lo[a]) return axis + "the origin is not the box's lower corner";
      const std::uint32_t e = c.biased(w, a);
      if (e < 1 || e > 127 + 120) return axis + "exponent byte " + std::to_string(e);
      if (HostCompressed::decode(u.lo[a], e, 255) < u.hi[a]) return axis + "the grid is short";
      const float extent = u.hi[a] - u.lo[a];
      const int start = std::max(extent > 0 ? std::ilogb(extent) - 8 : -126, -126);
      const int ex = static_cast<int>(e) - 127;
      if (ex > start && HostCompressed::decode(u.lo[a], e - 1, 255) >= u.hi[a]) {
        return axis + "a smaller exponent reaches the box";
      }
    }
    for (unsigned s = 0; s < 8; ++s) {
      const std::string slot = at + " slot " + std::to_string(s) + ": ";
      const std::uint32_t word = c.word(w, s);
      if (word == CLBVH_INVALID) {
        for (unsigned k = 0; k < 6; ++k) {
          if (c.q(w, k, s) != 0) return slot + "a missing child's byte is not 0";
        }
        continue;
      }
      Box d;
      for (unsigned k = 0; k < 6; ++k) {
        const unsigned a = k % 3;
        const float exact = full.coord(w, s, k);
        const unsigned q = c.q(w, k, s);
        const float p = c.origin(w, a);
        const std::uint32_t e = c.biased(w, a);
        const float plane = c.plane(w, k, s);
        if (!std::isfinite(plane)) return slot + "a plane is not finite";
        if (k < 3) {
          if (plane > exact) return slot + "lo plane above the exact box";
          if (q < 255 && HostCompressed::decode(p, e, q + 1) <= exact) {
            return slot + "lo byte not the largest";
          }
          d.lo[a] = plane;
        } else {
          if (plane < exact) return slot + "hi plane below the exact box";
          if (q > 0 && HostCompressed::decode(p, e, q - 1) >= exact) {
            return slot + "hi byte not the smallest";
          }
          d.hi[a] = plane;
        }
      }
      cost += d.area() * ((word & CLBVH_WIDE_LEAF_BIT) != 0 ? CLBVH_WIDE_LEAF_COUNT(word) : 1);
    }
  }
  cost += root.area();
  if (sah) {
    *sah = root.area() > 0 ? cost / root.area() : static_cast<double>(full.info.leaves);
  }
  return "";
}

BuildOptions compressed(const Variant& v, unsigned max_leaf = 4, std::size_t local = 0) {
  BuildOptions o = options(v, 8, max_leaf, local);
  o.wide.compress = true;
  return o;
}

// `comp` (compressed) against `full` (the same build uncompressed, or the same refit): the
// rules of check_compressed, the same figures but the SAH, which is that of the decoded boxes
// (at least the exact one's), and the bytes: 96 per node instead of 224, nothing else changed.
void expect_compressed(const Mesh& mesh, const Bvh& comp, const Bvh& full) {
  const HostWide f = download_wide(full);
  WideFigures figures;
  ASSERT_EQ(check_wide(mesh, f, &figures), "");
  double sah = 0.0;
  ASSERT_EQ(check_compressed(download_compressed(comp), f, &sah), "");
  const Bvh::Stats& st = comp.stats();
  const Bvh::Stats& fs = full.stats();
  EXPECT_TRUE(st.wide.compressed);
  EXPECT_FALSE(fs.wide.compressed);
  EXPECT_EQ(st.width, 8u);
  EXPECT_EQ(st.nodes, fs.nodes);
  EXPECT_EQ(st.leaves, fs.leaves);
  EXPECT_EQ(st.depth, fs.depth);
  EXPECT_NEAR(st.sah_cost, sah, 1e-4 * sah);
  EXPECT_GE(st.sah_cost, fs.sah_cost * (1.0 - 1e-5));
  const auto& impl = comp.impl();
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(impl.info.root_lo[k], f.info.root_lo[k]) << "root box";
    EXPECT_EQ(impl.info.root_hi[k], f.info.root_hi[k]) << "root box";
  }
  const detail::WideTree& tree = *impl.wide();
  EXPECT_EQ(tree.nodes.capacity,
            std::max<std::size_t>(16, figures.nodes * CLBVH_WIDE_COMPRESSED_WORDS * 4));
  EXPECT_EQ(st.bytes, sizeof(detail::BuildInfo) + impl.order.capacity + tree.nodes.capacity +
                          tree.leaf_tris.capacity);
  EXPECT_EQ(fs.bytes - st.bytes, figures.nodes * (224 - 96));
}

TEST(WideCompress, DecodedBoxesContainTheExactOnesByTheRoundingRule) {
  for (const NamedMesh& m : meshes()) {
    for (const Variant& v : kVariants) {
      for (const unsigned max_leaf : {4u, 8u}) {
        SCOPED_TRACE(m.name + ", " + v.name + ", max_leaf_size " + std::to_string(max_leaf));
        const Bvh comp = build(test_context(), m.mesh, compressed(v, max_leaf));
        const Bvh full = build(test_context(), m.mesh, options(v, 8, max_leaf));
        expect_compressed(m.mesh, comp, full);
        if (HasFailure()) return;
      }
    }
  }
}

// Bytes per node and per triangle on two meshes, compressed and not (the figures go to the
// log), and the width Auto takes with compress.
TEST(WideCompress, AutoWidthIsEightAndTheNodesShrink) {
  for (const NamedMesh& m : {NamedMesh{"icosphere 4", scenes::icosphere(4)},
                             NamedMesh{"teapot in a stadium", scenes::dense_object_in_room(3)}}) {
    BuildOptions o;
    o.wide.compress = true;
    const Bvh comp = build(test_context(), m.mesh, o);
    EXPECT_EQ(comp.stats().width, 8u);
    EXPECT_TRUE(comp.stats().wide.compressed);
    BuildOptions f;
    f.builder = comp.stats().builder;
    f.width = 8;
    const Bvh full = build(test_context(), m.mesh, f);
    expect_compressed(m.mesh, comp, full);
    const double n = static_cast<double>(m.mesh.triangles.size());
    const auto per = [&](const Bvh& b) {
      return static_cast<double>(b.impl().wide()->nodes.capacity) /
             static_cast<double>(b.stats().nodes);
    };
    std::printf(
        "[   NOTE   ] %-20s %6zu nodes: %5.1f B/node %5.1f B/tri compressed, %5.1f B/node"
        " %5.1f B/tri full; SAH %.2f vs %.2f\n",
        m.name.c_str(), comp.stats().nodes, per(comp), static_cast<double>(comp.stats().bytes) / n,
        per(full), static_cast<double>(full.stats().bytes) / n, comp.stats().sah_cost,
        full.stats().sah_cost);
    EXPECT_EQ(per(comp), 96.0);
    EXPECT_EQ(per(full), 224.0);
  }
}

TEST(WideCompress, BytesAreTheSameEveryRunAndEveryWorkGroupSize) {
  const Mesh mesh = scenes::random_soup(20000, 31);
  for (const Variant& v : kVariants) {
    SCOPED_TRACE(v.name);
    const HostCompressed a = download_compressed(build(test_context(), mesh, compressed(v)));
    const HostCompressed b = download_compressed(build(test_context(), mesh, compressed(v)));
    EXPECT_EQ(a.level_first, b.level_first);
    EXPECT_TRUE(a.words == b.words) << "two builds";
    for (const std::size_t local : {4u, 32u}) {
      const HostCompressed c =
          download_compressed(build(test_context(), mesh, compressed(v, 4, local)));
      EXPECT_TRUE(a.words == c.words) << "local size " << local;
      EXPECT_TRUE(a.leaf_tris == c.leaf_tris) << "local size " << local;
    }
  }
}

// The twisted copy of expect_refit.
Mesh twisted(const Mesh& mesh) {
  Mesh moved = mesh;
  for (auto& p : moved.vertices) {
    const float a = 2.0f * p.y;
    p = {p.x * std::cos(a) - p.z * std::sin(a), 3.0f * p.y, p.x * std::sin(a) + p.z * std::cos(a)};
  }
  return moved;
}

// Refit of a compressed tree: the compression of the exact boxes of the moved triangles (those
// of the full tree refit alike), the same topology; refit back: the build's bytes and figures.
void expect_compressed_refit(const Mesh& mesh, const Variant& v, std::size_t local = 0) {
  Bvh comp = build(test_context(), mesh, compressed(v, 4, local));
  Bvh full = build(test_context(), mesh, options(v, 8, 4, local));
  const HostCompressed built = download_compressed(comp);
  const Bvh::Stats before = comp.stats();
  const Mesh moved = twisted(mesh);
  refit(test_context(), comp, moved.vertices);
  refit(test_context(), full, moved.vertices);
  expect_compressed(moved, comp, full);
  refit(test_context(), comp, mesh.vertices);
  const HostCompressed back = download_compressed(comp);
  EXPECT_TRUE(back.words == built.words) << "refit to the original";
  EXPECT_TRUE(back.leaf_tris == built.leaf_tris) << "refit to the original";
  EXPECT_EQ(comp.stats().sah_cost, before.sah_cost);
  EXPECT_EQ(comp.stats().bytes, before.bytes);
  EXPECT_TRUE(comp.stats().wide.compressed);
}

TEST(WideCompress, RefitCompressesTheExactBoxesOfTheMovedTriangles) {
  const Mesh mesh = scenes::icosphere(4);
  for (const Variant& v : kVariants) {
    SCOPED_TRACE(v.name);
    expect_compressed_refit(mesh, v);
  }
}

// Where a node has no grid, the tree keeps its full nodes: Stats says so, the bytes are the
// full tree's (the traversal: tests/wide_trace_test.cpp); a compressed tree refit out there
// becomes full, and stays full when refit back.
TEST(WideCompress, NodesBeyondTheGridKeepTheTreeFull) {
  // Two small triangles at x = -/+1.7e38: the root's x extent needs steps of 2^121, beyond the
  // grid (255 * 2^120 < FLT_MAX); at -/+3 they fit.
  const Mesh far = test::sphere_with_far_triangles(1.7e38f);
  const Mesh near = test::sphere_with_far_triangles(3.0f);
  for (const Variant& v : kVariants) {
    SCOPED_TRACE(v.name);
    const Bvh comp = build(test_context(), far, compressed(v));
    const Bvh full = build(test_context(), far, options(v, 8));
    EXPECT_FALSE(comp.stats().wide.compressed);
    EXPECT_FALSE(comp.impl().wide()->compressed);
    expect_sound(far, comp, 8);
    EXPECT_EQ(first_difference(download_wide(comp), download_wide(full)), "");
    EXPECT_EQ(comp.stats().bytes, full.stats().bytes);
    EXPECT_EQ(comp.stats().sah_cost, full.stats().sah_cost);

    Bvh moving = build(test_context(), near, compressed(v));
    Bvh moving_full = build(test_context(), near, options(v, 8));
    expect_compressed(near, moving, moving_full);
    refit(test_context(), moving, far.vertices);
    EXPECT_FALSE(moving.stats().wide.compressed);
    expect_sound(far, moving, 8);
    EXPECT_EQ(moving.stats().bytes, moving_full.stats().bytes);
    refit(test_context(), moving, near.vertices);
    EXPECT_FALSE(moving.stats().wide.compressed) << "a tree that fell back stays full";
    expect_sound(near, moving, 8);
  }
}

TEST(WideCompress, WidthOtherThan8AndImplicitAreErrors) {
  const Mesh mesh = scenes::icosphere(1);
  for (const unsigned width : {2u, 4u}) {
    BuildOptions o = compressed(kVariants[0]);
    o.width = width;
    expect_option_error(mesh, o, "BuildOptions::width",
                        "wide.compress with width " + std::to_string(width));
  }
  BuildOptions o;
  o.builder = Builder::Implicit;
  o.wide.compress = true;
  expect_option_error(mesh, o, "BuildOptions::wide.compress", "wide.compress with Implicit");
}

// Small inputs of the tests above, for the slow implementations (Oclgrind, Rusticl on
// llvmpipe): a leaf root, a few levels, flat and coincident boxes; every builder.
TEST(WideCompress, SmallMeshesCompressAndRefit) {
  const NamedMesh small[] = {{"1 triangle", scenes::random_soup(1, 3, 0.5f)},
                             {"6 triangles", scenes::random_soup(6, 4, 0.5f)},
                             {"16 coincident triangles", coincident_triangles(16)},
                             {"icosphere 1", scenes::icosphere(1)},
                             {"soup of 300", scenes::random_soup(300, 8)}};
  for (const NamedMesh& m : small) {
    for (const Variant& v : kVariants) {
      SCOPED_TRACE(m.name + ", " + v.name);
      expect_compressed(m.mesh, build(test_context(), m.mesh, compressed(v, 8)),
                        build(test_context(), m.mesh, options(v, 8, 8)));
      expect_compressed_refit(m.mesh, v, 4);
      if (HasFailure()) return;
    }
  }
}

}  // namespace
}  // namespace clbvh
