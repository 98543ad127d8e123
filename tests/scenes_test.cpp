// The procedural scenes: counts, closedness, orientation and bit-exact determinism.
#include <gtest/gtest.h>

#include <bit>
#include <clbvh/clbvh.hpp>
#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <utility>

#include "lib/random.hpp"

namespace {

using clbvh::Mesh;
namespace scenes = clbvh::scenes;

/// FNV-1a over the bits of every coordinate and index.
std::uint64_t hash_of(const Mesh& mesh) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  const auto add = [&h](std::uint32_t word) {
    for (int byte = 0; byte < 4; ++byte) {
      h ^= (word >> (8 * byte)) & 0xffu;
      h *= 0x100000001b3ull;
    }
  };
  for (const glm::vec3& p : mesh.vertices) {
    for (int k = 0; k < 3; ++k) add(std::bit_cast<std::uint32_t>(p[k]));
  }
  for (const glm::uvec3& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) add(t[k]);
  }
  return h;
}

/// "" when every edge is shared by exactly two triangles that run it in opposite directions
/// (a closed, consistently oriented surface), else what is wrong.
std::string closedness_problem(const Mesh& mesh) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> directed;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const glm::uvec3 t = mesh.triangles[i];
    if (t.x == t.y || t.y == t.z || t.z == t.x) {
      return "triangle " + std::to_string(i) + " repeats a vertex";
    }
    for (int k = 0; k < 3; ++k) ++directed[{t[k], t[(k + 1) % 3]}];
  }
  for (const auto& [edge, count] : directed) {
    const std::string name = std::to_string(edge.first) + "->" + std::to_string(edge.second);
    if (count != 1) return "edge " + name + " is used " + std::to_string(count) + " times";
    const auto reverse = directed.find({edge.second, edge.first});
    if (reverse == directed.end()) return "edge " + name + " has no opposite";
  }
  return "";
}

glm::vec3 normal_of(const Mesh& mesh, const glm::uvec3& t) {
  const glm::vec3 a = mesh.vertices[t.x];
  const glm::vec3 e1 = mesh.vertices[t.y] - a;
  const glm::vec3 e2 = mesh.vertices[t.z] - a;
  return {e1.y * e2.z - e1.z * e2.y, e1.z * e2.x - e1.x * e2.z, e1.x * e2.y - e1.y * e2.x};
}

glm::vec3 centroid_of(const Mesh& mesh, const glm::uvec3& t) {
  return (mesh.vertices[t.x] + mesh.vertices[t.y] + mesh.vertices[t.z]) / 3.0f;
}

