#!/usr/bin/env bash
# Installs what is missing, builds, then runs the main job: builds the BVH of a scene (the
# embedded demo scene, or the OBJ given), renders it with primary and shadow rays, writes the
# shaded image and a heat map of traversal work into out/, and prints the report.
#   ./run.sh [scene.obj] [--out DIR] [--size N] [--inside|--outside] [--max-leaf K]
set -euo pipefail
source "$(dirname "$0")/scripts/setup.sh"
clbvh_install_packages
clbvh_build
"$CLBVH_BUILD/clbvh" info
"$CLBVH_BUILD/clbvh" render "$@"
echo "Benchmarks: $CLBVH_BUILD/clbvh bench [--quick] (scenes) and $CLBVH_BUILD/clbvh bench sort"
echo "Charts: scripts/bench.sh [--quick] writes out/bench.jsonl and out/charts/*.png|svg" \
  "(build time vs SAH, time to image, work-group sweep, accuracy; Embree beside clbvh)"
echo "Tuning: $CLBVH_BUILD/clbvh tune [--quick] writes this device's work-group sizes"
