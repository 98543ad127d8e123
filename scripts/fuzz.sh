#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (AddressSanitizer + UBSan) into build-fuzz/ and runs
# each for a bounded time: ./scripts/fuzz.sh [seconds per target, default 30].
set -euo pipefail
source "$(dirname "$0")/setup.sh"
CLBVH_PACKAGES+=(clang libclang-rt-14-dev)
clbvh_install_packages
seconds="${1:-30}"
build="$CLBVH_ROOT/build-fuzz"
cmake -S "$CLBVH_ROOT" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DCLBVH_FUZZ=ON -DCLBVH_BUILD_TESTS=OFF -DCLBVH_BUILD_TOOLS=OFF -DCLBVH_INSTALL=OFF >/dev/null
cmake --build "$build" -j "$(nproc 2>/dev/null || echo 2)"
export POCL_CACHE_DIR="$build/pocl-cache"
status=0
for fuzzer in "$build"/*_fuzz; do
  name="$(basename "$fuzzer")"
  corpus="$build/corpus/$name"
  mkdir -p "$corpus"
  seeds="$CLBVH_ROOT/tests/fuzz/seeds/$name"
  # trace_fuzz builds OpenCL kernels inside its first inputs; PoCL and LLVM keep about 4 MB of
  # that for the process's life, which LeakSanitizer reports as leaks of libpocl.so and
  # libLLVM-15.so (never of clbvh), so leak checks (libFuzzer's per input, LeakSanitizer's at
  # exit) are off for it (see scripts/sanitize.sh).
  leaks=1
  if [[ "$name" == trace_fuzz ]]; then leaks=0; fi
  echo "== $name for ${seconds}s"
  if ! ASAN_OPTIONS="detect_leaks=$leaks${ASAN_OPTIONS:+:$ASAN_OPTIONS}" \
      "$fuzzer" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -detect_leaks="$leaks" -artifact_prefix="$build/" \
      "$corpus" $( [[ -d "$seeds" ]] && echo "$seeds" ) 2>"$build/$name.log"; then
    tail -50 "$build/$name.log"
    status=1
  else
    grep -E "stat::number_of_executed_units|Done" "$build/$name.log" | tail -2 || true
  fi
done
exit $status
