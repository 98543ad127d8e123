// An outside program written against the installed package only.
#include <clbvh/clbvh.hpp>

#include <cstdint>
#include <iostream>
#include <vector>

int main() {
  try {
    const clbvh::Mesh mesh = clbvh::parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "inline");
    clbvh::validate(mesh);
    clbvh::Context context;
    const clbvh::Bvh bvh = clbvh::build(context, mesh);
    // The grouped options and Stats: no deprecation warning (run_consumer_test.cmake checks).
    clbvh::BuildOptions options{.builder = clbvh::Builder::Hlbvh, .hlbvh = {.cluster_bits = 9}};
    options.stackless.hash_at_build = true;
    const clbvh::BuildOptions copy = options;
    const clbvh::Bvh hl = clbvh::build(context, mesh, copy);
    const bool grouped = hl.stats().hlbvh.cluster_count == 1 &&
                         hl.stats().implicit.leaf_size == 0 && !hl.stats().stackless.fallback;
    const clbvh::Ray rays[] = {{{0.25f, 0.25f, -1.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, 10.0f},
                               {{2.0f, 2.0f, -1.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, 10.0f}};
    clbvh::Hit hits[2];
    clbvh::trace_into(context, bvh, rays, hits);
    const std::vector<std::uint8_t> blocked = clbvh::occluded(context, bvh, rays);
    std::cout << "clbvh " << clbvh::version() << " on " << context.device_name() << ": "
              << mesh.triangles.size() << " triangle(s), hit t = " << hits[0].t << ", "
              << (hits[1].prim == clbvh::kMiss ? "miss" : "hit") << "\n";
    const bool right = hits[0].prim == 0 && hits[0].t == 1.0f && hits[1].prim == clbvh::kMiss &&
                       blocked[0] == 1 && blocked[1] == 0;
    return mesh.triangles.size() == 1 && right && grouped ? 0 : 1;
  } catch (const clbvh::Error& e) {
    std::cerr << "consumer: " << e.what() << "\n";
    return 1;
  }
}
