// Builder::Implicit (kernels/build/oibvh.cl, lib/implicit.cpp, the index map in kernels/types.h):
//   ImplicitIndex.*  the index map the kernels use against a naive construction: an explicit
//                    perfect tree with the virtual nodes marked, then compacted;
//   Implicit.*       boxes against a serial CPU reference, figures, the leaf-size choice, and
//                    both traversals against each other and the brute-force oracle on every
//                    scene of the suite and every leaf size; tiny meshes; refit.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "kernels/types.h"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/traversal_cases.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

using detail::OibvhShape;

constexpr float kInf = std::numeric_limits<float>::infinity();

// --- The naive construction ------------------------------------------------------------------

// The perfect tree over t = ceil(n / b) leaves built explicitly: every node of the 2^(L+1) - 1
// of the perfect tree of 2^L leaves (L the least with 2^L >= t), in level order, marked real
// when its subtree holds a real leaf, then numbered in level order skipping the virtual ones.
struct NaiveTree {
  std::uint32_t leaves = 0;
  std::uint32_t levels = 0;             // L
  std::vector<std::uint32_t> mem;       // implicit index -> memory index, or ~0u for virtual
  std::vector<std::uint32_t> first;     // implicit index -> first sorted position under it
  std::vector<std::uint32_t> end;       // implicit index -> one past the last
  std::vector<std::uint32_t> implicit;  // memory index -> implicit index
};

NaiveTree naive_tree(std::uint32_t n, std::uint32_t b) {
  NaiveTree t;
  t.leaves = (n + b - 1) / b;
  while ((std::uint64_t{1} << t.levels) < t.leaves) ++t.levels;
  const std::size_t size = (std::size_t{2} << t.levels) - 1;
  const std::size_t first_leaf = (std::size_t{1} << t.levels) - 1;
  std::vector<char> real(size, 0);
  t.first.assign(size, 0);
  t.end.assign(size, 0);
  for (std::size_t j = 0; j < (std::size_t{1} << t.levels); ++j) {
    const std::size_t i = first_leaf + j;
    real[i] = j < t.leaves;
    if (real[i]) {
      t.first[i] = static_cast<std::uint32_t>(j * b);
      t.end[i] = static_cast<std::uint32_t>(std::min<std::size_t>((j + 1) * b, n));
    }
  }
  for (std::size_t i = first_leaf; i-- > 0;) {
    const std::size_t l = 2 * i + 1, r = 2 * i + 2;
    real[i] = real[l] || real[r];
    if (real[i]) {
      t.first[i] = t.first[l];
      t.end[i] = real[r] ? t.end[r] : t.end[l];
    }
  }
  t.mem.assign(size, ~0u);
  for (std::size_t i = 0; i < size; ++i) {
    if (real[i]) {
      t.mem[i] = static_cast<std::uint32_t>(t.implicit.size());
      t.implicit.push_back(static_cast<std::uint32_t>(i));
    }
  }
  return t;
}

// Checks every function of the index map for n primitives, 2^shift per leaf; returns the
// first disagreement, or "".
std::string check_map(std::uint32_t n, std::uint32_t shift) {
  const NaiveTree t = naive_tree(n, 1u << shift);
  const OibvhShape s = detail::oibvh_shape(n, shift);
  auto where = [&](const char* what, std::size_t i) {
    return "n " + std::to_string(n) + ", leaf size " + std::to_string(1u << shift) + ": " + what +
           " at implicit index " + std::to_string(i);
  };
  if (s.leaves != t.leaves) return where("leaf count", 0);
  if (s.leaf_level != t.levels) return where("leaf level", 0);
  if (s.node_count != t.implicit.size()) return where("node count", 0);
  for (std::size_t i = 0; i < t.mem.size(); ++i) {
    const auto ii = static_cast<std::uint32_t>(i);
    const bool real = t.mem[i] != ~0u;
    if (detail::oibvh_is_real(s, ii) != real) return where("is_real", i);
    if (!real) continue;
    const std::uint32_t m = detail::oibvh_mem(s, ii);
    if (m != t.mem[i]) return where("memory index", i);
    if (detail::oibvh_implicit(s, m) != ii) return where("inverse map", i);
    if (detail::oibvh_first_prim(s, ii) != t.first[i]) return where("first primitive", i);
    if (detail::oibvh_end_prim(s, ii) != t.end[i]) return where("end primitive", i);
    const bool leaf = i >= (std::size_t{1} << t.levels) - 1;
    if (detail::oibvh_is_leaf(s, ii) != leaf) return where("is_leaf", i);
    if (i > 0 && detail::oibvh_parent(ii) != (i - 1) / 2) return where("parent", i);
    if (!leaf) {
      const std::uint32_t l = detail::oibvh_left(ii), r = detail::oibvh_right(ii);
      if (l != 2 * i + 1 || r != 2 * i + 2) return where("children", i);
      if (detail::oibvh_parent(l) != ii || detail::oibvh_parent(r) != ii) return where("parent", i);
      if (t.mem[l] == ~0u) return where("left child virtual", i);
      // Real siblings are adjacent in memory (the traversal fetches both boxes at once).
      if (t.mem[r] != ~0u && t.mem[r] != t.mem[l] + 1) return where("siblings apart", i);
    }
  }
  for (std::uint32_t level = 0; level <= t.levels; ++level) {
    const std::uint32_t first = (1u << level) - 1;
    if (detail::oibvh_level_first(s, level) != t.mem[first]) return where("level start", first);
    std::uint32_t real = 0;
    for (std::uint32_t k = 0; k < (1u << level); ++k) real += t.mem[first + k] != ~0u;
    if (detail::oibvh_level_real(s, level) != real) return where("level count", first);
  }
  return "";
}

