// validate: the checks a mesh given as arrays must pass.
#include <gtest/gtest.h>

#include <clbvh/clbvh.hpp>
#include <limits>
#include <string>

namespace {

using clbvh::Error;
using clbvh::Mesh;

constexpr float kNan = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

Mesh triangle() {
  Mesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  mesh.triangles = {{0, 1, 2}};
  return mesh;
}

std::string error_of(const Mesh& mesh, std::string_view what = "mesh") {
  try {
    clbvh::validate(mesh, what);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Mesh, ValidMeshPasses) {
  EXPECT_NO_THROW(clbvh::validate(triangle()));
  EXPECT_NO_THROW(clbvh::validate(Mesh{}));
  Mesh unused_vertices = triangle();
  unused_vertices.vertices.push_back({5, 5, 5});
  EXPECT_NO_THROW(clbvh::validate(unused_vertices));
  Mesh zero_area = triangle();
  zero_area.triangles.push_back({1, 1, 1});
  EXPECT_NO_THROW(clbvh::validate(zero_area));  // degenerate but legal
}

TEST(Mesh, NanVertex) {
  Mesh mesh = triangle();
  for (int i = 0; i < 10; ++i) mesh.vertices.push_back({0, 0, 0});
  mesh.vertices[12] = {kNan, 0, 1};
  EXPECT_EQ(error_of(mesh), "mesh: vertex 12 has a non-finite coordinate (nan, 0, 1)");
}

TEST(Mesh, InfiniteVertex) {
  Mesh mesh = triangle();
  mesh.vertices[1].z = -kInf;
  EXPECT_EQ(error_of(mesh, "scene"), "scene: vertex 1 has a non-finite coordinate (1, 0, -inf)");
}

TEST(Mesh, FirstBadVertexIsNamed) {
  Mesh mesh = triangle();
  mesh.vertices[2].y = kInf;
  mesh.vertices[1].x = kNan;
  EXPECT_NE(error_of(mesh).find("vertex 1 "), std::string::npos);
}

TEST(Mesh, IndexEqualToVertexCount) {
  Mesh mesh = triangle();
  mesh.triangles.push_back({0, 1, 2});
  mesh.triangles.push_back({0, 3, 2});
  EXPECT_EQ(error_of(mesh), "mesh: triangle 2 has vertex index 3, but the mesh has 3 vertices");
}

TEST(Mesh, IndexKMiss) {
  Mesh mesh = triangle();
  mesh.triangles[0].z = clbvh::kMiss;
  EXPECT_EQ(error_of(mesh, "m"),
            "m: triangle 0 has vertex index 4294967295, but the mesh has 3 vertices");
}

TEST(Mesh, TrianglesWithoutVertices) {
  Mesh mesh;
  mesh.triangles = {{0, 0, 0}};
  EXPECT_NE(error_of(mesh).find("but the mesh has 0 vertices"), std::string::npos);
}

}  // namespace
