// Checks of a mesh handed to the library as arrays.
#include <algorithm>
#include <bit>
#include <clbvh/clbvh.hpp>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "lib/build.hpp"
#include "lib/format.hpp"

namespace clbvh {

namespace {

/// Triangle indices are 32-bit and 0xFFFFFFFF is kMiss, so the last usable index is 2^32 - 2.
constexpr std::size_t kMaxTriangles = 0xFFFFFFFEu;

/// 1 where x is an infinity or a NaN (its exponent bits all set), else 0.
std::uint32_t exponent_all_ones(float x) {
  return static_cast<std::uint32_t>((std::bit_cast<std::uint32_t>(x) & 0x7f800000u) == 0x7f800000u);
}

bool is_finite(glm::vec3 p) {
  return (exponent_all_ones(p.x) | exponent_all_ones(p.y) | exponent_all_ones(p.z)) == 0;
}

}  // namespace

void detail::validate_size(const Mesh& mesh, std::string_view what) {
  if (mesh.triangles.size() > kMaxTriangles) {
    throw Error(std::string(what) + ": " + std::to_string(mesh.triangles.size()) +
                " triangles exceed the limit of " + std::to_string(kMaxTriangles));
  }
}

// Branch-free passes first (build() validates every mesh, so the common case must be cheap),
// then a second pass names the first offender, only where there is one.
void detail::validate_vertices(std::span<const glm::vec3> vertices, std::string_view what) {
  bool all_finite = true;
  for (const glm::vec3& v : vertices) all_finite &= is_finite(v);
  if (all_finite) return;
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    if (!is_finite(vertices[i])) {
      throw Error(std::string(what) + ": vertex " + std::to_string(i) +
                  " has a non-finite coordinate " + detail::format_vec3(vertices[i]));
    }
  }
}

void validate(const Mesh& mesh, std::string_view what) {
  detail::validate_size(mesh, what);
  detail::validate_vertices(mesh.vertices, what);
  const std::string name(what);
  const std::size_t vertex_count = mesh.vertices.size();
  std::uint32_t max_index = 0;
  for (const glm::uvec3& tri : mesh.triangles) {
    max_index = std::max(max_index, std::max(tri.x, std::max(tri.y, tri.z)));
  }
  if (max_index >= vertex_count) {
    for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
      const glm::uvec3 tri = mesh.triangles[i];
      for (int k = 0; k < 3; ++k) {
        if (tri[k] >= vertex_count) {
          throw Error(name + ": triangle " + std::to_string(i) + " has vertex index " +
                      std::to_string(tri[k]) + ", but the mesh has " +
                      std::to_string(vertex_count) + " vertices");
        }
      }
    }
  }
}

}  // namespace clbvh