float dot(glm::vec3 a, glm::vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

clbvh::Aabb bounds_of(const Mesh& mesh) {
  clbvh::Aabb box;
  for (const glm::vec3& p : mesh.vertices) {
    for (int k = 0; k < 3; ++k) {
      box.lower[k] = std::min(box.lower[k], p[k]);
      box.upper[k] = std::max(box.upper[k], p[k]);
    }
  }
  return box;
}

TEST(Scenes, Pcg32ReferenceValues) {
  // pcg32-demo of the reference C library: pcg32_srandom_r(&rng, 42, 54).
  clbvh::detail::Pcg32 rng(42u, 54u);
  const std::uint32_t expected[] = {0xa15c02b7, 0x7b47f409, 0xba1d3330,
                                    0x83d2f293, 0xbfa4784b, 0xcbed606e};
  for (const std::uint32_t value : expected) EXPECT_EQ(rng.next_u32(), value);
}

TEST(Scenes, Pcg32FloatsInUnitInterval) {
  clbvh::detail::Pcg32 rng(7);
  float lowest = 1.0f;
  float highest = 0.0f;
  for (int i = 0; i < 100000; ++i) {
    const float x = rng.next_float();
    ASSERT_GE(x, 0.0f);
    ASSERT_LT(x, 1.0f);
    lowest = std::min(lowest, x);
    highest = std::max(highest, x);
  }
  EXPECT_LT(lowest, 0.001f);
  EXPECT_GT(highest, 0.999f);
}

TEST(Scenes, IcosphereCounts) {
  for (int s = 0; s <= 4; ++s) {
    const Mesh mesh = scenes::icosphere(s);
    const std::size_t faces = std::size_t{20} << (2 * s);
    EXPECT_EQ(mesh.triangles.size(), faces) << s;
    EXPECT_EQ(mesh.vertices.size(), faces / 2 + 2) << s;  // Euler: V = F/2 + 2
  }
}

TEST(Scenes, IcosphereIsClosed) {
  for (int s = 0; s <= 4; ++s) EXPECT_EQ(closedness_problem(scenes::icosphere(s)), "") << s;
}

TEST(Scenes, IcosphereFacesOutward) {
  const glm::vec3 center(0.5f, -2.0f, 3.0f);
  const Mesh mesh = scenes::icosphere(3, center, 0.25f);
  for (const glm::uvec3& t : mesh.triangles) {
    ASSERT_GT(dot(normal_of(mesh, t), centroid_of(mesh, t) - center), 0.0f);
  }
}

TEST(Scenes, IcosphereOnTheSphere) {
  const glm::vec3 center(1.0f, 2.0f, -3.0f);
  const Mesh mesh = scenes::icosphere(4, center, 2.0f);
  for (const glm::vec3& p : mesh.vertices) {
    const glm::vec3 d = p - center;
    ASSERT_NEAR(std::sqrt(dot(d, d)), 2.0f, 1e-5f);
  }
  EXPECT_NO_THROW(clbvh::validate(mesh));
}

TEST(Scenes, IcosphereBadArguments) {
  EXPECT_THROW(scenes::icosphere(-1), clbvh::Error);
  EXPECT_THROW(scenes::icosphere(11), clbvh::Error);
  EXPECT_THROW(scenes::icosphere(1, glm::vec3(0.0f), 0.0f), clbvh::Error);
  EXPECT_THROW(scenes::icosphere(1, glm::vec3(0.0f), -1.0f), clbvh::Error);
  EXPECT_THROW(scenes::icosphere(1, glm::vec3(0.0f), std::nanf("")), clbvh::Error);
  EXPECT_THROW(scenes::icosphere(1, glm::vec3(INFINITY, 0, 0), 1.0f), clbvh::Error);
}

TEST(Scenes, ClosedRoomCounts) {
  for (int cells = 1; cells <= 5; ++cells) {
    const Mesh mesh = scenes::closed_room(cells);
    const auto c = static_cast<std::size_t>(cells);
    EXPECT_EQ(mesh.triangles.size(), 12 * c * c);
    EXPECT_EQ(mesh.vertices.size(), 6 * c * c + 2);  // shared along the seams
  }
}

TEST(Scenes, ClosedRoomIsClosed) {
  for (int cells = 1; cells <= 6; ++cells) {
    EXPECT_EQ(closedness_problem(scenes::closed_room(cells)), "") << cells;
  }
}

TEST(Scenes, ClosedRoomFacesInward) {
  const Mesh mesh = scenes::closed_room(4);
  for (const glm::uvec3& t : mesh.triangles) {
    ASSERT_LT(dot(normal_of(mesh, t), centroid_of(mesh, t)), 0.0f);
  }
}

TEST(Scenes, ClosedRoomOnTheGrid) {
  const Mesh mesh = scenes::closed_room(4);
  for (const glm::vec3& p : mesh.vertices) {
    bool on_wall = false;
    for (int k = 0; k < 3; ++k) {
      // Every coordinate is exactly -1 + l / 2.
      EXPECT_EQ(std::fmod(p[k] + 1.0f, 0.5f), 0.0f) << p[k];
      on_wall = on_wall || std::fabs(p[k]) == 1.0f;
    }
    EXPECT_TRUE(on_wall);
  }
  const clbvh::Aabb box = bounds_of(mesh);
  EXPECT_EQ(box.lower, glm::vec3(-1.0f));
  EXPECT_EQ(box.upper, glm::vec3(1.0f));
}

TEST(Scenes, ClosedRoomBadCells) {
  EXPECT_THROW(scenes::closed_room(0), clbvh::Error);
  EXPECT_THROW(scenes::closed_room(-3), clbvh::Error);
  EXPECT_THROW(scenes::closed_room(1 << 20), clbvh::Error);
}

TEST(Scenes, DenseObjectInRoom) {
  const Mesh mesh = scenes::dense_object_in_room(3, 1000.0f);
  EXPECT_EQ(mesh.triangles.size(), 1280u + 12u);
  EXPECT_EQ(closedness_problem(mesh), "");
  const clbvh::Aabb box = bounds_of(mesh);
  EXPECT_EQ(box.lower, glm::vec3(-1000.0f));
  EXPECT_EQ(box.upper, glm::vec3(1000.0f));
  // The object: the first 642 vertices, radius 0.01 around the origin.
  for (std::size_t i = 0; i < 642; ++i) {
    const glm::vec3 p = mesh.vertices[i];
    ASSERT_NEAR(std::sqrt(dot(p, p)), 0.01f, 1e-7f);
  }
  EXPECT_THROW(scenes::dense_object_in_room(2, 0.005f), clbvh::Error);
}

TEST(Scenes, DemoSizeAndShape) {
  const Mesh mesh = scenes::demo();
  EXPECT_GE(mesh.triangles.size(), 10000u);
  EXPECT_LE(mesh.triangles.size(), 50000u);
  EXPECT_NO_THROW(clbvh::validate(mesh));
  EXPECT_EQ(closedness_problem(mesh), "");  // the room and every object are closed
  const clbvh::Aabb box = bounds_of(mesh);
  EXPECT_EQ(box.lower, glm::vec3(-1.0f));
  EXPECT_EQ(box.upper, glm::vec3(1.0f));
}

TEST(Scenes, RandomSoup) {
  const Mesh mesh = scenes::random_soup(5000, 7, 0.1f);
  ASSERT_EQ(mesh.triangles.size(), 5000u);
  ASSERT_EQ(mesh.vertices.size(), 15000u);
  for (const glm::vec3& p : mesh.vertices) {
    for (int k = 0; k < 3; ++k) {
      ASSERT_GE(p[k], 0.0f);
      ASSERT_LE(p[k], 1.0f);
    }
  }
  float longest = 0.0f;
  for (const glm::uvec3& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const glm::vec3 e = mesh.vertices[t[k]] - mesh.vertices[t[(k + 1) % 3]];
      longest = std::max(longest, std::sqrt(dot(e, e)));
    }
  }
  EXPECT_LE(longest, 0.1f * (1.0f + 1e-5f));
  EXPECT_GT(longest, 0.05f);
  // A huge max_edge still stays in the unit cube.
  for (const glm::vec3& p : scenes::random_soup(100, 1, 10.0f).vertices) {
    ASSERT_GE(std::min({p.x, p.y, p.z}), 0.0f);
    ASSERT_LE(std::max({p.x, p.y, p.z}), 1.0f);
  }
  EXPECT_TRUE(scenes::random_soup(0, 1).triangles.empty());
  EXPECT_THROW(scenes::random_soup(10, 1, 0.0f), clbvh::Error);
  EXPECT_THROW(scenes::random_soup(10, 1, std::nanf("")), clbvh::Error);
}

