// Procedural scenes. Every coordinate comes from integers, correctly rounded IEEE operations
// (+ - * / sqrt) and the PCG32 generator, each a separate operation with contraction into FMA
// off, so a seed gives the same bits on every platform.
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#include <clbvh/clbvh.hpp>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "lib/random.hpp"

namespace clbvh::scenes {

namespace {

constexpr std::size_t kMaxTriangles = 0xFFFFFFFEu;
constexpr int kMaxSubdivisions = 10;  // 20 * 4^10 = 21M triangles

bool is_finite(glm::vec3 p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
}

/// Appends `part` to `mesh`, offsetting its indices.
void append(Mesh& mesh, const Mesh& part) {
  const auto offset = static_cast<std::uint32_t>(mesh.vertices.size());
  mesh.vertices.insert(mesh.vertices.end(), part.vertices.begin(), part.vertices.end());
  mesh.triangles.reserve(mesh.triangles.size() + part.triangles.size());
  for (const glm::uvec3& t : part.triangles) {
    mesh.triangles.emplace_back(t.x + offset, t.y + offset, t.z + offset);
  }
}

/// center + scale * p, one rounding per operation.
glm::vec3 place(glm::vec3 center, glm::vec3 scale, glm::vec3 p) {
  glm::vec3 out;
  for (int k = 0; k < 3; ++k) {
    const float scaled = scale[k] * p[k];
    out[k] = center[k] + scaled;
  }
  return out;
}

/// Unit vectors of an icosphere, computed in double and normalised once at the end.
struct UnitSphere {
  std::vector<glm::dvec3> points;
  std::vector<glm::uvec3> triangles;
};

glm::dvec3 normalized(glm::dvec3 p) {
  const double xx = p.x * p.x;
  const double yy = p.y * p.y;
  const double zz = p.z * p.z;
  const double sum = xx + yy;
  const double length = std::sqrt(sum + zz);
  return glm::dvec3(p.x / length, p.y / length, p.z / length);
}

/// The icosahedron with outward (counter-clockwise seen from outside) winding, subdivided by
/// splitting every edge at its midpoint, pushed out onto the sphere. Edge midpoints are shared
/// through a map keyed by the edge's two vertex indices, so the mesh stays closed.
UnitSphere unit_icosphere(int subdivisions) {
  const double phi = (1.0 + std::sqrt(5.0)) / 2.0;
  UnitSphere sphere;
  sphere.points = {{-1, phi, 0}, {1, phi, 0}, {-1, -phi, 0}, {1, -phi, 0},
                   {0, -1, phi}, {0, 1, phi}, {0, -1, -phi}, {0, 1, -phi},
                   {phi, 0, -1}, {phi, 0, 1}, {-phi, 0, -1}, {-phi, 0, 1}};
  for (glm::dvec3& p : sphere.points) p = normalized(p);
  sphere.triangles = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                      {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                      {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                      {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (int level = 0; level < subdivisions; ++level) {
    std::unordered_map<std::uint64_t, std::uint32_t> midpoints;
    midpoints.reserve(sphere.triangles.size() * 3 / 2);
    const auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      const std::uint64_t key = a < b ? (std::uint64_t{a} << 32) | b : (std::uint64_t{b} << 32) | a;
      const auto [it, inserted] =
          midpoints.try_emplace(key, static_cast<std::uint32_t>(sphere.points.size()));
      if (inserted) {
        const glm::dvec3 pa = sphere.points[a];
        const glm::dvec3 pb = sphere.points[b];
        sphere.points.push_back(normalized(glm::dvec3(pa.x + pb.x, pa.y + pb.y, pa.z + pb.z)));
      }
      return it->second;
    };
    std::vector<glm::uvec3> finer;
    finer.reserve(sphere.triangles.size() * 4);
    for (const glm::uvec3& t : sphere.triangles) {
      const std::uint32_t ab = midpoint(t.x, t.y);
      const std::uint32_t bc = midpoint(t.y, t.z);
      const std::uint32_t ca = midpoint(t.z, t.x);
      finer.emplace_back(t.x, ab, ca);
      finer.emplace_back(t.y, bc, ab);
      finer.emplace_back(t.z, ca, bc);
      finer.emplace_back(ab, bc, ca);
    }
    sphere.triangles = std::move(finer);
  }
  return sphere;
}

/// The closed surface of the box center +- half_size, each side split into cells x cells
/// quads of two triangles. Lattice points on the seams are shared, so the surface is
/// watertight; `inward` picks which way the triangles face.
Mesh grid_box(glm::vec3 center, glm::vec3 half_size, int cells, bool inward) {
  Mesh mesh;
  const auto n = static_cast<std::uint32_t>(cells);
  // Boundary lattice point (i, j, k) in [0, n]^3 -> vertex index.
  std::unordered_map<std::uint64_t, std::uint32_t> index_of;
  const auto vertex = [&](std::uint32_t i, std::uint32_t j, std::uint32_t k) {
    const std::uint64_t key = (std::uint64_t{i} << 42) | (std::uint64_t{j} << 21) | k;
    const auto [it, inserted] =
        index_of.try_emplace(key, static_cast<std::uint32_t>(mesh.vertices.size()));
    if (inserted) {
      // -1 + 2 l / n, from the exact integer 2 l - n.
      const std::uint32_t l[3] = {i, j, k};
      glm::vec3 unit;
      for (int axis = 0; axis < 3; ++axis) {
        const auto numerator = static_cast<float>(2 * static_cast<std::int64_t>(l[axis]) - n);
        unit[axis] = numerator / static_cast<float>(n);
      }
      mesh.vertices.push_back(place(center, half_size, unit));
    }
    return it->second;
  };
  for (int axis = 0; axis < 3; ++axis) {
    // (u, v, axis) is a cyclic permutation of (x, y, z), so e_u x e_v = e_axis.
    const int u = (axis + 1) % 3;
    const int v = (axis + 2) % 3;
    for (std::uint32_t side = 0; side < 2; ++side) {
      // (p00, p10, p11) faces +e_axis. The side at -1 faces +e_axis inward, the side at +1 -e_axis.
      const bool flip = (side == 1) == inward;
      for (std::uint32_t a = 0; a < n; ++a) {
        for (std::uint32_t b = 0; b < n; ++b) {
          std::uint32_t corner[4];
          const std::uint32_t du[4] = {0, 1, 1, 0};
          const std::uint32_t dv[4] = {0, 0, 1, 1};
          for (int c = 0; c < 4; ++c) {
            std::uint32_t l[3];
            l[axis] = side * n;
            l[u] = a + du[c];
            l[v] = b + dv[c];
            corner[c] = vertex(l[0], l[1], l[2]);
          }
          if (flip) {
            mesh.triangles.emplace_back(corner[0], corner[2], corner[1]);
            mesh.triangles.emplace_back(corner[0], corner[3], corner[2]);
          } else {
            mesh.triangles.emplace_back(corner[0], corner[1], corner[2]);
            mesh.triangles.emplace_back(corner[0], corner[2], corner[3]);
          }
        }
      }
    }
  }
  return mesh;
}

void check_cells(int cells, const char* what) {
  // 12 cells^2 triangles must stay within kMaxTriangles.
  if (cells < 1 || cells > 18918) {
    throw Error(std::string(what) + ": cells must be in [1, 18918], got " + std::to_string(cells));
  }
}

}  // namespace

Mesh icosphere(int subdivisions, glm::vec3 center, float radius) {
  if (subdivisions < 0 || subdivisions > kMaxSubdivisions) {
    throw Error("icosphere: subdivisions must be in [0, " + std::to_string(kMaxSubdivisions) +
                "], got " + std::to_string(subdivisions));
  }
  if (!(radius > 0.0f) || !std::isfinite(radius) || !is_finite(center)) {
    throw Error("icosphere: the radius must be positive and finite, and the center finite");
  }
  const UnitSphere sphere = unit_icosphere(subdivisions);
  Mesh mesh;
  mesh.triangles = sphere.triangles;
  mesh.vertices.reserve(sphere.points.size());
  for (const glm::dvec3& p : sphere.points) {
    mesh.vertices.push_back(place(center, glm::vec3(radius), glm::vec3(p)));
  }
  return mesh;
}

Mesh random_soup(std::size_t n, std::uint32_t seed, float max_edge) {
  if (n > kMaxTriangles) {
    throw Error("random_soup: " + std::to_string(n) + " triangles exceed the limit of " +
                std::to_string(kMaxTriangles));
  }
  if (!(max_edge > 0.0f) || !std::isfinite(max_edge)) {
    throw Error("random_soup: max_edge must be positive and finite");
  }
  // The three corners lie in a cube of side s around a random centre, so no edge is longer
  // than s * sqrt(3) = max_edge; the cube stays inside [0, 1]^3.
  float side = max_edge / std::sqrt(3.0f);
  if (side > 1.0f) side = 1.0f;
  const float half = 0.5f * side;
  const float range = 1.0f - side;
  detail::Pcg32 rng(seed);
  Mesh mesh;
  mesh.vertices.reserve(3 * n);
  mesh.triangles.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    glm::vec3 centre;
    for (int k = 0; k < 3; ++k) {
      const float offset = range * rng.next_float();
      centre[k] = half + offset;
    }
    const auto first = static_cast<std::uint32_t>(mesh.vertices.size());
    for (int corner = 0; corner < 3; ++corner) {
      glm::vec3 p;
      for (int k = 0; k < 3; ++k) {
        const float r = rng.next_float() - 0.5f;  // exact
        const float offset = r * side;
        p[k] = centre[k] + offset;
      }
      mesh.vertices.push_back(p);
    }
    mesh.triangles.emplace_back(first, first + 1, first + 2);
  }
  return mesh;
}

Mesh closed_room(int cells) {
  check_cells(cells, "closed_room");
  return grid_box(glm::vec3(0.0f), glm::vec3(1.0f), cells, /*inward=*/true);
}

Mesh dense_object_in_room(int object_subdivisions, float room_half_size) {
  if (!(room_half_size > 0.01f) || !std::isfinite(room_half_size)) {
    throw Error(
        "dense_object_in_room: room_half_size must be finite and above the object's "
        "radius 0.01");
  }
  Mesh mesh = icosphere(object_subdivisions, glm::vec3(0.0f), 0.01f);
  append(mesh, grid_box(glm::vec3(0.0f), glm::vec3(room_half_size), 1, /*inward=*/true));
  return mesh;
}

Mesh demo() {
  // The room [-1,1]^3, floor at y = -1; objects rest on the floor, apart from one small sphere
  // floating in the middle of the room. About 31k triangles.
  Mesh mesh = grid_box(glm::vec3(0.0f), glm::vec3(1.0f), 8, /*inward=*/true);
  append(mesh, icosphere(4, glm::vec3(-0.45f, -0.6f, -0.25f), 0.4f));
  append(mesh, icosphere(5, glm::vec3(0.35f, -0.75f, 0.3f), 0.25f));
  append(mesh, grid_box(glm::vec3(0.5f, -0.55f, -0.5f), glm::vec3(0.15f, 0.45f, 0.15f), 4,
                        /*inward=*/false));
  append(mesh, grid_box(glm::vec3(-0.35f, -0.9f, 0.55f), glm::vec3(0.3f, 0.1f, 0.2f), 2,
                        /*inward=*/false));
  // A row of small spheres along the front of the room.
  constexpr float kSmall = 0.06f;
  for (int i = 0; i < 10; ++i) {
    const float x = -0.81f + 0.18f * static_cast<float>(i);
    append(mesh, icosphere(2, glm::vec3(x, -1.0f + kSmall, 0.85f), kSmall));
  }
  append(mesh, icosphere(3, glm::vec3(0.0f, -0.2f, 0.0f), 0.02f));
  return mesh;
}

}  // namespace clbvh::scenes
