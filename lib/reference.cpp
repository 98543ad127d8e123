#include "lib/reference.hpp"

#include <algorithm>
#include <bit>
#include <cfloat>
#include <cmath>
#include <limits>

namespace clbvh::ref {
namespace {

// Same order as kernels/build/bounds.cl: (a + b) + c, then times the float nearest 1/3.
glm::vec3 centroid(const Mesh& mesh, const glm::uvec3& t) {
  const glm::vec3 a = mesh.vertices[t.x];
  const glm::vec3 b = mesh.vertices[t.y];
  const glm::vec3 c = mesh.vertices[t.z];
  const glm::vec3 sum = (a + b) + c;
  return sum * (1.0f / 3.0f);
}

glm::vec3 load(const float (&v)[3]) { return {v[0], v[1], v[2]}; }

glm::vec3 vmin(glm::vec3 a, glm::vec3 b) {
  return {std::fmin(a.x, b.x), std::fmin(a.y, b.y), std::fmin(a.z, b.z)};
}
glm::vec3 vmax(glm::vec3 a, glm::vec3 b) {
  return {std::fmax(a.x, b.x), std::fmax(a.y, b.y), std::fmax(a.z, b.z)};
}

// Cells per unit length along each axis; see morton_scale in kernels/build/morton.cl.
glm::vec3 scale_of(const detail::SceneBounds& bounds, float cells) {
  const glm::vec3 extent = load(bounds.centroid_hi) - load(bounds.centroid_lo);
  glm::vec3 scale;
  for (int k = 0; k < 3; ++k) {
    scale[k] = extent[k] > 0.0f ? cells / extent[k] : 0.0f;
    scale[k] = std::fmin(scale[k], FLT_MAX);
  }
  return scale;
}

glm::uvec3 cell_of(glm::vec3 c, glm::vec3 lo, glm::vec3 scale, float cells) {
  glm::uvec3 q;
  for (int k = 0; k < 3; ++k) {
    const float offset = c[k] - lo[k];
    const float v = std::fmax(std::fmin(offset * scale[k], cells - 1.0f), 0.0f);
    q[k] = static_cast<std::uint32_t>(v);
  }
  return q;
}

}  // namespace

detail::SceneBounds scene_bounds(const Mesh& mesh) {
  const float inf = std::numeric_limits<float>::infinity();
  glm::vec3 lo(inf), hi(-inf), clo(inf), chi(-inf);
  for (const auto& t : mesh.triangles) {
    for (unsigned v : {t.x, t.y, t.z}) {
      lo = vmin(lo, mesh.vertices[v]);
      hi = vmax(hi, mesh.vertices[v]);
    }
    const glm::vec3 c = centroid(mesh, t);
    clo = vmin(clo, c);
    chi = vmax(chi, c);
  }
  detail::SceneBounds b{};
  for (int k = 0; k < 3; ++k) {
    b.scene_lo[k] = lo[k];
    b.scene_hi[k] = hi[k];
    b.centroid_lo[k] = clo[k];
    b.centroid_hi[k] = chi[k];
  }
  return b;
}

std::uint32_t expand_bits10(std::uint32_t x) {
  // One bit at a time: bit i of x goes to bit 3i.
  std::uint32_t out = 0;
  for (unsigned i = 0; i < 10; ++i) out |= ((x >> i) & 1u) << (3 * i);
  return out;
}

std::uint64_t expand_bits21(std::uint64_t x) {
  std::uint64_t out = 0;
  for (unsigned i = 0; i < 21; ++i) out |= ((x >> i) & 1u) << (3 * i);
  return out;
}

std::vector<std::uint32_t> morton_codes30(const Mesh& mesh, const detail::SceneBounds& bounds) {
  const float cells = 1024.0f;
  const glm::vec3 lo = load(bounds.centroid_lo);
  const glm::vec3 scale = scale_of(bounds, cells);
  std::vector<std::uint32_t> codes;
  codes.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) {
    const glm::uvec3 q = cell_of(centroid(mesh, t), lo, scale, cells);
    codes.push_back(expand_bits10(q.x) << 2 | expand_bits10(q.y) << 1 | expand_bits10(q.z));
  }
  return codes;
}

std::vector<std::uint64_t> morton_codes63(const Mesh& mesh, const detail::SceneBounds& bounds) {
  const float cells = 2097152.0f;
  const glm::vec3 lo = load(bounds.centroid_lo);
  const glm::vec3 scale = scale_of(bounds, cells);
  std::vector<std::uint64_t> codes;
  codes.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) {
    const glm::uvec3 q = cell_of(centroid(mesh, t), lo, scale, cells);
    codes.push_back(expand_bits21(q.x) << 2 | expand_bits21(q.y) << 1 | expand_bits21(q.z));
  }
  return codes;
}

template <class Key>
std::size_t duplicate_count(std::vector<Key> codes) {
  std::sort(codes.begin(), codes.end());
  std::size_t dups = 0;
  for (std::size_t i = 1; i < codes.size(); ++i) dups += codes[i] == codes[i - 1];
  return dups;
}
template std::size_t duplicate_count(std::vector<std::uint32_t>);
template std::size_t duplicate_count(std::vector<std::uint64_t>);

}  // namespace clbvh::ref

namespace clbvh::ref {
namespace {

// Length of the common prefix of (key_i, i) and (key_j, j) as 64 + 32 bit strings.
int common_prefix(const std::vector<std::uint64_t>& keys, std::uint32_t i, std::uint32_t j) {
  if (keys[i] != keys[j]) return std::countl_zero(keys[i] ^ keys[j]);
  return 64 + std::countl_zero(i ^ j);
}

}  // namespace

std::vector<RadixNode> karras_tree(const std::vector<std::uint64_t>& keys) {
  std::vector<RadixNode> nodes;
  if (keys.size() < 2) return nodes;
  nodes.reserve(keys.size() - 1);
  std::vector<std::pair<std::uint32_t, std::uint32_t>> todo{
      {0u, static_cast<std::uint32_t>(keys.size() - 1)}};
  while (!todo.empty()) {
    const auto [first, last] = todo.back();
    todo.pop_back();
    // Every (key, i) is distinct, so the range's common prefix is followed by a bit that is 0
    // for a leading run and 1 for the rest; the split is the end of that run. Bisect for the
    // last position that still shares more than the node's prefix with `first`.
    const int node_prefix = common_prefix(keys, first, last);
    std::uint32_t lo = first, hi = last;  // invariant: lo shares more, hi does not
    while (hi - lo > 1) {
      const std::uint32_t mid = lo + (hi - lo) / 2;
      if (common_prefix(keys, first, mid) > node_prefix) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    const std::uint32_t split = lo;
    nodes.push_back({first, last, split});
    if (last > split + 1) todo.push_back({split + 1, last});
    if (split > first) todo.push_back({first, split});
  }
  return nodes;
}

}  // namespace clbvh::ref
