// Embree 3 beside clbvh in the benchmark's process (see embree_peer.hpp).
#include "benchmarks/embree_peer.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <glm/glm.hpp>
#include <ostream>
#include <thread>

#include "benchmarks/measure.hpp"

#if CLBVH_HAVE_EMBREE
#include <embree3/rtcore.h>
#endif

namespace clbvh::bench {

const char* quality_name(EmbreeQuality quality) {
  switch (quality) {
    case EmbreeQuality::Low:
      return "low";
    case EmbreeQuality::Medium:
      return "medium";
    case EmbreeQuality::High:
      return "high";
  }
  return "?";
}

Spread spread_of(std::vector<double> values) {
  Spread s;
  if (values.empty()) return s;
  std::sort(values.begin(), values.end());
  s.median = median(values);
  s.min = values.front();
  s.max = values.back();
  s.q1 = values[(values.size() - 1) / 4];
  s.q3 = values[(3 * (values.size() - 1) + 3) / 4];
  return s;
}

namespace {

bool close_t(float a, float b) { return std::fabs(a - b) <= 1e-4f * std::max(1.0f, std::fabs(a)); }

}  // namespace

Agreement EmbreePeer::compare(std::span<const Hit> ours, std::span<const Hit> theirs) {
  Agreement a;
  a.compared = std::min(ours.size(), theirs.size());
  for (std::size_t i = 0; i < a.compared; ++i) {
    const bool h0 = ours[i].prim != kMiss, h1 = theirs[i].prim != kMiss;
    if (h0 != h1) {
      ++a.hit_miss;
    } else if (h0) {
      a.t_beyond += !close_t(ours[i].t, theirs[i].t);
      a.prim += ours[i].prim != theirs[i].prim;
    }
  }
  return a;
}

Agreement EmbreePeer::compare(std::span<const std::uint8_t> ours,
                              std::span<const std::uint8_t> theirs) {
  Agreement a;
  a.compared = std::min(ours.size(), theirs.size());
  for (std::size_t i = 0; i < a.compared; ++i) a.hit_miss += (ours[i] != 0) != (theirs[i] != 0);
  return a;
}

PeerFigures run_embree_peer(const std::string& head, const Mesh& mesh,
                            std::span<const PeerRays> sets, int runs, unsigned max_leaf,
                            std::ostream& out) {
  PeerFigures fig;
  if (!embree_available()) return fig;
  fig.available = true;
  EmbreePeer peer(mesh);
  for (EmbreeQuality q : {EmbreeQuality::Low, EmbreeQuality::Medium, EmbreeQuality::High}) {
    const int qi = static_cast<int>(q);
    peer.build(q, 1);  // warm-up: Embree's thread pool and allocator
    fig.build_ms[qi] = peer.build(q, runs);
    const EmbreeBinaryBvh binary = peer.binary_bvh(q, max_leaf);
    fig.sah_cost[qi] = binary.sah_cost;
    for (const PeerRays& set : sets) {
      // One ray at a time and in packets of 16, timed in alternation on the same rays.
      constexpr EmbreePacket kPackets[] = {EmbreePacket::One, EmbreePacket::Sixteen};
      std::vector<double> times[2];
      std::vector<Hit> hits[2];
      std::vector<std::uint8_t> occl[2];
      for (int r = 0; r < runs + 1; ++r) {
        for (int p = 0; p < 2; ++p) {
          double ms = 0;
          if (set.any) {
            occl[p] = peer.occluded(set.rays, kPackets[p], &ms);
          } else {
            hits[p] = peer.trace(set.rays, kPackets[p], &ms);
          }
          if (r > 0) times[p].push_back(ms);  // the first round is the warm-up
        }
      }
      for (int p = 0; p < 2; ++p) {
        const Spread t = spread_of(times[p]);
        const double mrays =
            t.median > 0 ? static_cast<double>(set.rays.size()) / t.median / 1e3 : 0;
        (p == 0 ? fig.mrays_s : fig.mrays16_s)[qi].push_back(mrays);
        const Agreement a = set.any ? EmbreePeer::compare(set.our_occluded, occl[p])
                                    : EmbreePeer::compare(set.our_hits, hits[p]);
        std::size_t hit_count = 0;
        for (std::size_t i = 0; i < set.rays.size(); ++i) {
          hit_count += set.any ? occl[p][i] != 0 : hits[p][i].prim != kMiss;
        }
        out << head << ",\"embree\":\"" << embree_version() << "\",\"quality\":\""
            << quality_name(q) << "\",\"packet_size\":" << static_cast<int>(kPackets[p])
            << ",\"build_ms\":" << fig.build_ms[qi].median
            << ",\"build_ms_min\":" << fig.build_ms[qi].min
            << ",\"build_ms_max\":" << fig.build_ms[qi].max << ",\"sah_cost\":" << binary.sah_cost
            << ",\"sah_max_leaf\":" << max_leaf << ",\"bvh2_inner\":" << binary.inner
            << ",\"bvh2_leaves\":" << binary.leaves << ",\"bvh2_depth\":" << binary.depth
            << ",\"bvh2_references\":" << binary.references
            << ",\"bvh2_build_ms\":" << binary.build_ms << ",\"ray_kind\":\"" << set.kind
            << "\",\"rays\":" << set.rays.size() << ",\"hits\":" << hit_count
            << ",\"trace_ms\":" << t.median << ",\"trace_ms_min\":" << t.min
            << ",\"trace_ms_max\":" << t.max << ",\"mrays_s\":" << mrays
            << ",\"compared\":" << a.compared << ",\"hit_miss\":" << a.hit_miss
            << ",\"t_beyond\":" << a.t_beyond << ",\"prim_differs\":" << a.prim;
        if (kPackets[p] == EmbreePacket::Sixteen) {
          // The packets against Embree's own single rays (same scene, same rays).
          const Agreement single = set.any ? EmbreePeer::compare(occl[0], occl[p])
                                           : EmbreePeer::compare(hits[0], hits[p]);
          out << ",\"native_packets\":" << (peer.native_packets16() ? "true" : "false")
              << ",\"vs_single_hit_miss\":" << single.hit_miss
              << ",\"vs_single_t_beyond\":" << single.t_beyond
              << ",\"vs_single_prim_differs\":" << single.prim;
        }
        out << "}" << std::endl;
      }
    }
  }
  return fig;
}

#if CLBVH_HAVE_EMBREE

bool embree_available() { return true; }

std::string embree_version() {
  return "Embree " + std::to_string(RTC_VERSION_MAJOR) + "." + std::to_string(RTC_VERSION_MINOR) +
         "." + std::to_string(RTC_VERSION_PATCH);
}

namespace {

RTCBuildQuality rtc_quality(EmbreeQuality q) {
  switch (q) {
    case EmbreeQuality::Low:
      return RTC_BUILD_QUALITY_LOW;
    case EmbreeQuality::Medium:
      return RTC_BUILD_QUALITY_MEDIUM;
    case EmbreeQuality::High:
      return RTC_BUILD_QUALITY_HIGH;
  }
  return RTC_BUILD_QUALITY_MEDIUM;
}

constexpr std::size_t kPacket = 16;  // rays per rtcIntersect16 / rtcOccluded16
constexpr std::size_t kBlock = 64;   // rays per block of parallel_blocks
static_assert(kBlock % kPacket == 0, "packets are groups of 16 consecutive rays from the first");

// Runs body(first, last) over [0, n) in blocks of kBlock on every hardware thread. Embree keeps
// its error code per thread: each thread reads its own after its last block, and the first
// error found is thrown, naming `what`.
template <class Body>
void parallel_blocks(RTCDevice device, const char* what, std::size_t n, Body body) {
  const unsigned threads = std::max(1u, std::thread::hardware_concurrency());
  std::atomic<std::size_t> next{0};
  std::atomic<int> error{RTC_ERROR_NONE};
  auto work = [&] {
    for (;;) {
      const std::size_t first = next.fetch_add(kBlock);
      if (first >= n) break;
      body(first, std::min(n, first + kBlock));
    }
    const RTCError e = rtcGetDeviceError(device);
    int none = RTC_ERROR_NONE;
    if (e != RTC_ERROR_NONE) error.compare_exchange_strong(none, static_cast<int>(e));
  };
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (error != RTC_ERROR_NONE) {
    throw Error(std::string("Embree: ") + what + " failed with error " +
                std::to_string(error.load()));
  }
}

// Rays [first, first + count) into the lanes of one packet, count <= 16, and its valid mask: -1
// for those lanes; the lanes past count repeat the first ray and are masked off (0).
void to_rtc16(std::span<const Ray> rays, std::size_t first, std::size_t count, RTCRay16& out,
              int* valid) {
  for (std::size_t k = 0; k < 16; ++k) {
    const bool live = k < count;
    const Ray& r = rays[first + (live ? k : 0)];
    valid[k] = live ? -1 : 0;
    out.org_x[k] = r.origin.x;
    out.org_y[k] = r.origin.y;
    out.org_z[k] = r.origin.z;
    out.tnear[k] = r.tmin;
    out.dir_x[k] = r.dir.x;
    out.dir_y[k] = r.dir.y;
    out.dir_z[k] = r.dir.z;
    out.time[k] = 0.0f;
    out.tfar[k] = r.tmax;
    out.mask[k] = 0xFFFFFFFFu;
    out.id[k] = 0;
    out.flags[k] = 0;
  }
}

RTCRay to_rtc(const Ray& r) {
  RTCRay out;
  out.org_x = r.origin.x;
  out.org_y = r.origin.y;
  out.org_z = r.origin.z;
  out.tnear = r.tmin;
  out.dir_x = r.dir.x;
  out.dir_y = r.dir.y;
  out.dir_z = r.dir.z;
  out.time = 0.0f;
  out.tfar = r.tmax;
  out.mask = 0xFFFFFFFFu;
  out.id = 0;
  out.flags = 0;
  return out;
}

// --- the standalone binary builder ---------------------------------------------------------

struct BuildNode {
  bool leaf;
};
struct InnerNode : BuildNode {
  RTCBounds bounds[2];
  BuildNode* children[2];
  unsigned count;
};
struct LeafNode : BuildNode {
  std::size_t prims;
};

void* create_node(RTCThreadLocalAllocator alloc, unsigned int child_count, void*) {
  void* mem = rtcThreadLocalAlloc(alloc, sizeof(InnerNode), 16);
  auto* node = new (mem) InnerNode;
  node->leaf = false;
  node->count = child_count;
  node->children[0] = node->children[1] = nullptr;
  return node;
}

void set_children(void* node_ptr, void** children, unsigned int count, void*) {
  auto* node = static_cast<InnerNode*>(node_ptr);
  node->count = std::min(count, 2u);
  for (unsigned i = 0; i < node->count; ++i)
    node->children[i] = static_cast<BuildNode*>(children[i]);
}

void set_bounds(void* node_ptr, const RTCBounds** bounds, unsigned int count, void*) {
  auto* node = static_cast<InnerNode*>(node_ptr);
  for (unsigned i = 0; i < std::min(count, 2u); ++i) node->bounds[i] = *bounds[i];
}

void* create_leaf(RTCThreadLocalAllocator alloc, const RTCBuildPrimitive*, std::size_t count,
                  void*) {
  void* mem = rtcThreadLocalAlloc(alloc, sizeof(LeafNode), 16);
  auto* leaf = new (mem) LeafNode;
  leaf->leaf = true;
  leaf->prims = count;
  return leaf;
}

// The spatial split of HIGH: the triangle's polygon is clipped at the plane and each side's box
// is that of its part, within the reference's current box.
void split_triangle(const RTCBuildPrimitive* prim, unsigned int dim, float pos, RTCBounds* left,
                    RTCBounds* right, void* user) {
  const Mesh& mesh = *static_cast<const Mesh*>(user);
  const glm::uvec3 tri = mesh.triangles[prim->primID];
  const glm::vec3 v[3] = {mesh.vertices[tri.x], mesh.vertices[tri.y], mesh.vertices[tri.z]};
  glm::vec3 lo[2] = {glm::vec3(INFINITY), glm::vec3(INFINITY)};
  glm::vec3 hi[2] = {glm::vec3(-INFINITY), glm::vec3(-INFINITY)};
  auto add = [&](int side, glm::vec3 p) {
    lo[side] = glm::min(lo[side], p);
    hi[side] = glm::max(hi[side], p);
  };
  for (int i = 0; i < 3; ++i) {
    const glm::vec3 a = v[i], b = v[(i + 1) % 3];
    if (a[dim] <= pos) add(0, a);
    if (a[dim] >= pos) add(1, a);
    if ((a[dim] < pos && b[dim] > pos) || (a[dim] > pos && b[dim] < pos)) {
      const float f = (pos - a[dim]) / (b[dim] - a[dim]);
      glm::vec3 p = a + f * (b - a);
      p[dim] = pos;
      add(0, p);
      add(1, p);
    }
  }
  const glm::vec3 plo(prim->lower_x, prim->lower_y, prim->lower_z);
  const glm::vec3 phi(prim->upper_x, prim->upper_y, prim->upper_z);
  RTCBounds* out[2] = {left, right};
  for (int s = 0; s < 2; ++s) {
    glm::vec3 l = glm::max(lo[s], plo), h = glm::min(hi[s], phi);
    if (s == 0) h[dim] = std::min(h[dim], pos);
    if (s == 1) l[dim] = std::max(l[dim], pos);
    if (l.x > h.x || l.y > h.y || l.z > h.z) l = h = glm::vec3(pos);  // degenerate side
    *out[s] = RTCBounds{l.x, l.y, l.z, 0.0f, h.x, h.y, h.z, 0.0f};
  }
}

double area(const RTCBounds& b) {
  const double dx = std::max(0.0, double(b.upper_x) - b.lower_x);
  const double dy = std::max(0.0, double(b.upper_y) - b.lower_y);
  const double dz = std::max(0.0, double(b.upper_z) - b.lower_z);
  return 2.0 * (dx * dy + dy * dz + dz * dx);
}

RTCBounds merge(const RTCBounds& a, const RTCBounds& b) {
  return RTCBounds{std::min(a.lower_x, b.lower_x), std::min(a.lower_y, b.lower_y),
                   std::min(a.lower_z, b.lower_z), 0.0f,
                   std::max(a.upper_x, b.upper_x), std::max(a.upper_y, b.upper_y),
                   std::max(a.upper_z, b.upper_z), 0.0f};
}

// The cost of Bvh::Stats::sah_cost before the division by the root area: an inner node costs
// its area plus its children's costs, a leaf its area times its primitive count.
void walk(const BuildNode* node, const RTCBounds& box, std::size_t level, EmbreeBinaryBvh& out,
          double& cost) {
  if (node->leaf) {
    const auto* leaf = static_cast<const LeafNode*>(node);
    ++out.leaves;
    out.references += leaf->prims;
    cost += area(box) * static_cast<double>(leaf->prims);
    return;
  }
  const auto* inner = static_cast<const InnerNode*>(node);
  ++out.inner;
  out.depth = std::max(out.depth, level + 1);
  cost += area(box);
  for (unsigned i = 0; i < inner->count; ++i) {
    walk(inner->children[i], inner->bounds[i], level + 1, out, cost);
  }
}

}  // namespace

struct EmbreePeer::State {
  const Mesh* mesh = nullptr;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;