TEST(ImplicitIndex, MatchesTheNaiveConstructionForEveryNUpTo5000) {
  for (std::uint32_t n = 1; n <= 5000; ++n) {
    const std::string error = check_map(n, 0);
    ASSERT_EQ(error, "") << error;
  }
}

TEST(ImplicitIndex, MatchesTheNaiveConstructionForEveryLeafSize) {
  for (std::uint32_t shift = 1; shift <= CLBVH_OIBVH_MAX_SHIFT; ++shift) {
    for (std::uint32_t n = 1; n <= 1200; ++n) {
      const std::string error = check_map(n, shift);
      ASSERT_EQ(error, "") << error;
    }
  }
}

TEST(ImplicitIndex, MatchesTheNaiveConstructionForLargeN) {
  for (const std::uint32_t n : {(1u << 20) - 1, 1u << 20, (1u << 20) + 1, 3u * (1u << 19) + 7}) {
    for (const std::uint32_t shift : {0u, 2u}) {
      const std::string error = check_map(n, shift);
      ASSERT_EQ(error, "") << error;
    }
  }
}

TEST(ImplicitIndex, EmptyTree) {
  const OibvhShape s = detail::oibvh_shape(0, 0);
  EXPECT_EQ(s.leaves, 0u);
  EXPECT_EQ(s.node_count, 0u);
  EXPECT_FALSE(detail::oibvh_is_real(s, 0));
}

// --- Rays and the oracle ---------------------------------------------------------------------

using test::bits;
using test::same_hit;

// The scenes, rays and the stackless-against-stack check are shared with the stackless tests
// (tests/support/traversal_cases.hpp); these tests' rays come from seeds 201 to 205, about 9k
// per scene.
constexpr test::RayMixSizes kRaySizes{48, 2500, 2500, 900, 67};

std::vector<Ray> ray_mix(const Mesh& mesh, glm::vec3 eye, std::uint32_t seed) {
  return test::ray_mix(mesh, eye, seed, kRaySizes);
}

using Case = test::TraversalCase;
using test::expect_stackless_matches_stack;

const Case& scene_case(const std::string& name) {
  return test::traversal_case(name, 201, kRaySizes);
}

TraceOptions with(Traversal traversal) {
  TraceOptions options;
  options.traversal = traversal;
  return options;
}

BuildOptions implicit(unsigned leaf_size, bool quantize = false) {
  BuildOptions options;
  options.builder = Builder::Implicit;
  options.implicit.leaf_size = leaf_size;
  options.implicit.quantize = quantize;
  return options;
}

// --- The serial reference of the boxes -------------------------------------------------------

struct HostBox {
  float lo[3] = {kInf, kInf, kInf};
  float hi[3] = {-kInf, -kInf, -kInf};
  void grow(const float* p) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::fmin(lo[k], p[k]);
      hi[k] = std::fmax(hi[k], p[k]);
    }
  }
  void grow(const HostBox& b) {
    grow(b.lo);
    grow(b.hi);
  }
  double area() const {
    const double x = std::max(0.0, double(hi[0]) - lo[0]);
    const double y = std::max(0.0, double(hi[1]) - lo[1]);
    const double z = std::max(0.0, double(hi[2]) - lo[2]);
    return 2.0 * (x * y + y * z + z * x);
  }
};
static_assert(sizeof(HostBox) == 6 * sizeof(float));  // the layout of the stored boxes

struct Downloaded {
  std::vector<HostBox> boxes;  // memory order; quantised ones decoded (the root: its exact box)
  std::vector<detail::TriVerts> tris;
  std::vector<std::uint32_t> order;
  bool quantized = false;
  std::vector<std::uint8_t> q;         // quantised: 6 per node (lo.xyz, hi.xyz)
  std::vector<std::uint32_t> records;  // quantised: 4 per frame (origin bits, exponents)
};

// Grid value q on `axis` of frame record r (types.h).
float grid(const Downloaded& d, std::uint32_t r, int axis, std::uint32_t q) {
  return detail::oibvh_dequantize(std::bit_cast<float>(d.records[4 * std::size_t{r} + axis]),
                                  (d.records[4 * std::size_t{r} + 3] >> (8 * axis)) & 0xFFu, q);
}

Downloaded download(Context& ctx, const Bvh& bvh) {
  const detail::BvhImpl& b = bvh.impl();
  Downloaded d;
  d.tris = ctx.impl().download<detail::TriVerts>(b.tris, b.prim_count, "tris");
  d.order = ctx.impl().download<std::uint32_t>(b.order, b.prim_count, "order");
  if (b.prim_count == 0) return d;
  const std::vector<float> boxes = test::implicit_boxes(ctx, bvh);
  d.boxes.resize(boxes.size() / 6);
  for (std::size_t m = 0; m < d.boxes.size(); ++m) {
    std::copy_n(&boxes[6 * m], 3, d.boxes[m].lo);
    std::copy_n(&boxes[6 * m + 3], 3, d.boxes[m].hi);
  }
  const detail::ImplicitTree& tree = *b.implicit();
  if (!tree.quantized) return d;
  // The stored bytes and records, for the checks of the grid itself.
  d.quantized = true;
  const OibvhShape shape = detail::oibvh_shape(b.prim_count, tree.shift);
  d.q = ctx.impl().download<std::uint8_t>(
      tree.boxes, 12 * std::size_t{shape.node_count - shape.leaves}, "boxes");
  d.records = ctx.impl().download<std::uint32_t>(
      tree.frames, 4 * std::size_t{detail::oibvh_frames(shape).count}, "frames");
  return d;
}

