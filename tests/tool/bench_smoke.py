#!/usr/bin/env python3
"""Runs `clbvh bench --quick --no-shared --no-sweep` the way a user does and checks what it
prints: the command exits 0, every builder and traversal of the benchmark gives scene lines, and
no sampled ray disagrees with the oracle. The benchmark reaches code that the unit tests reach
only in part (a hash made outside build() for every builder, every traversal on every tree), so
a crash there is caught before a user meets it. Timings are not checked: they belong to the
benchmark, not to a test."""
import json
import subprocess
import sys

BUILDERS = {"apetrei", "hlbvh", "hlbvh_sah", "implicit", "implicit_quantized"}
TRAVERSALS = {"packet", "stack", "stack2", "stackless"}


def main() -> int:
    tool = sys.argv[1]
    run = subprocess.run([tool, "bench", "--quick", "--no-shared", "--no-sweep"],
                         capture_output=True, text=True, check=False)
    if run.returncode != 0:
        print(run.stderr[-4000:])
        print(f"clbvh bench exited with {run.returncode}")
        return 1
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    scene = [j for j in lines if j.get("bench") == "scene"]
    failures = []
    builders = {j["builder"] for j in scene}
    traversals = {j["traversal"] for j in scene}
    if builders != BUILDERS:
        failures.append(f"builders {sorted(builders)}, expected {sorted(BUILDERS)}")
    if traversals != TRAVERSALS:
        failures.append(f"traversals {sorted(traversals)}, expected {sorted(TRAVERSALS)}")
    wrong = [j for j in scene if j.get("mismatches") != 0 or j.get("sampled", 0) == 0]
    for j in wrong[:5]:
        failures.append(f"{j['scene']} {j['builder']} {j['traversal']} {j['ray_kind']}: "
                        f"{j.get('mismatches')} of {j.get('sampled')} sampled rays disagree")
    for failure in failures:
        print(failure)
    print(f"{len(scene)} scene lines, {len(builders)} builders, {len(traversals)} traversals")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