  void check(const char* what) const {
    const RTCError e = rtcGetDeviceError(device);
    if (e != RTC_ERROR_NONE) {
      throw Error(std::string("Embree: ") + what + " failed with error " +
                  std::to_string(static_cast<int>(e)));
    }
  }
  ~State() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

EmbreePeer::EmbreePeer(const Mesh& mesh) : state_(std::make_unique<State>()) {
  state_->mesh = &mesh;
  // CLBVH_EMBREE_CONFIG is passed to rtcNewDevice (e.g. "threads=1"); default: all threads.
  const char* config = std::getenv("CLBVH_EMBREE_CONFIG");
  state_->device = rtcNewDevice(config);
  if (!state_->device) throw Error("Embree: rtcNewDevice failed");
}

EmbreePeer::~EmbreePeer() = default;

Spread EmbreePeer::build(EmbreeQuality quality, int runs) {
  State& s = *state_;
  const Mesh& mesh = *s.mesh;
  std::vector<double> times;
  for (int r = 0; r < runs; ++r) {
    if (s.scene) {
      rtcReleaseScene(s.scene);
      s.scene = nullptr;
    }
    const auto start = Clock::now();
    RTCScene scene = rtcNewScene(s.device);
    rtcSetSceneBuildQuality(scene, rtc_quality(quality));
    RTCGeometry geom = rtcNewGeometry(s.device, RTC_GEOMETRY_TYPE_TRIANGLE);
    rtcSetGeometryBuildQuality(geom, rtc_quality(quality));
    void* v = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                      sizeof(glm::vec3), mesh.vertices.size());
    void* t = rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                      sizeof(glm::uvec3), mesh.triangles.size());
    if (!v || !t) {
      rtcReleaseGeometry(geom);
      rtcReleaseScene(scene);
      s.check("allocating the geometry buffers");
      throw Error("Embree: allocating the geometry buffers failed");
    }
    std::copy_n(mesh.vertices.data(), mesh.vertices.size(), static_cast<glm::vec3*>(v));
    std::copy_n(mesh.triangles.data(), mesh.triangles.size(), static_cast<glm::uvec3*>(t));
    rtcCommitGeometry(geom);
    rtcAttachGeometry(scene, geom);
    rtcReleaseGeometry(geom);
    rtcCommitScene(scene);
    times.push_back(ms_since(start));
    s.scene = scene;
    s.check("rtcCommitScene");
  }
  return spread_of(times);
}