// The boxes of the tree with leaf size `leaf` over the mesh in `order`, by the naive explicit
// construction (in its memory order), and the SAH cost (cT = cI = 1) in double.
std::vector<HostBox> reference_boxes(const Mesh& mesh, std::span<const std::uint32_t> order,
                                     std::uint32_t leaf, double* sah) {
  const auto n = static_cast<std::uint32_t>(order.size());
  const NaiveTree t = naive_tree(n, leaf);
  std::vector<HostBox> by_index(t.mem.size());
  for (std::size_t i = t.mem.size(); i-- > 0;) {
    if (t.mem[i] == ~0u) continue;
    if (i >= (std::size_t{1} << t.levels) - 1) {
      for (std::uint32_t pos = t.first[i]; pos < t.end[i]; ++pos) {
        const glm::uvec3 tri = mesh.triangles[order[pos]];
        for (const std::uint32_t v : {tri.x, tri.y, tri.z}) by_index[i].grow(&mesh.vertices[v].x);
      }
    } else {
      by_index[i] = by_index[2 * i + 1];
      if (2 * i + 2 < t.mem.size() && t.mem[2 * i + 2] != ~0u)
        by_index[i].grow(by_index[2 * i + 2]);
    }
  }
  std::vector<HostBox> out(t.implicit.size());
  double cost = 0.0;
  for (std::size_t m = 0; m < t.implicit.size(); ++m) {
    const std::uint32_t i = t.implicit[m];
    out[m] = by_index[i];
    const bool is_leaf = i >= (1u << t.levels) - 1;
    cost += by_index[i].area() * (is_leaf ? double(t.end[i] - t.first[i]) : 1.0);
  }
  const double root = out.empty() ? 0.0 : out[0].area();
  *sah = root > 0.0 ? cost / root : double(t.leaves);
  return out;
}

bool same_box(const HostBox& a, const HostBox& b) {
  for (int k = 0; k < 3; ++k) {
    if (bits(a.lo[k]) != bits(b.lo[k]) || bits(a.hi[k]) != bits(b.hi[k])) return false;
  }
  return true;
}

// The SAH cost (cT = cI = 1) of `boxes` (memory order) in the shape of t, in double.
double sah_of(const std::vector<HostBox>& boxes, const NaiveTree& t) {
  double cost = 0.0;
  for (std::size_t m = 0; m < t.implicit.size(); ++m) {
    const std::uint32_t i = t.implicit[m];
    const bool is_leaf = i >= (1u << t.levels) - 1;
    cost += boxes[m].area() * (is_leaf ? double(t.end[i] - t.first[i]) : 1.0);
  }
  const double root = boxes.empty() ? 0.0 : boxes[0].area();
  return root > 0.0 ? cost / root : double(t.leaves);
}

