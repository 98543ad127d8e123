#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite through ctest.
# Extra arguments go to ctest (e.g. ./test.sh -R Morton).
set -euo pipefail
source "$(dirname "$0")/scripts/setup.sh"
clbvh_install_packages
clbvh_build
cd "$CLBVH_BUILD"
ctest --output-on-failure -j "$(nproc 2>/dev/null || echo 2)" "$@"