bool EmbreePeer::native_packets16() const {
  return rtcGetDeviceProperty(state_->device, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED) != 0;
}

namespace {

Hit to_hit(float tfar, float u, float v, unsigned geom, unsigned prim) {
  return geom == RTC_INVALID_GEOMETRY_ID ? Hit{INFINITY, 0.0f, 0.0f, kMiss} : Hit{tfar, u, v, prim};
}

}  // namespace

std::vector<Hit> EmbreePeer::trace(std::span<const Ray> rays, EmbreePacket packet, double* ms) {
  RTCScene scene = state_->scene;
  if (!scene) throw Error("EmbreePeer::trace before build");
  std::vector<Hit> hits(rays.size());
  const auto start = Clock::now();
  const bool one = packet == EmbreePacket::One;
  auto block = [&](std::size_t first, std::size_t last) {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    if (one) {
      for (std::size_t i = first; i < last; ++i) {
        RTCRayHit rh;
        rh.ray = to_rtc(rays[i]);
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(scene, &context, &rh);
        hits[i] = to_hit(rh.ray.tfar, rh.hit.u, rh.hit.v, rh.hit.geomID, rh.hit.primID);
      }
      return;
    }
    for (std::size_t p = first; p < last; p += kPacket) {
      const std::size_t count = std::min(kPacket, last - p);
      RTCRayHit16 rh;  // RTC_ALIGN(64), as rtcIntersect16 requires
      alignas(64) int valid[kPacket];
      to_rtc16(rays, p, count, rh.ray, valid);
      std::fill_n(rh.hit.geomID, kPacket, RTC_INVALID_GEOMETRY_ID);
      std::fill_n(rh.hit.primID, kPacket, RTC_INVALID_GEOMETRY_ID);
      rtcIntersect16(valid, scene, &context, &rh);
      for (std::size_t k = 0; k < count; ++k) {
        hits[p + k] =
            to_hit(rh.ray.tfar[k], rh.hit.u[k], rh.hit.v[k], rh.hit.geomID[k], rh.hit.primID[k]);
      }
    }
  };
  parallel_blocks(state_->device, one ? "rtcIntersect1" : "rtcIntersect16", rays.size(), block);
  if (ms) *ms = ms_since(start);
  return hits;
}

