#!/usr/bin/env bash
# Builds everything with AddressSanitizer + UndefinedBehaviorSanitizer (-DCLBVH_SANITIZE=ON)
# into build-asan/ and runs the whole test suite there once: ./scripts/sanitize.sh [ctest args].
set -euo pipefail
source "$(dirname "$0")/setup.sh"
clbvh_install_packages
CLBVH_BUILD="$CLBVH_ROOT/build-asan"
# -O1 -g1, as AddressSanitizer's documentation advises (-O1 or higher for speed; line tables
# are all its reports need): the sanitized test files compile in about half the time of -O2
# -g (tests/trace_test.cpp: 28 s against 60 s). CMakeLists.txt keeps the oracle at -O2.
clbvh_build -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DCLBVH_SANITIZE=ON
# The kernels are the same programs as in build/ (same source, options and device), so the
# sanitized run shares build/'s PoCL cache instead of compiling every kernel again.
mkdir -p "$CLBVH_ROOT/build/pocl-cache"
if [[ ! -e "$CLBVH_BUILD/pocl-cache" ]]; then ln -s ../build/pocl-cache "$CLBVH_BUILD/pocl-cache"; fi
# detect_leaks=0: every test that compiles a kernel ends with LeakSanitizer reports of about
# 3 MB in some 4600 allocations, all allocated inside libpocl.so and libLLVM-15.so (PoCL's
# program build keeps LLVM state it never frees); none in clbvh (measured on Debian 12, PoCL
# 3.1). With leaks on, those tests fail for the runtime's sake.
# UBSan aborts on the first finding (-fno-sanitize-recover=undefined in CMakeLists.txt).
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=0:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=0}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
cd "$CLBVH_BUILD"
# Install.FindPackageConsumer is left to the plain run: the installed libclbvh.a is
# instrumented here and an outside project does not link the sanitizer runtimes.
# (the portability label runs the plain build's tests on the other implementations: not again)
ctest --output-on-failure -j "$(nproc 2>/dev/null || echo 2)" -E '^Install[.]' -LE portability "$@"
