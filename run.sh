#!/usr/bin/env bash
# Installs what is missing, builds, then runs the main job: the device report and the radix
# sort benchmark (quick mode). Extra arguments go to `clbvh bench sort`.
set -euo pipefail
source "$(dirname "$0")/scripts/setup.sh"
clbvh_install_packages
clbvh_build
"$CLBVH_BUILD/clbvh" info
echo
echo "== radix sort benchmark (JSON lines; medians of repeated runs) =="
"$CLBVH_BUILD/clbvh" bench sort --quick "$@"
