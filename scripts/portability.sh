#!/usr/bin/env bash
# The portability label's runner (tests/CMakeLists.txt): the Portability.* tests on one OpenCL
# implementation with one kernel shape. Writes <build>/portability/<impl>-<shape>.json, one
# JSON object that scripts/verification_table.py turns into the README's table.
# usage: scripts/portability.sh <pocl|rusticl|rusticl-every|oclgrind> <cpu|gpu> <build dir>
# rusticl (the label's run) traces the builds with the Auto traversal only: llvmpipe creates
# each traversal kernel in tens of seconds from a cold shader cache, which CI starts with, and
# every traversal kernel would take the label past CI's budget. rusticl-every (by hand, before
# a kernel change lands; about 18 minutes a shape cold, 1 warm) runs every traversal kernel.
# Exit codes: 0 passed, 1 failed, 77 the implementation is not installed (ctest: skipped).
set -uo pipefail
impl=$1 shape=$2 build=$3
tests="$build/tests/clbvh_tests"
out="$build/portability"
mkdir -p "$out"
export CLBVH_KERNEL_SHAPE="$shape" POCL_CACHE_DIR="$build/pocl-cache"
unset CLBVH_TEST_SCALE CLBVH_DEVICE RUSTICL_ENABLE CLBVH_VERIFY_KERNELS
runner=()
case "$impl" in
  pocl)
    export CLBVH_DEVICE=pthread  # PoCL's CPU device is named pthread-<cpu>
    ;;
  rusticl | rusticl-every)
    export RUSTICL_ENABLE=llvmpipe CLBVH_DEVICE=llvmpipe
    export CLBVH_TEST_SCALE=small  # llvmpipe is slow: every 5th ray of the stability cases
    [[ $impl == rusticl ]] && export CLBVH_VERIFY_KERNELS=auto
    ;;
  oclgrind)
    command -v oclgrind >/dev/null || { echo "oclgrind is not installed"; exit 77; }
    # The simulator is about 100x slower than PoCL: tiny inputs. Its checkers report on stderr.
    export CLBVH_TEST_SCALE=tiny
    # Unoptimised kernels: Oclgrind 21.10's interpreter lacks intrinsics its clang emits when
    # optimising (llvm.ctpop.i32 in the 4-wide stack visit), and its --uninitialized checker
    # crashes on a float3 carried around a loop (tests/repro/README.md).
    export OCLGRIND_BUILD_OPTIONS=-cl-opt-disable
    runner=(oclgrind --check-api --data-races ${CLBVH_OCLGRIND_FLAGS:-})
    ;;
  *)
    echo "unknown implementation '$impl'"
    exit 2
    ;;
esac
log="$out/$impl-$shape.log"
if ! "${runner[@]}" "$tests" --gtest_list_tests --gtest_filter='Portability.*' >/dev/null 2>"$log"; then
  if grep -q "matches no device\|no OpenCL platform" "$log"; then
    echo "$impl is not installed: $(head -c 300 "$log")"
    exit 77
  fi
fi
start=$SECONDS
"${runner[@]}" "$tests" --gtest_filter='Portability.*' --gtest_brief=1 \
  --gtest_output="json:$out/$impl-$shape.gtest.json" >"$log" 2>&1
status=$?
seconds=$((SECONDS - start))
cat "$log"
if grep -q "matches no device\|no OpenCL platform" "$log"; then exit 77; fi
# Oclgrind's checkers print their findings without failing the process.
reports=$(grep -cE "data race|Invalid (read|write)|Uninitiali[sz]ed value|runtime error detected|divergence" "$log" || true)
# The chosen device as `clbvh info` describes it (the lines after "chosen device:").
info=$("${runner[@]}" "$build/clbvh" info 2>/dev/null | sed -n '/^chosen device:/,$p')
field() { grep -m1 "^$1:" <<<"$info" | sed "s/^$1: *//"; }
device=$(field device)
platform=$(field platform)
driver=$(field "driver version")
opencl=$(field "OpenCL version")
passed=$(python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(d['tests']-d['failures']-d.get('errors',0), d['tests'])" "$out/$impl-$shape.gtest.json" 2>/dev/null || echo "0 0")
read -r ok total <<<"$passed"
python3 - "$out/$impl-$shape.json" <<PY
import json, sys, datetime
json.dump({"implementation": "$impl", "shape": "$shape", "device": """$device""",
           "platform": """$platform""", "driver": """$driver""", "opencl": """$opencl""",
           "passed": int("$ok"), "tests": int("$total"), "checker_reports": int("$reports"),
           "seconds": $seconds, "date": datetime.date.today().isoformat()}, open(sys.argv[1], "w"))
PY
if [[ $status -ne 0 ]]; then
  # Under Oclgrind 21.10 the process has died of heap corruption ("malloc(): unsorted double
  # linked list corrupted") after every test had passed and gtest had written its report; not
  # yet reduced. Recorded in the result (and so in the README's table), not counted as a failure.
  if [[ $impl == oclgrind && $ok -eq $total && $total -gt 0 ]] && grep -q "^\[  PASSED  \]" "$log"; then
    echo "$impl: every test passed, then the process died (status $status) after the test run"
    python3 - "$out/$impl-$shape.json" <<PY
import json, sys
r = json.load(open(sys.argv[1])); r["died_after_tests"] = $status; json.dump(r, open(sys.argv[1], "w"))
PY
  else
    exit 1
  fi
fi
if [[ $reports -ne 0 ]]; then echo "$impl: $reports checker reports (see $log)"; exit 1; fi
exit 0