TEST(Scenes, SameSeedSameMesh) {
  EXPECT_EQ(hash_of(scenes::random_soup(1000, 3)), hash_of(scenes::random_soup(1000, 3)));
  EXPECT_NE(hash_of(scenes::random_soup(1000, 3)), hash_of(scenes::random_soup(1000, 4)));
  EXPECT_EQ(hash_of(scenes::demo()), hash_of(scenes::demo()));
}

TEST(Scenes, SameBitsOnEveryPlatform) {
  // Golden hashes, computed on x86-64 and equal with GCC 12 at -O0 and at -O3 -march=native
  // -ffp-contract=fast, and with Clang 14 at -O2 -march=native. A different value on another
  // platform or compiler means a scene is not reproducible there (FMA contraction, say): fix
  // that rather than the number. Change a number only when a scene is changed on purpose.
  EXPECT_EQ(hash_of(scenes::icosphere(3)), 0x343f5f8ee8ae321dull);
  EXPECT_EQ(hash_of(scenes::icosphere(2, glm::vec3(0.1f, 0.2f, 0.3f), 0.7f)),
            0x964f9c21f2a014faull);
  EXPECT_EQ(hash_of(scenes::closed_room(3)), 0x607dd5dd62a9fbf5ull);
  EXPECT_EQ(hash_of(scenes::dense_object_in_room(2)), 0xe7742dab4b8a03e5ull);
  EXPECT_EQ(hash_of(scenes::random_soup(1000, 42, 0.05f)), 0x1c664b4e4546875eull);
  EXPECT_EQ(hash_of(scenes::demo()), 0x1d8aab1c511cd6b2ull);
}

}  // namespace
