// An outside program written against the option and Stats names of clbvh 0.1, before they moved
// into groups (CHANGELOG.md): it must compile (with deprecation warnings) and build the same
// trees as the new names do.
#include <clbvh/clbvh.hpp>
#include <cstring>
#include <iostream>
#include <string>
#include <vector>

namespace {

int failures = 0;

void expect(bool ok, const std::string& what) {
  if (!ok) {
    std::cerr << "old_names: " << what << "\n";
    ++failures;
  }
}

std::vector<clbvh::Ray> rays_through(const clbvh::Mesh& mesh) {
  std::vector<clbvh::Ray> rays;
  for (std::size_t i = 0; i < mesh.triangles.size(); i += 7) {
    const glm::uvec3 t = mesh.triangles[i];
    const glm::vec3 c = (mesh.vertices[t.x] + mesh.vertices[t.y] + mesh.vertices[t.z]) / 3.0f;
    rays.push_back({glm::vec3(-1.0f, 0.5f, 0.5f), 0.0f, c - glm::vec3(-1.0f, 0.5f, 0.5f), 10.0f});
  }
  return rays;
}

// The same tree: the same figures and the same hits, bit for bit.
void expect_same(clbvh::Context& context, const clbvh::Mesh& mesh, const clbvh::BuildOptions& old,
                 const clbvh::BuildOptions& now, const std::string& what) {
  const clbvh::Bvh a = clbvh::build(context, mesh, old);
  const clbvh::Bvh b = clbvh::build(context, mesh, now);
  const clbvh::Bvh::Stats& s = a.stats();
  const clbvh::Bvh::Stats& t = b.stats();
  expect(s.builder == t.builder && s.nodes == t.nodes && s.leaves == t.leaves &&
             s.depth == t.depth && s.sah_cost == t.sah_cost && s.bytes == t.bytes,
         what + ": the old names build another tree");
  // The old Stats names read what the new ones hold.
  expect(s.cluster_count == s.hlbvh.cluster_count && s.cluster_bits == s.hlbvh.cluster_bits &&
             s.top_depth == s.hlbvh.top_depth && s.implicit_leaf_size == s.implicit.leaf_size &&
             s.implicit_quantized == s.implicit.quantized && s.hash_ms == s.stackless.hash_ms &&
             s.hash_bytes == s.stackless.hash_bytes && s.stackless_fallback == s.stackless.fallback,
         what + ": an old Stats name differs from its new one");
  expect(t.cluster_count == s.cluster_count && t.cluster_bits == s.cluster_bits &&
             t.top_depth == s.top_depth && t.implicit_leaf_size == s.implicit_leaf_size &&
             t.implicit_quantized == s.implicit_quantized && t.hash_bytes == s.hash_bytes &&
             t.stackless_fallback == s.stackless_fallback,
         what + ": the old Stats names differ between the two builds");
  const std::vector<clbvh::Ray> rays = rays_through(mesh);
  const std::vector<clbvh::Hit> ha = clbvh::trace(context, a, rays);
  const std::vector<clbvh::Hit> hb = clbvh::trace(context, b, rays);
  expect(std::memcmp(ha.data(), hb.data(), ha.size() * sizeof(clbvh::Hit)) == 0,
         what + ": the hits differ");
}

}  // namespace

int main() {
  try {
    clbvh::Context context;
    const clbvh::Mesh mesh = clbvh::scenes::random_soup(3000, 7, 0.05f);

    // Assignment to the old names, as 0.1 programs wrote it.
    clbvh::BuildOptions hl;
    hl.builder = clbvh::Builder::Hlbvh;
    hl.cluster_bits = 9;
    hl.cluster_bits_max = 12;
    hl.top_bins = 8;
    hl.cluster_sah = true;
    hl.stackless_hash = true;
    clbvh::BuildOptions hl_new;
    hl_new.builder = clbvh::Builder::Hlbvh;
    hl_new.hlbvh = {.cluster_bits = 9, .cluster_bits_max = 12, .top_bins = 8, .cluster_sah = true};
    hl_new.stackless.hash_at_build = true;
    expect_same(context, mesh, hl, hl_new, "hlbvh");
    const clbvh::BuildOptions copy = hl;  // copies keep the old fields
    expect(copy.cluster_bits == 9 && copy.top_bins == 8 && copy.cluster_sah, "a copy lost them");
    expect(clbvh::build(context, mesh, copy).stats().cluster_bits > 0, "hlbvh: no clusters");

    // Designated initialisers of the old names, in their old order.
    const clbvh::BuildOptions im{.builder = clbvh::Builder::Implicit,
                                 .implicit_leaf_size = 2,
                                 .implicit_quantize = true,
                                 .local_size = 0};
    const clbvh::BuildOptions im_new{.builder = clbvh::Builder::Implicit,
                                     .implicit = {.leaf_size = 2, .quantize = true}};
    expect_same(context, mesh, im, im_new, "implicit");
    expect(im.implicit_leaf_size == 2 && im.implicit_quantize, "reading the old names back");
    expect(clbvh::build(context, mesh, im).stats().implicit_leaf_size == 2, "implicit: leaf size");

    // An old option out of range is refused under its new name.
    clbvh::BuildOptions bad;
    bad.top_bins = 1;
    try {
      clbvh::build(context, mesh, bad);
      expect(false, "top_bins 1 was accepted");
    } catch (const clbvh::Error& e) {
      expect(e.option == "BuildOptions::hlbvh.top_bins", "top_bins 1: option " + e.option);
    }

    std::cout << "old names: " << (failures == 0 ? "the same trees" : "FAILED") << "\n";
    return failures == 0 ? 0 : 1;
  } catch (const clbvh::Error& e) {
    std::cerr << "old_names: " << e.what() << "\n";
    return 1;
  }
}
