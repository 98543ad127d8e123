// A scene whose boxes reach towards the float range: the quantised trees' fallback cases.
#pragma once

#include <cstdint>

#include "clbvh/clbvh.hpp"

namespace clbvh::test {

/// An icosphere of radius 1 (scenes::icosphere(2)) and two small triangles near x = -/+`x`
/// (finite, so validate() accepts them), each at x, 0.99 x.
inline Mesh sphere_with_far_triangles(float x) {
  Mesh mesh = scenes::icosphere(2);
  for (const float at : {-x, x}) {
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.push_back({at, 0.0f, 0.0f});
    mesh.vertices.push_back({at * 0.99f, 1.0f, 0.0f});
    mesh.vertices.push_back({at * 0.99f, 0.0f, 1.0f});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  return mesh;
}

}  // namespace clbvh::test
