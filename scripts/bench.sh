#!/usr/bin/env bash
# One command for the benchmark suite: installs what is missing (as scripts/setup.sh does, plus
# Embree and matplotlib), builds, runs `clbvh bench` into out/bench.jsonl (progress on stderr)
# and draws the four charts into out/charts/ (PNG and SVG).
#   scripts/bench.sh [--quick] [more clbvh bench options, e.g. --no-sweep or scene.obj files]
# Environment: CLBVH_BENCH_OUT=DIR (default out/), CLBVH_DEVICE picks the OpenCL device.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
CLBVH_PACKAGES+=("${CLBVH_BENCH_PACKAGES[@]}")
clbvh_install_packages
clbvh_build
out="${CLBVH_BENCH_OUT:-$CLBVH_ROOT/out}"
mkdir -p "$out/charts"
"$CLBVH_BUILD/clbvh" bench "$@" >"$out/bench.jsonl"
# Debian's matplotlib belongs to the system Python; a python3 of pyenv or a venv lacks it.
python=python3
if [[ -x /usr/bin/python3 ]] && /usr/bin/python3 -c "import matplotlib" 2>/dev/null; then
  python=/usr/bin/python3
fi
"$python" "$CLBVH_ROOT/benchmarks/plot.py" --out "$out/charts" "$out/bench.jsonl"
echo "clbvh: results in $out/bench.jsonl, charts in $out/charts/" >&2
