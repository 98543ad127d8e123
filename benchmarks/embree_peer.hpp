// Embree 3 as a peer in the same process as the clbvh benchmark: the same mesh built with
// Embree's LOW / MEDIUM / HIGH qualities, the same rays traced with rtcIntersect1 /
// rtcOccluded1 and with the packets rtcIntersect16 / rtcOccluded16 on all cores, and the SAH cost
// of Embree's binary BVH (rtcBuildBVH, branching factor 2) on the convention of
// Bvh::Stats::sah_cost. Optional at configure time: without Embree (CLBVH_HAVE_EMBREE undefined)
// embree_available() is false and the constructor throws.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::bench {

/// True when this build links Embree.
bool embree_available();

/// "Embree 3.13.5" or "Embree not found (install libembree-dev and reconfigure)".
std::string embree_version();

enum class EmbreeQuality { Low, Medium, High };
const char* quality_name(EmbreeQuality quality);

/// How the rays go to Embree: one at a time (rtcIntersect1 / rtcOccluded1) or in packets of 16
/// consecutive rays (rtcIntersect16 / rtcOccluded16, RTCRayHit16 / RTCRay16 with a valid mask;
/// the last packet masked). The value is the packet size.
enum class EmbreePacket { One = 1, Sixteen = 16 };

/// Median, minimum, maximum and quartiles of repeated timings (ms).
struct Spread {
  double median = 0, min = 0, max = 0;
  double q1 = 0, q3 = 0;  // lower and upper quartile (nearest rank)
};
Spread spread_of(std::vector<double> values);

/// Figures of the standalone binary builder (rtcBuildBVH, maxBranchingFactor 2).
struct EmbreeBinaryBvh {
  double sah_cost = 0;    // (sum inner areas + sum leaf area x prims) / root area, cT = cI = 1
  std::size_t inner = 0;  // internal nodes
  std::size_t leaves = 0;
  std::size_t depth = 0;       // internal levels on the longest path (as Stats::depth)
  std::size_t references = 0;  // primitive references in leaves (> triangles with splits)
  double build_ms = 0;         // one build
};

/// How Embree's answers compare with ours on the same rays.
struct Agreement {
  std::size_t compared = 0;
  std::size_t hit_miss = 0;  // one hits, the other misses (closest) or occluded differs (any)
  std::size_t t_beyond = 0;  // both hit, |t - t'| > 1e-4 * max(1, |t|)
  std::size_t prim = 0;      // both hit, different primitive (ties on shared edges included)
};

/// One ray set of a scene with our answers on it (the reference build's stack traversal).
struct PeerRays {
  const char* kind;  // "primary", "shadow", "diffuse"
  std::span<const Ray> rays;
  bool any;                                    // occluded (any hit) rather than closest hit
  std::span<const Hit> our_hits;               // closest-hit kinds
  std::span<const std::uint8_t> our_occluded;  // any-hit kinds
};

/// Embree's figures per quality (index: EmbreeQuality), for our ratios to them.
struct PeerFigures {
  bool available = false;
  Spread build_ms[3];
  double sah_cost[3] = {0, 0, 0};    // binary rtcBuildBVH, leaves <= max_leaf
  std::vector<double> mrays_s[3];    // rtcIntersect1 / rtcOccluded1, per entry of the ray sets
  std::vector<double> mrays16_s[3];  // rtcIntersect16 / rtcOccluded16, per entry of the ray sets
};

/// Builds `mesh` with LOW, MEDIUM and HIGH (`runs` fresh builds each), traces every ray set
/// `runs` times after a warm-up one ray at a time and in packets of 16 (in alternation),
/// computes the binary BVH's SAH cost, and writes one JSON line per quality, ray set and packet
/// size to `out` (each `head` followed by the Embree fields; schema in
/// benchmarks/README.md). Returns the medians. Without Embree it writes nothing and returns
/// available = false.
PeerFigures run_embree_peer(const std::string& head, const Mesh& mesh,
                            std::span<const PeerRays> sets, int runs, unsigned max_leaf,
                            std::ostream& out);

class EmbreePeer {
 public:
  /// Creates an Embree device using every hardware thread. Throws Error without Embree.
  explicit EmbreePeer(const Mesh& mesh);
  ~EmbreePeer();
  EmbreePeer(const EmbreePeer&) = delete;
  EmbreePeer& operator=(const EmbreePeer&) = delete;

  /// `runs` fresh builds (new scene, vertex and index buffers copied in, rtcCommitScene) of the
  /// given quality; the last one is kept for tracing. Timings in ms.
  Spread build(EmbreeQuality quality, int runs);

  /// The closest hit of every ray on the kept scene (rtcIntersect1 or rtcIntersect16, blocks
  /// of 64 rays over all hardware threads), Hit::u/v as Embree reports them. `ms` gets the wall
  /// time, the conversion to Embree's ray layout included.
  std::vector<Hit> trace(std::span<const Ray> rays, EmbreePacket packet, double* ms);
  /// rtcOccluded1 or rtcOccluded16 on the kept scene, 1 where the ray hits anything.
  std::vector<std::uint8_t> occluded(std::span<const Ray> rays, EmbreePacket packet, double* ms);

  /// Whether this device traces packets of 16 natively (RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED;
  /// otherwise Embree splits them).
  bool native_packets16() const;

  /// The binary BVH of rtcBuildBVH over the triangles' boxes with this quality (HIGH: spatial
  /// splits, each split clipping the triangle, up to 2x references), leaves of at most
  /// `max_leaf` triangles terminated by SAH with cT = cI = 1.
  EmbreeBinaryBvh binary_bvh(EmbreeQuality quality, unsigned max_leaf);

  static Agreement compare(std::span<const Hit> ours, std::span<const Hit> theirs);
  static Agreement compare(std::span<const std::uint8_t> ours,
                           std::span<const std::uint8_t> theirs);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace clbvh::bench