// Quantised boxes against the exact ones (`want`): each frame record holds per axis the least
// exponent (types.h) whose grid from the exact lo rounded down reaches the exact hi at 255, the
// grid is exact, and each stored box is the
// tightest enclosing one on its frame's grid (the largest grid value at or below lo, the
// smallest at or above hi). The root is never stored quantised (its exact box is reported).
void expect_quantized_boxes(const Downloaded& d, const std::vector<HostBox>& want, std::uint32_t n,
                            std::uint32_t leaf, const std::string& what) {
  const OibvhShape shape =
      detail::oibvh_shape(n, static_cast<std::uint32_t>(std::countr_zero(leaf)));
  const detail::OibvhFrames at = detail::oibvh_frames(shape);
  ASSERT_EQ(d.records.size(), 4 * std::size_t{at.count}) << what;
  ASSERT_TRUE(same_box(d.boxes[0], want[0])) << what << ": the root's exact box";
  // Frames: slot 0 the root, then the frame levels (types.h), checked from the levels' nodes.
  for (std::uint32_t j = 0; j < CLBVH_OIBVH_FRAME_SLOTS; ++j) {
    if (j > 0 && !detail::oibvh_slot_used(shape, j)) continue;
    const std::uint32_t level = detail::oibvh_slot_level(shape, j);
    for (std::uint32_t p = 0; p < detail::oibvh_level_real(shape, level); ++p) {
      const std::uint32_t i = (1u << level) - 1u + p;
      const std::uint32_t r = at.first[j] + p;
      const HostBox& exact = want[detail::oibvh_mem(shape, i)];
      for (int k = 0; k < 3; ++k) {
        // In double, where every figure here is exact: the origin of exponent e is the exact
        // lo rounded down to a multiple of 2^e, and e is the least from the minimum whose grid
        // reaches the exact hi at 255.
        auto origin_of = [&](int e) {
          return std::floor(double(exact.lo[k]) / std::ldexp(1.0, e)) * std::ldexp(1.0, e);
        };
        int want_e = detail::oibvh_frame_min_exponent(exact.lo[k], exact.hi[k]);
        while (origin_of(want_e) + 255.0 * std::ldexp(1.0, want_e) < double(exact.hi[k])) ++want_e;
        const std::uint32_t biased = (d.records[4 * std::size_t{r} + 3] >> (8 * k)) & 0xFFu;
        ASSERT_EQ(int(biased) - 127, want_e) << what << ": frame " << r << " axis " << k;
        ASSERT_LE(want_e, CLBVH_OIBVH_MAX_EXPONENT) << what << ": frame " << r;
        ASSERT_EQ(double(std::bit_cast<float>(d.records[4 * std::size_t{r} + k])),
                  origin_of(want_e))
            << what << ": frame " << r << " origin " << k;
        for (const std::uint32_t q : {1u, 254u, 255u}) {  // the grid is exact
          ASSERT_EQ(double(grid(d, r, k, q)), origin_of(want_e) + q * std::ldexp(1.0, want_e))
              << what << ": frame " << r << " axis " << k << " q " << q;
        }
      }
    }
  }
  for (std::uint32_t m = 1; m < shape.node_count; ++m) {
    const std::uint32_t i = detail::oibvh_implicit(shape, m);
    const std::uint32_t r = detail::oibvh_frame_record(shape, &at, i, detail::oibvh_level(i));
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t ql = d.q[detail::oibvh_qbox_offset(shape, i) + k];
      const std::uint32_t qh = d.q[detail::oibvh_qbox_offset(shape, i) + 3 + k];
      const HostBox& b = d.boxes[m];
      ASSERT_LE(b.lo[k], want[m].lo[k]) << what << ": node " << m << " lo " << k;
      ASSERT_GE(b.hi[k], want[m].hi[k]) << what << ": node " << m << " hi " << k;
      ASSERT_TRUE(ql == 255 || grid(d, r, k, ql + 1) > want[m].lo[k])
          << what << ": node " << m << " lo " << k << " is not the tightest grid value";
      ASSERT_TRUE(qh == 0 || grid(d, r, k, qh - 1) < want[m].hi[k])
          << what << ": node " << m << " hi " << k << " is not the tightest grid value";
    }
  }
}

// The tree of `bvh` against the serial reference: the order is the Morton sort's (Apetrei's;
// not checked after a refit, which keeps the order of the build), the sorted triangles are the
// mesh's, every box is the reference's bit for bit, the figures and the byte count are the
// tree's.
void expect_reference_tree(Context& ctx, const Mesh& mesh, const Bvh& bvh, const std::string& what,
                           bool refitted = false) {
  const Bvh::Stats& s = bvh.stats();
  ASSERT_EQ(s.builder, Builder::Implicit) << what;
  const std::uint32_t leaf = s.implicit.leaf_size;
  ASSERT_TRUE(std::has_single_bit(leaf)) << what;
  const Downloaded d = download(ctx, bvh);
  const auto n = static_cast<std::uint32_t>(mesh.triangles.size());
  BuildOptions apetrei;
  apetrei.builder = Builder::Apetrei;
  apetrei.morton_bits = s.morton_bits == 63 ? MortonBits::Bits63 : MortonBits::Bits30;
  if (!refitted) {
    const Bvh other = build(ctx, mesh, apetrei);
    EXPECT_EQ(d.order, ctx.impl().download<std::uint32_t>(other.impl().order, n, "order")) << what;
  }
  for (std::uint32_t pos = 0; pos < n; ++pos) {
    const glm::uvec3 tri = mesh.triangles[d.order[pos]];
    const glm::vec3 v[3] = {mesh.vertices[tri.x], mesh.vertices[tri.y], mesh.vertices[tri.z]};
    for (int k = 0; k < 9; ++k) {
      ASSERT_EQ(bits(d.tris[pos].v[k]), bits(v[k / 3][k % 3]))
          << what << ": sorted triangle " << pos;
    }
  }
  double sah = 0.0;
  const std::vector<HostBox> want = reference_boxes(mesh, d.order, leaf, &sah);
  ASSERT_EQ(d.boxes.size(), want.size()) << what << ": stored boxes";
  const detail::BvhImpl& impl = bvh.impl();
  // An implicit tree: no BvhNode array, no Morton keys (those are the binary kinds' buffers).
  ASSERT_NE(impl.implicit(), nullptr) << what;
  EXPECT_EQ(impl.binary(), nullptr) << what;
  const detail::ImplicitTree& tree = *impl.implicit();
  EXPECT_EQ(s.implicit.quantized, d.quantized) << what;
  if (d.quantized) {
    expect_quantized_boxes(d, want, n, leaf, what);
  } else {
    for (std::size_t m = 0; m < want.size(); ++m) {
      ASSERT_TRUE(same_box(d.boxes[m], want[m])) << what << ": box at memory index " << m;
    }
  }
  const NaiveTree t = naive_tree(n, leaf);
  EXPECT_EQ(s.leaves, t.leaves) << what;
  EXPECT_EQ(s.nodes, t.implicit.size() - t.leaves) << what;
  EXPECT_EQ(s.depth, t.levels) << what;
  // Quantised: the stored boxes' SAH cost, at least the exact one.
  const double stored_sah = d.quantized ? sah_of(d.boxes, t) : sah;
  EXPECT_NEAR(s.sah_cost, stored_sah, 1e-3 * stored_sah) << what;
  EXPECT_GE(s.sah_cost, sah * (1.0 - 1e-5)) << what;
  // Boxes (and frames), sorted triangles, order and the build report.
  if (d.quantized) {
    const auto frames = detail::oibvh_frames(detail::oibvh_shape(n, tree.shift)).count;
    EXPECT_EQ(tree.boxes.capacity, std::max<std::size_t>(16, (want.size() - s.leaves) * 12))
        << what;
    EXPECT_EQ(tree.frames.capacity, std::max<std::size_t>(16, std::size_t{frames} * 16)) << what;
  } else {
    EXPECT_EQ(tree.boxes.capacity, want.size() * 24) << what;
    EXPECT_EQ(tree.frames.capacity, 0u) << what;
  }
  EXPECT_EQ(impl.tris.capacity, std::size_t{n} * 36) << what;
  // The order buffer comes from the radix sort's buffer swaps, so it may be a larger one.
  EXPECT_GE(impl.order.capacity, std::size_t{n} * 4) << what;
  EXPECT_EQ(s.bytes, tree.boxes.capacity + tree.frames.capacity + impl.tris.capacity +
                         impl.order.capacity + sizeof(detail::BuildInfo))
      << what;
  EXPECT_EQ(s.stackless.hash_bytes, 0u) << what;
  EXPECT_FALSE(s.stackless.fallback) << what;
}

