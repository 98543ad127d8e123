#!/usr/bin/env python3
"""Runs `clbvh bench --quick --no-shared --no-sweep` the way a user does and checks what it
prints: the command exits 0, every builder and traversal of the benchmark gives scene lines, and
no sampled ray disagrees with the oracle. The benchmark reaches code that the unit tests reach
only in part (a hash made outside build() for every builder, every traversal on every tree), so
a crash there is caught before a user meets it. It also checks the ray sets: the shadow and
diffuse sets hold one ray per primary hit and nothing for a miss (every traversal counts the
same primary hits), Embree traced each set one ray at a time and in packets of 16, and
scripts/results.py writes the results page from these lines. Timings are not checked: they
belong to the benchmark, not to a test."""
import json
import os
import subprocess
import sys
import tempfile
from collections import defaultdict

BUILDERS = {"apetrei", "hlbvh", "hlbvh_sah", "implicit", "implicit_quantized"}
TRAVERSALS = {"packet", "stack", "stack2", "stackless"}
KINDS = ("primary", "shadow", "diffuse")
SCENE_FIELDS = ("rays", "hits", "primary_hits", "embree_medium_mrays_s", "mrays_vs_embree",
                "embree_medium_mrays16_s", "mrays_vs_embree16")
PACKET_FIELDS = ("native_packets", "vs_single_hit_miss", "vs_single_t_beyond",
                 "vs_single_prim_differs")
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts",
                       "results.py")


def view(j):
    return f"{j['scene']} ({j['view']})"


def ray_set_failures(scene, embree):
    """The shadow and diffuse sets of every view hold exactly its primary hits."""
    failures = []
    sizes = defaultdict(dict)  # view -> kind -> set of ray counts over the scene lines
    hits = defaultdict(set)    # view -> primary hit counts over the scene lines
    for j in scene:
        sizes[view(j)].setdefault(j["ray_kind"], set()).add(j["rays"])
        if j["ray_kind"] == "primary":
            hits[view(j)].add(j["hits"])
    misses = 0
    for v, by_kind in sizes.items():
        primary_hits = {j["primary_hits"] for j in scene if view(j) == v}
        if len(primary_hits) != 1 or hits[v] != primary_hits:
            failures.append(f"{v}: primary hits {sorted(hits[v])} over the traversals, "
                            f"primary_hits {sorted(primary_hits)}")
            continue
        want = primary_hits.pop()
        misses += next(iter(by_kind.get("primary", {0}))) - want
        for k in ("shadow", "diffuse"):
            if by_kind.get(k) != {want}:
                failures.append(f"{v}: {k} rays {sorted(by_kind.get(k, []))}, expected one per "
                                f"primary hit ({want})")
    if not failures and misses == 0:
        failures.append("no view has a primary miss: the ray-set check tells nothing")
    # Embree: both packet sizes on every set, on the very rays of the scene lines.
    if embree:
        seen = defaultdict(set)
        for e in embree:
            seen[(view(e), e["quality"], e["ray_kind"])].add(e.get("packet_size"))
            if sizes[view(e)].get(e["ray_kind"]) != {e["rays"]}:
                failures.append(f"Embree {view(e)} {e['ray_kind']}: {e['rays']} rays, the scene "
                                f"lines {sorted(sizes[view(e)].get(e['ray_kind'], []))}")
            if e.get("packet_size") == 16:
                failures += [f"Embree {view(e)} {e['quality']} {e['ray_kind']} x16: no {f}"
                             for f in PACKET_FIELDS if f not in e]
        for key, packets in seen.items():
            if packets != {1, 16}:
                failures.append(f"Embree {key}: packet sizes {sorted(packets, key=str)}, "
                                "expected 1 and 16")
    return failures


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
    embree = [j for j in lines if j.get("bench") == "embree" and j.get("available", True)]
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
    missing = sorted({f for j in scene for f in SCENE_FIELDS if f not in j})
    if missing:
        failures.append(f"scene lines without {', '.join(missing)}")
    else:
        failures += ray_set_failures(scene, embree)
    # The results page from these very lines (Python 3 standard library only).
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl") as f:
        f.write(run.stdout)
        f.flush()
        page = subprocess.run([sys.executable, RESULTS, f.name], capture_output=True, text=True,
                              check=False)
    if page.returncode != 0:
        failures.append(f"scripts/results.py failed on the lines: {page.stderr[-2000:]}")
    elif embree and "rtcIntersect16" not in page.stdout:
        failures.append("scripts/results.py wrote no rtcIntersect16 figures")
    for failure in failures[:20]:
        print(failure)
    print(f"{len(scene)} scene lines, {len(builders)} builders, {len(traversals)} traversals, "
          f"{len(embree)} Embree lines")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
