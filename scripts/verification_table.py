#!/usr/bin/env python3
"""Writes the README's verification table from the portability label's results.

usage: scripts/verification_table.py [build dir] [README.md]
Reads <build>/portability/<impl>-<shape>.json (scripts/portability.sh writes one per ctest run
of the label) and replaces the lines between the README's verification-table markers.
"""
import glob
import json
import os
import sys

BEGIN = "<!-- verification-table:begin -->"
END = "<!-- verification-table:end -->"
ORDER = {"pocl": 0, "rusticl": 1, "rusticl-every": 2, "oclgrind": 3}


def rows(build):
    results = []
    for path in glob.glob(os.path.join(build, "portability", "*-*.json")):
        if path.endswith(".gtest.json"):
            continue
        with open(path) as f:
            results.append(json.load(f))
    results.sort(key=lambda r: (ORDER.get(r["implementation"], 9), r["shape"]))
    lines = [
        "| implementation | version | device | kernel shape | tests passed | checker reports | date |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        version = r.get("driver", "")
        checker = str(r["checker_reports"]) if r["implementation"] == "oclgrind" else "-"
        if r.get("died_after_tests"):
            checker += "; the process died after the tests (heap corruption)"
        lines.append(
            f"| {r.get('platform') or r['implementation']} | {version} | {r['device']} | "
            f"{r['shape']} | {r['passed']} of {r['tests']} ({r['seconds']} s) | {checker} | "
            f"{r['date']} |")
    return lines


def main():
    build = sys.argv[1] if len(sys.argv) > 1 else "build"
    readme = sys.argv[2] if len(sys.argv) > 2 else "README.md"
    table = rows(build)
    if len(table) == 2:
        sys.exit(f"no results in {build}/portability: run `ctest -L portability` first")
    with open(readme) as f:
        text = f.read()
    if BEGIN not in text or END not in text:
        sys.exit(f"{readme} has no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    with open(readme, "w") as f:
        f.write(head + BEGIN + "\n" + "\n".join(table) + "\n" + END + tail)
    print("\n".join(table))


if __name__ == "__main__":
    main()
