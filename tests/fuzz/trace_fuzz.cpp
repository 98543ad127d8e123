// libFuzzer entry point for build + trace: the input decodes into a tiny mesh (1-16 triangles
// over a pool of 3-26 vertices on a 1/16 grid, scaled and moved; shared vertices, repeated
// indices, coplanar, collinear and coincident triangles all come out of the grid) and up to 48
// rays (grid origins; directions on the grid, aimed exactly at a vertex or an edge midpoint, or
// with +-0, denormal or huge components; tmin/tmax from a small table with 0, -inf, inf,
// point and inverted intervals). Every builder of kStabilityBuilders builds the mesh, both
// traversals answer trace() and occluded(), and each answer must equal the brute-force oracle
// bit for bit (closest hit) and exactly (any hit). A mismatch prints the case and aborts; a
// clbvh::Error from a valid mesh is a finding too. Scales stay in 1e-4 .. 1e5, clear of the
// documented float limits (README.md, "Numerical limits").
#include <clbvh/clbvh.hpp>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <vector>

#include "lib/oracle.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/stability.hpp"

namespace {

using clbvh::Hit;
using clbvh::Mesh;
using clbvh::Ray;

// Reads bytes from the input; past its end every read gives 0.
class Input {
 public:
  Input(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  std::uint8_t byte() { return pos_ < size_ ? data_[pos_++] : 0; }
  bool done() const { return pos_ >= size_; }
  // A coordinate on the 1/16 grid in [-8, 8).
  float grid() { return static_cast<float>(static_cast<int>(byte()) - 128) / 16.0f; }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

constexpr float kInf = std::numeric_limits<float>::infinity();

[[noreturn]] void finding(const Mesh& mesh, const Ray& ray, const char* what, const Hit& got,
                          const Hit& want) {
  std::fprintf(stderr, "trace_fuzz: %s\n  %s\n  got      %s\n  expected %s\n  mesh (%zu):\n", what,
               clbvh::test::describe(ray).c_str(), clbvh::test::describe(got).c_str(),
               clbvh::test::describe(want).c_str(), mesh.triangles.size());
  for (const glm::uvec3& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const glm::vec3 v = mesh.vertices[t[k]];
      std::fprintf(stderr, "   (%a, %a, %a)", v.x, v.y, v.z);
    }
    std::fprintf(stderr, "\n");
  }
  std::abort();
}

clbvh::Context& fuzz_context() {
  static clbvh::Context context;
  return context;
}

}  // namespace

// Before the first input: every program the inputs use (each builder of kStabilityBuilders,
// both traversals, both code widths) compiled once. With an empty PoCL cache they take longer
// than libFuzzer's per-input -timeout (10 s in scripts/fuzz.sh) when the first input pays for
// them all.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  Mesh mesh;
  for (int i = 0; i < 16; ++i) {
    const auto x = static_cast<float>(i % 4), y = static_cast<float>(i / 4);
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{x, y, 0.0f}, {x + 1, y, 0.5f}, {x, y + 1, 1.0f}});
    mesh.triangles.emplace_back(base, base + 1, base + 2);
  }
  const std::vector<Ray> rays = {{{1.5f, 1.5f, -5.0f}, 0.0f, {0.0f, 0.0f, 1.0f}, kInf}};
  for (const clbvh::MortonBits bits : {clbvh::MortonBits::Bits30, clbvh::MortonBits::Bits63}) {
    clbvh::BuildOptions options;
    options.morton_bits = bits;
    for (const clbvh::test::BuilderChoice& b : clbvh::test::kStabilityBuilders) {
      b.apply(options);
      const clbvh::Bvh bvh = clbvh::build(fuzz_context(), mesh, options);
      for (const clbvh::test::TraversalChoice& t : clbvh::test::kStabilityTraversals) {
        clbvh::TraceOptions to;
        t.apply(to);
        (void)clbvh::trace(fuzz_context(), bvh, rays, to);
        (void)clbvh::occluded(fuzz_context(), bvh, rays, to);
      }
    }
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  clbvh::Context& context = fuzz_context();
  Input in(data, size);

  // Mesh: counts, then the coordinate transform, then the pool and the index triples.
  const std::size_t triangles = 1 + in.byte() % 16;
  const std::size_t vertices = 3 + in.byte() % 24;
  const std::uint8_t transform = in.byte();
  const float scales[4] = {1.0f, 1e-4f, 1e3f, 1.0f};
  const float scale = scales[transform % 4];
  const glm::vec3 offset = (transform / 4) % 2 != 0 ? glm::vec3(1e5f, -1e5f, 3e4f) : glm::vec3(0);
  const std::uint8_t build_byte = in.byte();
  Mesh mesh;
  for (std::size_t i = 0; i < vertices; ++i) {
    const float x = in.grid(), y = in.grid(), z = in.grid();
    mesh.vertices.push_back(glm::vec3(x, y, z) * scale + offset);
  }
  for (std::size_t i = 0; i < triangles; ++i) {
    const std::uint32_t a = in.byte() % vertices, b = in.byte() % vertices,
                        c = in.byte() % vertices;
    mesh.triangles.emplace_back(a, b, c);
  }

  // Rays: 8 bytes each until the input ends (at least one).
  const float tmins[8] = {0.0f, 0.0f, 0.0f, -kInf, 0.5f, 1e-4f, 1.0f, 2.0f};
  const float tmaxs[8] = {kInf, kInf, 1.0f, 0.5f, 2.0f, 1.0f, 0.0f, -kInf};
  const float odd[8] = {0.0f, -0.0f, 1e-40f, -1e-40f, 1e-45f, 1e30f, -1e30f, 1e-30f};
  std::vector<Ray> rays;
  do {
    const glm::vec3 origin = glm::vec3(in.grid(), in.grid(), in.grid()) * scale + offset;
    const std::uint8_t kind = in.byte();
    const std::uint8_t pick = in.byte();
    glm::vec3 dir;
    if (kind % 4 == 0) {
      // Exactly at a vertex or an edge midpoint.
      const glm::uvec3 t = mesh.triangles[pick % triangles];
      const int e = (pick / 16) % 3;
      const glm::vec3 p = mesh.vertices[t[e]];
      const glm::vec3 q = mesh.vertices[t[(e + 1) % 3]];
      dir = ((pick / 64) % 2 != 0 ? 0.5f * (p + q) : p) - origin;
      (void)in.byte();
    } else {
      dir = glm::vec3(in.grid(), in.grid(), 0.0f);
      dir.z = static_cast<float>(static_cast<int>(pick) - 128) / 16.0f;
      if (kind % 4 == 2) dir[(kind / 4) % 3] = odd[(kind / 16) % 8];  // +-0, denormal, huge
      if (kind % 4 == 3) dir *= (kind / 4) % 2 != 0 ? 1e-30f : 1e20f;
    }
    const std::uint8_t range = in.byte();
    rays.push_back({origin, tmins[range % 8] * ((range / 64) % 2 != 0 ? 1.0f : scale), dir,
                    tmaxs[(range / 8) % 8]});
  } while (!in.done() && rays.size() < 48);

  std::vector<Hit> want(rays.size());
  for (std::size_t i = 0; i < rays.size(); ++i) want[i] = clbvh::ref::trace_brute(mesh, rays[i]);

  clbvh::BuildOptions options;
  options.max_leaf_size = 1 + build_byte % 4;
  options.morton_bits = build_byte / 4 % 3 == 0   ? clbvh::MortonBits::Auto
                        : build_byte / 4 % 3 == 1 ? clbvh::MortonBits::Bits30
                                                  : clbvh::MortonBits::Bits63;
  for (const clbvh::test::BuilderChoice& b : clbvh::test::kStabilityBuilders) {
    b.apply(options);
    try {
      const clbvh::Bvh bvh = clbvh::build(context, mesh, options);
      for (const clbvh::test::TraversalChoice& t : clbvh::test::kStabilityTraversals) {
        clbvh::TraceOptions to;
        t.apply(to);
        const std::vector<Hit> hits = clbvh::trace(context, bvh, rays, to);
        const std::vector<std::uint8_t> any = clbvh::occluded(context, bvh, rays, to);
        for (std::size_t i = 0; i < rays.size(); ++i) {
          if (!clbvh::test::same_hit(hits[i], want[i])) {
            std::fprintf(stderr, "builder %s, traversal %s\n", b.name, t.name);
            finding(mesh, rays[i], "closest hit differs from the oracle", hits[i], want[i]);
          }
          if (any[i] != (want[i].prim != clbvh::kMiss ? 1 : 0)) {
            std::fprintf(stderr, "builder %s, traversal %s, occluded %d\n", b.name, t.name,
                         int{any[i]});
            finding(mesh, rays[i], "any hit differs from the oracle", hits[i], want[i]);
          }
        }
      }
    } catch (const clbvh::Error& e) {
      std::fprintf(stderr, "trace_fuzz: clbvh::Error on a valid mesh (builder %s): %s\n", b.name,
                   e.what());
      std::abort();
    }
  }
  return 0;
}
