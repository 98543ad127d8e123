// The device stages every builder shares: mesh upload, scene/centroid bounds, Morton codes.
// Each function only enqueues work on the context's in-order queue; results stay on the device.
#pragma once

#include <cstddef>
#include <cstdint>

#include "host/context_impl.hpp"
#include "kernels/types.h"

namespace clbvh::detail {

/// A mesh resident on the device: packed float[3] vertices and uint[3] triangles.
struct DeviceMesh {
  Buffer vertices;
  Buffer triangles;
  std::uint32_t vertex_count = 0;
  std::uint32_t prim_count = 0;
};

/// Uploads `mesh` (which must already be validated) into `out`, reusing its buffers.
void upload_mesh(ContextImpl& ctx, const Mesh& mesh, DeviceMesh& out);

/// Work-group shape of the bounds reduction. 0 means the default for the device type.
struct BoundsConfig {
  std::size_t local = 0;   // work-group size of both reduction kernels
  std::size_t groups = 0;  // work-groups of the first kernel
  int chunked = -1;        // 1: contiguous chunks per work-item (CPU), 0: strided (GPU)
};

/// Reduces the scene box and the centroid box of every triangle into `bounds` (one
/// SceneBounds). `partials` is scratch. An empty mesh gives empty boxes.
void compute_bounds(ContextImpl& ctx, const DeviceMesh& mesh, Buffer& partials, Buffer& bounds,
                    const BoundsConfig& config = {});

/// Writes the Morton code of each triangle's centroid over the centroid box in `bounds` into
/// `keys` (uint for 30 bits, ulong for 63 bits) and the triangle index into `values`.
void compute_morton(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& bounds,
                    unsigned code_bits, Buffer& keys, Buffer& values, std::size_t local = 0);

/// Writes the vertices of the triangle at each sorted position (`order`, n = mesh.prim_count)
/// into `tris` (TriVerts[n], allocated here): the triangles in the order traversal reads them.
/// `local` 0 means the tuned or default work-group size.
void gather_triangles(ContextImpl& ctx, const DeviceMesh& mesh, const Buffer& order, Buffer& tris,
                      std::size_t local);

}  // namespace clbvh::detail