std::vector<std::uint8_t> EmbreePeer::occluded(std::span<const Ray> rays, EmbreePacket packet,
                                               double* ms) {
  RTCScene scene = state_->scene;
  if (!scene) throw Error("EmbreePeer::occluded before build");
  std::vector<std::uint8_t> out(rays.size());
  const auto start = Clock::now();
  const bool one = packet == EmbreePacket::One;
  auto block = [&](std::size_t first, std::size_t last) {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    if (one) {
      for (std::size_t i = first; i < last; ++i) {
        RTCRay ray = to_rtc(rays[i]);
        rtcOccluded1(scene, &context, &ray);
        out[i] = ray.tfar == -INFINITY ? 1 : 0;
      }
      return;
    }
    for (std::size_t p = first; p < last; p += kPacket) {
      const std::size_t count = std::min(kPacket, last - p);
      RTCRay16 ray;
      alignas(64) int valid[kPacket];
      to_rtc16(rays, p, count, ray, valid);
      rtcOccluded16(valid, scene, &context, &ray);
      for (std::size_t k = 0; k < count; ++k) out[p + k] = ray.tfar[k] == -INFINITY ? 1 : 0;
    }
  };
  parallel_blocks(state_->device, one ? "rtcOccluded1" : "rtcOccluded16", rays.size(), block);
  if (ms) *ms = ms_since(start);
  return out;
}