constexpr unsigned kLeafSizes[] = {1, 2, 4, 8, 64, 0};

// --- Boxes and figures -----------------------------------------------------------------------

TEST(Implicit, BoxesEqualTheSerialReferenceOnEveryScene) {
  Context& ctx = test::test_context();
  for (const char* name :
       {"icosphere", "random_soup", "closed_room", "teapot_in_stadium", "demo"}) {
    const Mesh& mesh = scene_case(name).mesh;
    for (const unsigned leaf : kLeafSizes) {
      for (const bool quantize : {true, false}) {
        const Bvh bvh = build(ctx, mesh, implicit(leaf, quantize));
        expect_reference_tree(ctx, mesh, bvh,
                              std::string(name) + ", implicit_leaf_size " + std::to_string(leaf) +
                                  (quantize ? ", quantised" : ", exact"));
      }
    }
  }
}

// The bottom launch of oibvh_build takes its own path (oibvh_build_bottom) when the leaf level
// spans a whole subtree of work-items (L >= 6 levels): around that size and around partial
// last subtrees (n just below, at and above multiples of 64 leaves), the boxes, sorted
// triangles and figures are still the serial reference's, and the traversals the oracle's.
TEST(Implicit, BoxesEqualTheSerialReferenceAroundTheSubtreeSizes) {
  Context& ctx = test::test_context();
  for (const std::size_t n : {31u, 32u, 33u, 63u, 64u, 65u, 127u, 129u, 191u, 4095u, 4097u}) {
    const Mesh mesh = scenes::random_soup(n, 300 + static_cast<std::uint32_t>(n), 0.3f);
    const std::vector<Ray> rays = ray_mix(mesh, {0.5f, 0.5f, 3.0f}, 208);
    const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
    for (const unsigned leaf : {1u, 2u, 0u}) {
      for (const bool quantize : {false, true}) {
        const Bvh bvh = build(ctx, mesh, implicit(leaf, quantize));
        const std::string what = std::to_string(n) + " triangles, implicit_leaf_size " +
                                 std::to_string(leaf) + (quantize ? ", quantised" : ", exact");
        expect_reference_tree(ctx, mesh, bvh, what);
        expect_stackless_matches_stack(ctx, bvh, mesh, rays, expected, what);
      }
    }
  }
}

// Auto keeps the leaf size of lowest SAH cost among 1 .. 16, and its tree is that size's.
TEST(Implicit, AutoLeafSizeHasTheLowestSahCost) {
  Context& ctx = test::test_context();
  for (const char* name : {"icosphere", "random_soup", "closed_room", "demo"}) {
    const Mesh& mesh = scene_case(name).mesh;
    // The choice is made on the exact boxes; quantised, the same leaf size is kept.
    const Bvh chosen = build(ctx, mesh, implicit(0, false));
    EXPECT_EQ(build(ctx, mesh, implicit(0, true)).stats().implicit.leaf_size,
              chosen.stats().implicit.leaf_size)
        << name;
    double best = std::numeric_limits<double>::infinity();
    for (const unsigned leaf : {1u, 2u, 4u, 8u, 16u}) {
      const Bvh fixed = build(ctx, mesh, implicit(leaf, false));
      EXPECT_EQ(fixed.stats().implicit.leaf_size, leaf);
      best = std::min(best, fixed.stats().sah_cost);
      if (leaf == chosen.stats().implicit.leaf_size) {
        EXPECT_EQ(fixed.stats().sah_cost, chosen.stats().sah_cost) << name;
        const Downloaded a = download(ctx, fixed), b = download(ctx, chosen);
        ASSERT_EQ(a.boxes.size(), b.boxes.size()) << name;
        for (std::size_t m = 0; m < a.boxes.size(); ++m) {
          ASSERT_TRUE(same_box(a.boxes[m], b.boxes[m])) << name << ": box " << m;
        }
      }
    }
    EXPECT_LE(chosen.stats().sah_cost, best * (1.0 + 1e-5)) << name;
    std::printf("[   NOTE   ] %s: auto leaf size %u, SAH %.2f\n", name,
                chosen.stats().implicit.leaf_size, chosen.stats().sah_cost);
  }
}

