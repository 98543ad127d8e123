#!/usr/bin/env bash
# Shared set-up of run.sh and test.sh: installs missing Debian packages (as root, with apt-get,
# non-interactively; mesa-opencl-icd and oclgrind are the second and third OpenCL
# implementations of the portability label), then configures and builds into build/. Sourced.
set -euo pipefail

CLBVH_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CLBVH_BUILD="${CLBVH_BUILD:-$CLBVH_ROOT/build}"
CLBVH_PACKAGES=(cmake g++ make pkg-config pocl-opencl-icd ocl-icd-opencl-dev opencl-clhpp-headers
  opencl-c-headers clinfo libglm-dev googletest libgtest-dev libtinyobjloader-dev libstb-dev
  zlib1g-dev mesa-opencl-icd oclgrind)
# The benchmark's extras, installed by scripts/bench.sh only (the build and the tests do without
# them): Embree 3 as the peer in `clbvh bench`, matplotlib for benchmarks/plot.py.
CLBVH_BENCH_PACKAGES=(libembree-dev python3-matplotlib)

clbvh_install_packages() {
  local missing=()
  for p in "${CLBVH_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]})); then
    echo "clbvh: installing missing packages: ${missing[*]}" >&2
    local sudo=()
    if [[ $(id -u) -ne 0 ]]; then sudo=(sudo); fi
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      "${missing[@]}"
  fi
}

clbvh_build() {
  local jobs
  jobs="$(nproc 2>/dev/null || echo 2)"
  cmake -S "$CLBVH_ROOT" -B "$CLBVH_BUILD" -DCMAKE_BUILD_TYPE=Release "$@" >/dev/null
  cmake --build "$CLBVH_BUILD" -j "$jobs"
}

# Kernels compile once into this cache; later runs load them in milliseconds.
export POCL_CACHE_DIR="${POCL_CACHE_DIR:-$CLBVH_BUILD/pocl-cache}"