EmbreeBinaryBvh EmbreePeer::binary_bvh(EmbreeQuality quality, unsigned max_leaf) {
  const Mesh& mesh = *state_->mesh;
  const std::size_t n = mesh.triangles.size();
  EmbreeBinaryBvh out;
  if (n == 0) return out;
  const bool high = quality == EmbreeQuality::High;
  std::vector<RTCBuildPrimitive> prims(high ? 2 * n : n);
  for (std::size_t i = 0; i < n; ++i) {
    const glm::uvec3 t = mesh.triangles[i];
    const glm::vec3 a = mesh.vertices[t.x], b = mesh.vertices[t.y], c = mesh.vertices[t.z];
    const glm::vec3 lo = glm::min(a, glm::min(b, c)), hi = glm::max(a, glm::max(b, c));
    RTCBuildPrimitive& p = prims[i];
    p.lower_x = lo.x;
    p.lower_y = lo.y;
    p.lower_z = lo.z;
    p.geomID = 0;
    p.upper_x = hi.x;
    p.upper_y = hi.y;
    p.upper_z = hi.z;
    p.primID = static_cast<unsigned>(i);
  }
  RTCBVH bvh = rtcNewBVH(state_->device);
  RTCBuildArguments args = rtcDefaultBuildArguments();
  args.byteSize = sizeof(args);
  args.buildQuality = rtc_quality(quality);
  args.buildFlags = RTC_BUILD_FLAG_NONE;
  args.maxBranchingFactor = 2;
  args.maxDepth = 1024;
  args.sahBlockSize = 1;
  args.minLeafSize = 1;
  args.maxLeafSize = std::clamp(max_leaf, 1u, unsigned{RTC_BUILD_MAX_PRIMITIVES_PER_LEAF});
  args.traversalCost = 1.0f;
  args.intersectionCost = 1.0f;
  args.bvh = bvh;
  args.primitives = prims.data();
  args.primitiveCount = n;
  args.primitiveArrayCapacity = prims.size();
  args.createNode = create_node;
  args.setNodeChildren = set_children;
  args.setNodeBounds = set_bounds;
  args.createLeaf = create_leaf;
  args.splitPrimitive = high ? split_triangle : nullptr;
  args.buildProgress = nullptr;
  args.userPtr = const_cast<Mesh*>(&mesh);
  const auto start = Clock::now();
  auto* root = static_cast<BuildNode*>(rtcBuildBVH(&args));
  out.build_ms = ms_since(start);
  if (!root) {
    rtcReleaseBVH(bvh);
    state_->check("rtcBuildBVH");
    throw Error("Embree: rtcBuildBVH returned no tree");
  }
  RTCBounds root_box{INFINITY, INFINITY, INFINITY, 0.0f, -INFINITY, -INFINITY, -INFINITY, 0.0f};
  if (root->leaf) {
    for (std::size_t i = 0; i < n; ++i) {
      const RTCBuildPrimitive& p = prims[i];
      root_box = merge(root_box, RTCBounds{p.lower_x, p.lower_y, p.lower_z, 0.0f, p.upper_x,
                                           p.upper_y, p.upper_z, 0.0f});
    }
  } else {
    const auto* inner = static_cast<const InnerNode*>(root);
    for (unsigned i = 0; i < inner->count; ++i) root_box = merge(root_box, inner->bounds[i]);
  }
  double cost = 0;
  walk(root, root_box, 0, out, cost);
  const double root_area = area(root_box);
  out.sah_cost = root_area > 0 ? cost / root_area : static_cast<double>(out.leaves);
  rtcReleaseBVH(bvh);
  return out;
}

#else  // no Embree in this build

bool embree_available() { return false; }

std::string embree_version() { return "Embree not found (install libembree-dev and reconfigure)"; }

struct EmbreePeer::State {};

EmbreePeer::EmbreePeer(const Mesh&) { throw Error(embree_version()); }
EmbreePeer::~EmbreePeer() = default;
Spread EmbreePeer::build(EmbreeQuality, int) { throw Error(embree_version()); }
std::vector<Hit> EmbreePeer::trace(std::span<const Ray>, EmbreePacket, double*) {
  throw Error(embree_version());
}
std::vector<std::uint8_t> EmbreePeer::occluded(std::span<const Ray>, EmbreePacket, double*) {
  throw Error(embree_version());
}
bool EmbreePeer::native_packets16() const { throw Error(embree_version()); }
EmbreeBinaryBvh EmbreePeer::binary_bvh(EmbreeQuality, unsigned) { throw Error(embree_version()); }

#endif

}  // namespace clbvh::bench