// Where the boxes of neighbours coincide, larger leaves cost less: 3000 copies of a few
// triangles make auto keep 16 per leaf, the prefix of the leaf-size-1 tree's memory (copied
// into a buffer of its own size: the byte count checks it).
TEST(Implicit, AutoTakesLargeLeavesWhereBoxesCoincide) {
  Context& ctx = test::test_context();
  Mesh mesh;
  const Mesh base = scenes::random_soup(3, 77, 0.5f);
  for (int copy = 0; copy < 1000; ++copy) {
    const auto offset = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), base.vertices.begin(), base.vertices.end());
    for (const glm::uvec3& t : base.triangles) mesh.triangles.push_back(t + offset);
  }
  const Bvh bvh = build(ctx, mesh, implicit(0));
  EXPECT_EQ(bvh.stats().implicit.leaf_size, 16u);
  expect_reference_tree(ctx, mesh, bvh, "3000 copies, auto");
  const std::vector<Ray> rays = ray_mix(mesh, {0.5f, 0.5f, 3.0f}, 208);
  expect_stackless_matches_stack(ctx, bvh, mesh, rays, ref::trace_brute(mesh, rays), "3000 copies");
}

// Work-group sizes 1, 16, 64 and 256 give the same tree (the global size is rounded up).
TEST(Implicit, BuildLocalSizesAgree) {
  Context& ctx = test::test_context();
  const Mesh& mesh = scene_case("random_soup").mesh;
  for (const std::size_t local : {1u, 16u, 64u, 256u}) {
    for (const unsigned leaf : {1u, 4u, 0u}) {
      BuildOptions options = implicit(leaf);
      options.local_size = local;
      expect_reference_tree(
          ctx, mesh, build(ctx, mesh, options),
          "local size " + std::to_string(local) + ", leaf " + std::to_string(leaf));
    }
  }
}

TEST(Implicit, StagesAreTimed) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, scenes::random_soup(20000, 3), implicit(0));
  const Bvh::Stats& s = bvh.stats();
  EXPECT_GT(s.stages.build_ms, 0.0);
  EXPECT_GT(s.stages.sort_ms, 0.0);
  EXPECT_EQ(s.stages.top_ms, 0.0);
  EXPECT_EQ(s.stackless.hash_ms, 0.0);
  EXPECT_GE(s.build_ms, s.stages.build_ms);
}

TEST(Implicit, BadOptionsAreRefused) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::random_soup(10, 1);
  for (const unsigned leaf : {3u, 12u, 128u}) {
    try {
      build(ctx, mesh, implicit(leaf));
      FAIL() << "expected clbvh::Error for leaf size " << leaf;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("implicit.leaf_size"), std::string::npos) << e.what();
    }
  }
}

// --- Traversal -------------------------------------------------------------------------------

void check_scene(const std::string& name) {
  const Case& c = scene_case(name);
  std::size_t hits = 0;
  for (const Hit& h : c.expected) hits += h.prim != kMiss;
  ASSERT_GT(hits, c.rays.size() / 4) << name << ": too few rays hit to test anything";
  Context& ctx = test::test_context();
  for (const unsigned leaf : kLeafSizes) {
    for (const bool quantize : {true, false}) {
      const Bvh bvh = build(ctx, c.mesh, implicit(leaf, quantize));
      const std::string what = name + " (implicit_leaf_size " + std::to_string(leaf) + " -> " +
                               std::to_string(bvh.stats().implicit.leaf_size) +
                               (quantize ? ", quantised)" : ", exact)");
      EXPECT_EQ(bvh.stats().implicit.quantized, quantize) << what;
      expect_stackless_matches_stack(ctx, bvh, c.mesh, c.rays, c.expected, what);
    }
  }
}

TEST(Implicit, TracesAsTheOracleOnIcosphere) { check_scene("icosphere"); }
TEST(Implicit, TracesAsTheOracleOnRandomSoup) { check_scene("random_soup"); }
TEST(Implicit, TracesAsTheOracleOnClosedRoom) { check_scene("closed_room"); }
TEST(Implicit, TracesAsTheOracleOnTeapotInStadium) { check_scene("teapot_in_stadium"); }
TEST(Implicit, TracesAsTheOracleOnDemoRoom) { check_scene("demo"); }

