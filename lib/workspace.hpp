// The scratch of every device stage of build(), refit() and the queries, as typed members: one
// struct per stage, declared beside the stage that owns it (host/stages.hpp, host/radix_sort.hpp,
// lib/build.hpp, lib/implicit.hpp, lib/stackless.hpp, lib/trace.hpp). Buffers only grow and are
// kept between calls, so repeated calls of similar sizes allocate nothing.
#pragma once

#include "host/context_impl.hpp"
#include "host/radix_sort.hpp"
#include "host/stages.hpp"
#include "lib/build.hpp"
#include "lib/implicit.hpp"
#include "lib/stackless.hpp"
#include "lib/trace.hpp"
#include "lib/wide.hpp"

namespace clbvh::detail {

/// The stages' scratch, in pipeline order.
struct Workspace {
  DeviceMesh mesh;             // upload: the caller's mesh (or a refit's vertices) on the device
  BoundsScratch bounds;        // bounds: partials and the scene bounds later stages read
  CodesScratch codes;          // Morton codes, duplicate count, 63-bit refinement
  RadixSorter sorter;          // sort
  HierarchyScratch hierarchy;  // Apetrei hierarchy (and HLBVH's bottom-up finish)
  HlbvhScratch hlbvh;          // HLBVH clusters and top levels
  ImplicitScratch implicit;    // implicit tree levels and quantisation
  WideScratch wide;            // the wide collapse and its refit
  HashScratch hash;            // Binder-Keller hash build
  TraceScratch trace;          // traversal: rays, results, status, counters
};

/// The workspace of a build, refit or query on `ctx`. Today one per Context, shared by every
/// call (a Context serves one thread): this is the one place where a Context usable from
/// several threads gives each call its own workspace, or takes the lock that the call then
/// holds (docs/DECISIONS.md, "The tree kind as a type, the stages' scratch in one Workspace").
inline Workspace& workspace(ContextImpl& ctx) { return ctx.service<Workspace>(); }

}  // namespace clbvh::detail
