// The triangles' vertices in sorted order (TriVerts), the leaves that the binary trees'
// traversals read: one random read per triangle of the caller's arrays.

// morton_gather_triangles
// Index space: n work-items (any local size), one per sorted position.
// In:  [0] vertices (float[3] each), [1] triangles (uint[3] each), [2] order: the triangle at
//      each sorted position, [3] n.
// Out: [4] tris: the three vertices of the triangle at each sorted position (TriVerts).
// A kernel of its own so that its random reads are all independent: in apetrei_build they
// would sit between atomic exchanges, which on x86 wait for every earlier load, so the cache
// misses of one leaf could not overlap those of the next (docs/DECISIONS.md).
// Builder::Implicit, which has no atomics, gathers in its own bottom launch instead
// (oibvh_gather_leaves in build/oibvh.cl).
__kernel void morton_gather_triangles(__global const float* vertices,
                                      __global const uint* triangles, __global const uint* order,
                                      uint n, __global TriVerts* tris) {
  const uint i = get_global_id(0);
  if (i >= n) return;
  const uint3 t = vload3(order[i], triangles);
  vstore3(load_vertex(vertices, t.x), 0, tris[i].v);
  vstore3(load_vertex(vertices, t.y), 1, tris[i].v);
  vstore3(load_vertex(vertices, t.z), 2, tris[i].v);
}