// The statistics variant answers as the plain one; the stackless kernel tests exactly the
// triangles the stack kernel tests and fetches no more nodes.
TEST(Implicit, StatisticsVariantCountsNoMoreThanTheStack) {
  const Case& c = scene_case("closed_room");
  Context& ctx = test::test_context();
  for (const unsigned leaf : {1u, 4u}) {
    const Bvh bvh = build(ctx, c.mesh, implicit(leaf));
    for (const bool any : {false, true}) {
      std::vector<TraversalCounters> stack_counts, bk_counts;
      TraceOptions stack = with(Traversal::Stack);
      TraceOptions bk = with(Traversal::Stackless);
      stack.counters = &stack_counts;
      bk.counters = &bk_counts;
      if (any) {
        EXPECT_EQ(occluded(ctx, bvh, c.rays, bk), occluded(ctx, bvh, c.rays));
        EXPECT_EQ(occluded(ctx, bvh, c.rays, stack), occluded(ctx, bvh, c.rays));
      } else {
        const std::vector<Hit> plain = trace(ctx, bvh, c.rays);
        const std::vector<Hit> counted = trace(ctx, bvh, c.rays, bk);
        const std::vector<Hit> stack_counted = trace(ctx, bvh, c.rays, stack);
        for (std::size_t i = 0; i < plain.size(); ++i) {
          ASSERT_TRUE(same_hit(plain[i], counted[i]));
          ASSERT_TRUE(same_hit(plain[i], stack_counted[i]));
        }
      }
      ASSERT_EQ(bk_counts.size(), c.rays.size());
      ASSERT_EQ(stack_counts.size(), c.rays.size());
      std::size_t bk_visits = 0, stack_visits = 0;
      for (std::size_t i = 0; i < c.rays.size(); ++i) {
        ASSERT_EQ(bk_counts[i].triangle_tests, stack_counts[i].triangle_tests) << any << " " << i;
        ASSERT_LE(bk_counts[i].node_visits, stack_counts[i].node_visits) << any << " " << i;
        bk_visits += bk_counts[i].node_visits;
        stack_visits += stack_counts[i].node_visits;
      }
      EXPECT_GT(bk_visits, c.rays.size());
      std::printf("[   NOTE   ] leaf %u %s: node visits per ray stackless %.2f, stack %.2f\n", leaf,
                  any ? "occluded" : "trace", double(bk_visits) / double(c.rays.size()),
                  double(stack_visits) / double(c.rays.size()));
    }
  }
}

TEST(Implicit, TraversalLocalSizesAgree) {
  const Case& c = scene_case("random_soup");
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, c.mesh, implicit(2));
  const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(c.rays.size() - 5);
  const std::vector<Hit> reference = trace(ctx, bvh, rays, with(Traversal::Stack));
  for (const Traversal traversal : {Traversal::Stack, Traversal::Stackless}) {
    for (const std::size_t local : {1u, 16u, 128u}) {
      TraceOptions options = with(traversal);
      options.local_size = local;
      const std::vector<Hit> hits = trace(ctx, bvh, rays, options);
      std::size_t differ = 0;
      for (std::size_t i = 0; i < rays.size(); ++i) differ += !same_hit(hits[i], reference[i]);
      EXPECT_EQ(differ, 0u) << "local size " << local;
    }
  }
}

// 0, 1, 2, 3, 5 and 17 triangles (a leaf root, single-child nodes on the right edge), with
// every leaf size, and a mesh whose centroids are all equal.
TEST(Implicit, TinyMeshesAndEqualCentroids) {
  Context& ctx = test::test_context();
  const Bvh empty = build(ctx, Mesh{}, implicit(0));
  EXPECT_EQ(empty.stats().builder, Builder::Implicit);
  EXPECT_EQ(empty.stats().leaves, 0u);
  const std::vector<Ray> one = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  EXPECT_TRUE(same_hit(trace(ctx, empty, one)[0], ref::kNoHit));
  EXPECT_EQ(occluded(ctx, empty, one)[0], 0);
  std::vector<std::pair<std::string, Mesh>> meshes;
  for (const std::size_t n : {1u, 2u, 3u, 5u, 17u}) {
    meshes.emplace_back(std::to_string(n) + " triangles",
                        scenes::random_soup(n, 50 + static_cast<std::uint32_t>(n), 0.5f));
  }
  // 40 triangles rotated about one centre: one Morton code, one centroid.
  Mesh same;
  for (int k = 0; k < 40; ++k) {
    const float a = 0.157f * static_cast<float>(k);
    const glm::vec3 c(0.3f, -0.2f, 0.1f);
    const glm::vec3 u(std::cos(a), std::sin(a), 0.2f * std::cos(3.0f * a));
    const glm::vec3 w(-std::sin(a), std::cos(a), 0.3f);
    const auto base = static_cast<std::uint32_t>(same.vertices.size());
    same.vertices.push_back(c + u);
    same.vertices.push_back(c + w);
    same.vertices.push_back(c - u - w);
    same.triangles.push_back({base, base + 1, base + 2});
  }
  meshes.emplace_back("equal centroids", same);
  for (const auto& [name, mesh] : meshes) {
    const std::vector<Ray> rays = ray_mix(mesh, {0.5f, 0.5f, 3.0f}, 207);
    const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
    for (const unsigned leaf : kLeafSizes) {
      for (const bool quantize : {false, true}) {
        const Bvh bvh = build(ctx, mesh, implicit(leaf, quantize));
        const std::string what =
            name + ", implicit_leaf_size " + std::to_string(leaf) + (quantize ? ", quantised" : "");
        expect_reference_tree(ctx, mesh, bvh, what);
        expect_stackless_matches_stack(ctx, bvh, mesh, rays, expected, what);
      }
    }
  }
}

