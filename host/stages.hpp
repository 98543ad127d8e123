// The device stages every builder shares, in build() order: the mesh upload, the scene and
// centroid bounds (BoundsScratch), the Morton codes with their duplicate count and 63-bit
// refinement (CodesScratch), and the leaves: the triangles gathered into sorted order
// (kernels/build/bounds.cl, morton.cl, gather.cl). Each function only enqueues work on the
// context's in-order queue (except where it says it blocks); results stay on the device.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

#include "host/context_impl.hpp"
#include "kernels/types.h"

namespace clbvh::detail {

/// A mesh resident on the device: packed float[3] vertices and uint[3] triangles.
struct DeviceMesh {
  Buffer vertices;
  Buffer triangles;
  Buffer centroids;  // float[3 prim_count], x of every triangle, then y, then z: compute_bounds
  std::uint32_t vertex_count = 0;
  std::uint32_t prim_count = 0;
};

/// The scratch of the bounds stage: the per-group partial boxes, and the scene and centroid
/// boxes (one SceneBounds) that every later stage of a build reads.
struct BoundsScratch {
  Buffer partials;  // "bounds partials": 12 floats per work-group of morton_bounds_partial
  Buffer bounds;    // "scene bounds": SceneBounds
};

/// The scratch of the Morton code stage beyond the tree's own keys and order: what the 63-bit
/// refinement (refine_morton63) writes on its way, one word for the duplicate count and then
/// the refinement's status, and the refined codes (swapped into the tree when the refinement
/// succeeds, so of exact size).
struct CodesScratch {
  Buffer values_unsorted;   // uint[n]: the refinement's codes' triangle indices (unused)
  Buffer counter;           // uint: the duplicate count, then the refinement status
  Buffer wide;              // ulong[n]: the refined 63-bit codes in sorted order
  Buffer wide_by_triangle;  // ulong[n]: the 63-bit codes by triangle
};

/// Enqueues the upload of a mesh's arrays into `out`, reusing its buffers, without waiting for
/// it: the arrays must outlive the copies (until a blocking read or finish), and be validated
/// before a kernel reads `out`.
void upload_mesh(ContextImpl& ctx, std::span<const glm::vec3> vertices,
                 std::span<const glm::uvec3> triangles, DeviceMesh& out);

/// Work-group shape of the bounds reduction. 0 means the default for the device type.
struct BoundsConfig {
  std::size_t local = 0;   // work-group size of both reduction kernels
  std::size_t groups = 0;  // work-groups of the first kernel
  int chunked = -1;        // 1: contiguous chunks per work-item (CPU), 0: strided (GPU)
};

/// Reduces the scene box and the centroid box of every triangle into `bounds` (one
/// SceneBounds), and writes each triangle's centroid into mesh.centroids. `partials` is
/// scratch. An empty mesh gives empty boxes.
void compute_bounds(ContextImpl& ctx, DeviceMesh& mesh, Buffer& partials, Buffer& bounds,
                    const BoundsConfig& config = {});

/// Writes the Morton code of each triangle's centroid (mesh.centroids, from compute_bounds)
/// over the centroid box in `bounds` into `keys` (uint for 30 bits, ulong for 63 bits) and the
/// triangle index into `values`. `shape`: one triangle per work-item (GPUs), or kMortonPerItem
/// consecutive triangles per work-item in vector lanes (CPUs, where a group's work-items run
/// one after another as scalar code); Auto picks by device type. Both give the same codes.
enum class MortonShape { Auto, PerTriangle, Lanes };
constexpr std::size_t kMortonPerItem = 64;  // MORTON_PER_ITEM in kernels/build/morton.cl
void compute_morton(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& bounds,
                    unsigned code_bits, Buffer& keys, Buffer& values, std::size_t local = 0,
                    MortonShape shape = MortonShape::Auto);

/// What refine_morton63 did: `ok` when the 63-bit order is in place; the time of its code and
/// run-sorting kernels.
struct Refine63 {
  bool ok = false;
  double codes_ms = 0.0;
  double sort_ms = 0.0;
};

/// From the sorted 30-bit codes `keys30` and their `order` to the sorted 63-bit codes in
/// `keys63` (allocated here) and `order`, the order a full sort of the 63-bit codes gives,
/// without a second sort: kernels/build/morton.cl morton_refine63_*. Blocks until done. Returns
/// ok = false, with `order` no longer sorted, where the scene's cells do not nest or a run of
/// equal 30-bit codes exceeds kMaxRefineRun: the caller then sorts the 63-bit codes itself.
/// `codes`, `values` and `status` are scratch.
struct Refine63Scratch {
  Buffer& codes;
  Buffer& values;
  Buffer& status;
};
Refine63 refine_morton63(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& bounds,
                         const Buffer& keys30, Buffer& keys63, Buffer& order,
                         const Refine63Scratch& scratch, std::size_t local = 0);

/// Counts sorted keys (uint, or ulong where `wide`) equal to their successor into *dups, with
/// morton_count_duplicates into `counter`: at once (one host round trip), or with `deferred` by a
/// copy that only enqueues, which a later blocking read waits for (dups must outlive the
/// queue's run of it).
void count_duplicates(ContextImpl& ctx, const Buffer& keys, bool wide, std::uint32_t n,
                      Buffer& counter, bool deferred, cl_uint* dups);

/// The longest run of equal 30-bit codes refine_morton63 sorts with one work-item.
constexpr std::uint32_t kMaxRefineRun = 4096;

/// Writes the vertices of the triangle at each sorted position (`order`, n = mesh.prim_count)
/// into `tris` (TriVerts[n], allocated here): the triangles in the order traversal reads them.
/// `local` 0 means the tuned or default work-group size.
void gather_triangles(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& order, Buffer& tris,
                      std::size_t local);

}  // namespace clbvh::detail