// Refit recomputes every box over the moved vertices: the serial reference again, and traces
// that agree with the oracle on the moved mesh.
TEST(Implicit, Refit) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::icosphere(3);
  for (const unsigned leaf : {1u, 4u, 0u}) {
    for (const bool quantize : {true, false}) {
      Bvh bvh = build(ctx, mesh, implicit(leaf, quantize));
      const unsigned size = bvh.stats().implicit.leaf_size;
      Mesh moved = mesh;
      for (glm::vec3& v : moved.vertices)
        v = v * glm::vec3(1.5f, 0.7f, 1.0f) + glm::vec3(0.2f, 0, 0);
      refit(ctx, bvh, moved.vertices);
      EXPECT_EQ(bvh.stats().implicit.leaf_size, size);
      const std::string what = "refit, implicit_leaf_size " + std::to_string(leaf) +
                               (quantize ? ", quantised" : ", exact");
      EXPECT_EQ(bvh.stats().implicit.quantized, quantize) << what;
      expect_reference_tree(ctx, moved, bvh, what, true);
      const std::vector<Ray> rays = ray_mix(moved, {0.5f, 2.0f, 3.0f}, 206);
      expect_stackless_matches_stack(ctx, bvh, moved, rays, ref::trace_brute(moved, rays), what);
    }
  }
}

// An icosphere of radius 1 and, optionally, two small triangles at x = -/+1.7e38: a scene wider
// than the grid reaches (255 * 2^120 < 3.4e38 < FLT_MAX), so its boxes stay exact.
Mesh sphere_with_far_triangles(bool far) {
  Mesh mesh = scenes::icosphere(2);
  if (!far) return mesh;
  for (const float x : {-1.7e38f, 1.7e38f}) {
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.push_back({x, 0.0f, 0.0f});
    mesh.vertices.push_back({x * 0.99f, 1.0f, 0.0f});
    mesh.vertices.push_back({x * 0.99f, 0.0f, 1.0f});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  return mesh;
}

// Rays straight down -z onto the sphere.
std::vector<Ray> down_rays() {
  std::vector<Ray> rays;
  for (int y = 0; y < 40; ++y) {
    for (int x = 0; x < 40; ++x) {
      rays.push_back(
          {{-1.2f + 0.06f * static_cast<float>(x), -1.2f + 0.06f * static_cast<float>(y), 5.0f},
           0.0f,
           {0, 0, -1},
           kInf});
    }
  }
  return rays;
}

// Where no grid reaches across a frame, the tree keeps its exact boxes (Stats says so), traces
// as the oracle, and a refit into a narrower scene quantises again.
TEST(Implicit, QuantizationFallsBackToExactBoxesBeyondTheGrid) {
  Context& ctx = test::test_context();
  const Mesh far = sphere_with_far_triangles(true);
  const std::vector<Ray> rays = down_rays();
  for (const unsigned leaf : {1u, 0u}) {
    Bvh bvh = build(ctx, far, implicit(leaf, true));
    const std::string what = "far triangles, implicit_leaf_size " + std::to_string(leaf);
    EXPECT_FALSE(bvh.stats().implicit.quantized) << what;
    expect_reference_tree(ctx, far, bvh, what);
    expect_stackless_matches_stack(ctx, bvh, far, rays, ref::trace_brute(far, rays), what);
    // The far triangles come near: the same topology, quantised again.
    Mesh near = far;
    for (glm::vec3& v : near.vertices) {
      if (std::abs(v.x) > 1e30f) v.x = v.x > 0 ? 3.0f + v.y : -3.0f - v.y;
    }
    refit(ctx, bvh, near.vertices);
    EXPECT_TRUE(bvh.stats().implicit.quantized) << what << ", refitted near";
    expect_reference_tree(ctx, near, bvh, what + ", refitted near", true);
    expect_stackless_matches_stack(ctx, bvh, near, rays, ref::trace_brute(near, rays),
                                   what + " near");
    // And far again: exact boxes again.
    refit(ctx, bvh, far.vertices);
    EXPECT_FALSE(bvh.stats().implicit.quantized) << what << ", refitted far";
    expect_reference_tree(ctx, far, bvh, what + ", refitted far", true);
  }
}

// The memory target of the implicit tree: at its default leaf size, quantised, at most half
// the bytes per triangle of Apetrei's tree (the shared scenes' figures: benchmarks/README.md).
TEST(Implicit, QuantizedTreeTakesAtMostHalfOfApetreisBytes) {
  Context& ctx = test::test_context();
  for (const char* name : {"icosphere", "random_soup", "closed_room", "demo"}) {
    const Mesh& mesh = scene_case(name).mesh;
    BuildOptions apetrei = test::binary();  // the target is against the binary tree's bytes
    apetrei.builder = Builder::Apetrei;
    const double n = static_cast<double>(mesh.triangles.size());
    const double ape = static_cast<double>(build(ctx, mesh, apetrei).stats().bytes) / n;
    const Bvh q = build(ctx, mesh, implicit(0, true));
    const Bvh exact = build(ctx, mesh, implicit(0, false));
    const double qb = static_cast<double>(q.stats().bytes) / n;
    const double eb = static_cast<double>(exact.stats().bytes) / n;
    EXPECT_LE(qb, 0.5 * ape) << name;
    EXPECT_LT(qb, eb) << name;
    std::printf(
        "[   NOTE   ] %s: bytes/triangle Apetrei %.1f, implicit exact %.1f, quantised "
        "%.1f (leaf %u); SAH exact %.3f, quantised %.3f\n",
        name, ape, eb, qb, q.stats().implicit.leaf_size, exact.stats().sah_cost,
        q.stats().sah_cost);
  }
}

}  // namespace
}  // namespace clbvh
