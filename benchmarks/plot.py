#!/usr/bin/env python3
"""Charts of `clbvh bench` results (JSON lines, schema in benchmarks/README.md).

    python3 benchmarks/plot.py [--out DIR] [--scenes a,b,...] results.jsonl [more.jsonl ...]

Writes four charts, each as PNG and SVG, into DIR (default out/charts):
  build_vs_sah      build time against SAH cost, one point per builder and Embree quality, per
                    scene (error bars: min..max of the repeated builds)
  time_to_image     build + trace time against the number of rays traced, one curve per
                    builder and Embree quality (primary rays; band: the fastest and slowest
                    repeats; Embree MEDIUM also in packets of 16, "x16") and one for
                    Builder::Auto (the curve of the builder it picked for the scene; the
                    legend gives its largest ratio to the best of Apetrei, HLBVH and
                    Implicit over the range), as in
                    figure 2 of Meister et al., "A Survey on Bounding Volume Hierarchies for
                    Ray Tracing" (2021)
  wg_sweep          throughput (M rays/s or M triangles/s) against work-group size, per
                    kernel (error bars: min..max; the dashed line is the default size)
  accuracy          mismatches against the brute-force oracle per builder x traversal
                    (must be 0), and Embree's disagreements with clbvh on the same rays (one
                    ray at a time and in packets of 16, "x16")
Needs matplotlib (Debian: python3-matplotlib).
"""
import argparse
import gzip
import json
import math
import os
import sys
from collections import OrderedDict, defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

BUILDER_STYLE = {
    "apetrei": ("tab:blue", "o"),
    "hlbvh": ("tab:orange", "s"),
    "implicit": ("tab:purple", "D"),
    "implicit_quantized": ("tab:pink", "d"),
    "hlbvh_sah": ("tab:red", "s"),
    "apetrei w4": ("tab:cyan", "o"),
    "apetrei w8": ("tab:olive", "o"),
    "hlbvh w4": ("tab:brown", "s"),
    "hlbvh w8": ("tab:gray", "s"),
    "hlbvh_sah w4": ("gold", "s"),
    "hlbvh_sah w8": ("tab:green", "s"),
    "oibvh": ("tab:purple", "D"),
    "embree low": ("0.55", "v"),
    "embree medium": ("0.3", "^"),
    "embree high": ("0.0", "P"),
    "embree medium x16": ("0.3", "^"),
}


def packet_size(r):
    """Embree lines: 1 (rtcIntersect1/rtcOccluded1) or 16 (rtcIntersect16/rtcOccluded16); lines
    written before the packets were measured lack the field and are 1."""
    return r.get("packet_size", 1)


def style(name):
    return BUILDER_STYLE.get(name, ("tab:green", "x"))


def read(paths):
    rows = []
    for path in paths:
        opener = gzip.open if path.endswith(".gz") else open
        with opener(path, "rt") as f:
            for number, line in enumerate(f, 1):
                line = line.strip()
                if not line.startswith("{"):
                    continue
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as e:
                    sys.exit(f"{path}:{number}: not a JSON line ({e})")
    return rows


def machine_caption(rows):
    machines = [r for r in rows if r.get("bench") == "machine"]
    if not machines:
        devices = {r.get("device") for r in rows if r.get("device")}
        return "device: " + ", ".join(sorted(devices))
    m = machines[0]
    loads = [r.get("loadavg_1m", 0) for r in machines]
    return (f"{m.get('cpu', '?')} ({m.get('hardware_threads', '?')} threads), OpenCL: "
            f"{m.get('device', '?')}; {m.get('embree', '')}; {m.get('date', '')}; "
            f"load average {min(loads):.1f}-{max(loads):.1f}")


DPI = 110


def save(fig, out, name, caption):
    fig.text(0.5, 0.005, caption, ha="center", va="bottom", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    for ext in ("png", "svg"):
        path = os.path.join(out, f"{name}.{ext}")
        fig.savefig(path, dpi=DPI)
        print(path)
    plt.close(fig)


def grid(n):
    cols = min(n, 3)
    rows = max(1, math.ceil(n / cols))
    return rows, cols


def config_name(r):
    """A scene line's builder with its width where the tree is wide ("apetrei w4"); the
    binary trees keep the builder's name."""
    w = r.get("width", 2)
    return r["builder"] if w <= 2 else f"{r['builder']} w{w}"


def scene_key(r):
    return r["scene"] if r.get("view", "outside") == "outside" else f"{r['scene']} (inside)"


def chart_build_vs_sah(rows, out, caption, wanted):
    # One point per (scene, builder): build figures are the same on every line of a builder.
    points = defaultdict(OrderedDict)
    for r in rows:
        if r.get("bench") == "scene" and r.get("view") == "outside":
            name = config_name(r)
        elif r.get("bench") == "embree" and r.get("quality") and r.get("view") == "outside":
            name = "embree " + r["quality"]
        else:
            continue
        if wanted and r["scene"] not in wanted:
            continue
        points[r["scene"]].setdefault(
            name, (r["build_ms"], r.get("build_ms_min", r["build_ms"]),
                   r.get("build_ms_max", r["build_ms"]), r["sah_cost"]))
    if not points:
        return
    nrows, ncols = grid(len(points))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.6 * nrows), squeeze=False)
    for ax, (scene, by_builder) in zip(axes.flat, points.items()):
        for name, (ms, lo, hi, sah) in by_builder.items():
            color, marker = style(name)
            ax.errorbar([ms], [sah], xerr=[[ms - lo], [hi - ms]], fmt=marker, color=color,
                        capsize=3, label=name)
        ax.set_xscale("log")
        ax.set_xlabel("build ms (median, min..max)")
        ax.set_ylabel("SAH cost (cT = cI = 1)")
        ax.set_title(scene)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(points):]:
        ax.axis("off")
    fig.suptitle("Build time against tree quality (lower left is better)")
    save(fig, out, "build_vs_sah", caption)


def chart_time_to_image(rows, out, caption, wanted):
    # Primary rays; ours with the library's default traversal on the device (the stack kernel,
    # in packets where Packets::Auto takes them) at the default work-group size.
    curves = defaultdict(OrderedDict)
    scene_rays = {}
    for r in rows:
        if r.get("ray_kind") != "primary" or (wanted and r.get("scene") not in wanted):
            continue
        default = "packet" if r.get("packets_auto") else "stack"
        if r.get("bench") == "scene" and r.get("traversal") == default and r.get("wg", 0) == 0:
            name = config_name(r)
        elif r.get("bench") == "embree" and r.get("quality") and packet_size(r) == 1:
            name = "embree " + r["quality"]
        elif r.get("bench") == "embree" and r.get("quality") == "medium":
            name = f"embree medium x{packet_size(r)}"
        else:
            continue
        rays = r["rays"]
        scene_rays[scene_key(r)] = rays
        curves[scene_key(r)].setdefault(name, (
            r["build_ms"], r.get("build_ms_min", r["build_ms"]), r.get("build_ms_max", r["build_ms"]),
            r["trace_ms"] / rays, r.get("trace_ms_min", r["trace_ms"]) / rays,
            r.get("trace_ms_max", r["trace_ms"]) / rays))
    if not curves:
        return
    # Builder::Auto's pick per scene ("auto" lines): its curve is the picked builder's (the
    # same build; the auto line's own build_ms, timed apart, is only a cross-check).
    picks = {}
    for r in rows:
        if r.get("bench") == "auto" and (not wanted or r.get("scene") in wanted):
            picks.setdefault(scene_key(r), r)
    counts = [10 ** (k / 4) for k in range(8, 37)]  # 1e2 .. 1e9 rays
    nrows, ncols = grid(len(curves))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.6 * nrows), squeeze=False)
    for ax, (scene, by_builder) in zip(axes.flat, curves.items()):
        for name, (b, b_lo, b_hi, per, per_lo, per_hi) in by_builder.items():
            color, _ = style(name)
            total = [(b + n * per) / 1e3 for n in counts]
            lo = [(b_lo + n * per_lo) / 1e3 for n in counts]
            hi = [(b_hi + n * per_hi) / 1e3 for n in counts]
            ax.plot(counts, total, color=color, label=name,
                    linestyle="-." if name.endswith("x16") else
                    "--" if name.startswith("embree") else "-")
            ax.fill_between(counts, lo, hi, color=color, alpha=0.15, linewidth=0)
        pick = picks.get(scene)
        # Every builder and width measured: Auto is compared with the best of them.
        three = [c for n, c in by_builder.items() if not n.startswith("embree")]
        picked = None
        if pick:
            w = pick.get("width", 2)
            picked = pick["picked"] if w <= 2 else f"{pick['picked']} w{w}"
        if picked in by_builder and three:
            b, per = by_builder[picked][0], by_builder[picked][3]
            # Up to few_rays_limit rays, the pick when told the ray count (rays_per_build).
            few = pick.get("picked_few")
            limit = pick.get("few_rays_limit", 0) if few in by_builder else 0
            fb, fper = (by_builder[few][0], by_builder[few][3]) if limit else (b, per)
            auto_total = [(fb + n * fper) if n <= limit else (b + n * per) for n in counts]
            best = [min(c[0] + n * c[3] for c in three) for n in counts]
            worst = max(a / m for a, m in zip(auto_total, best))
            ax.plot(counts, [t / 1e3 for t in auto_total], color="black", linestyle=":",
                    linewidth=2.2, label=f"auto (= {few} to {limit:.0f} rays, then "
                    f"{picked}), at most {worst:.2f}x the best builder" if limit else
                    f"auto (= {picked}), at most {worst:.2f}x the best builder")
            n = scene_rays.get(scene, 0)
            here = ((fb + n * fper) if n <= limit else (b + n * per)) / min(
                c[0] + n * c[3] for c in three)
            print(f"time_to_image: {scene}: auto picks {picked}: {here:.2f}x the best "
                  f"builder and width at the scene's {n} primary rays, at most "
                  f"{worst:.2f}x over 1e2-1e9 rays")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("rays traced per build")
        ax.set_ylabel("build + trace (s)")
        ax.set_title(scene)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="upper left", framealpha=0.7)
    for ax in list(axes.flat)[len(curves):]:
        ax.axis("off")
    fig.suptitle("Time to image: build + primary rays (lower is better)")
    save(fig, out, "time_to_image", caption)


def chart_speed_vs_memory(rows, out, caption, wanted):
    # Per scene and ray kind, each builder and width with the library's default traversal (the
    # stack kernel, in packets where Packets::Auto takes them) at the default work-group size:
    # MRays/s against the tree's bytes per triangle (left) and its SAH cost (right); Embree
    # MEDIUM's single-ray speed as a horizontal line.
    kinds = ("primary", "shadow", "diffuse")
    points = defaultdict(OrderedDict)
    embree = {}
    for r in rows:
        if wanted and r.get("scene") not in wanted or r.get("ray_kind") not in kinds:
            continue
        key = (scene_key(r), r["ray_kind"])
        default = "packet" if r.get("packets_auto") else "stack"
        if r.get("bench") == "scene" and r.get("traversal") == default and r.get("wg", 0) == 0:
            points[key].setdefault(config_name(r), (r["bytes_per_tri"], r["sah_cost"],
                                                    r["mrays_s"]))
        elif (r.get("bench") == "embree" and r.get("quality") == "medium"
              and packet_size(r) == 1 and r.get("mrays_s")):
            embree[key] = r["mrays_s"]
    if not points:
        return
    keys = list(points)
    fig, axes = plt.subplots(len(keys), 2, figsize=(9.2, 3.0 * len(keys)), squeeze=False)
    for row, key in enumerate(keys):
        for col, (index, label) in enumerate(((0, "bytes per triangle"), (1, "SAH cost"))):
            ax = axes[row][col]
            for name, p in points[key].items():
                color, marker = style(name)
                ax.plot([p[index]], [p[2]], marker, color=color, label=name)
            if key in embree:
                ax.axhline(embree[key], color="0.3", linestyle="--", label="embree medium")
            ax.set_xlabel(label)
            ax.set_ylabel(f"{key[1]} MRays/s")
            ax.set_title(f"{key[0]}, {key[1]}")
            ax.grid(True, alpha=0.3)
            if row == 0 and col == 1:
                ax.legend(fontsize=6)
    fig.suptitle("Trace speed against memory and tree quality (upper left is better)")
    save(fig, out, "speed_vs_memory", caption)


def chart_wg_sweep(rows, out, caption):
    by_kernel = defaultdict(list)
    for r in rows:
        if r.get("bench") == "wg_sweep" and "error" not in r:
            by_kernel[r["kernel"]].append(r)
    if not by_kernel:
        return
    tuned = {r["kernel"]: r for r in rows if r.get("bench") == "wg_tuned"}
    kernels = list(by_kernel)
    ncols = 5 if len(kernels) > 9 else 3
    nrows = max(1, math.ceil(len(kernels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.6 * nrows), squeeze=False)
    for ax, kernel in zip(axes.flat, kernels):
        lines = by_kernel[kernel]
        sizes = [r for r in lines if not r["default"]]
        labels = [r["wg_label"] for r in sizes]
        x = list(range(len(sizes)))
        rate = [r["mitems_s"] for r in sizes]
        items = [r["items"] for r in sizes]
        lo = [it / r["ms_max"] / 1e3 if r["ms_max"] > 0 else 0 for it, r in zip(items, sizes)]
        hi = [it / r["ms_min"] / 1e3 if r["ms_min"] > 0 else 0 for it, r in zip(items, sizes)]
        ax.errorbar(x, rate, yerr=[[max(0, a - b) for a, b in zip(rate, lo)],
                                   [max(0, b - a) for a, b in zip(rate, hi)]],
                    fmt="o-", markersize=3, capsize=2, color="tab:blue")
        default = [r for r in lines if r["default"]]
        if default:
            ax.axhline(default[0]["mitems_s"], color="tab:red", linestyle="--", linewidth=1,
                       label=f"default ({default[0]['wg_label']})")
        t = tuned.get(kernel)
        if t and t["tuned_wg"] != "default" and t["tuned_wg"] in labels:
            i = labels.index(t["tuned_wg"])
            ax.plot([x[i]], [rate[i]], "*", color="tab:green", markersize=10,
                    label=f"tuned {t['tuned_wg']} (x{t['speedup']:.2f})")
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=6, rotation=90)
        unit = "M rays/s" if lines[0]["unit"] == "rays" else "M tris/s"
        ax.set_ylabel(unit, fontsize=7)
        ax.set_title(kernel, fontsize=8)
        ax.tick_params(axis="y", labelsize=6)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(kernels):]:
        ax.axis("off")
    scene = lines[0].get("scene", "?")
    fig.suptitle(f"Throughput against work-group size per kernel ({scene}; x = local size, "
                 "null = the runtime's choice)")
    save(fig, out, "wg_sweep", caption)


def chart_accuracy(rows, out, caption):
    ours = OrderedDict()
    for r in rows:
        if r.get("bench") == "scene":
            key = f"{r['builder']}\n{r['traversal']}"
            bad, sampled = ours.get(key, (0, 0))
            ours[key] = (bad + r["mismatches"], sampled + r["sampled"])
    peer = OrderedDict()
    for r in rows:
        if r.get("bench") == "embree" and r.get("quality"):
            x16 = "x16 " if packet_size(r) == 16 else ""
            key = f"embree {r['quality']}\n{x16}vs clbvh"
            hm, tb, pd, n = peer.get(key, (0, 0, 0, 0))
            peer[key] = (hm + r["hit_miss"], tb + r["t_beyond"], pd + r["prim_differs"],
                         n + r["compared"])
    if not ours and not peer:
        return
    fig, axes = plt.subplots(1, 2 if peer else 1, figsize=(11 if peer else 6, 4), squeeze=False)
    ax = axes[0][0]
    names = list(ours)
    bad = [ours[k][0] for k in names]
    ax.bar(names, bad, color=["tab:red" if b else "tab:green" for b in bad])
    top = max(1, max(bad) if bad else 1)
    for i, k in enumerate(names):
        ax.text(i, max(bad[i], 0) + 0.02 * top, f"{ours[k][0]} of {ours[k][1]}\nsampled rays",
                ha="center", va="bottom", fontsize=7)
    ax.set_ylim(0, top * 1.3)
    ax.set_ylabel("mismatches against the brute-force oracle")
    ax.set_title("clbvh against the oracle, all scenes and ray kinds (must be 0)", fontsize=9)
    ax.tick_params(axis="x", labelsize=7)
    if peer:
        ax = axes[0][1]
        names = list(peer)
        x = range(len(names))
        width = 0.27
        parts = (("hit/miss or occluded differs", 0, "tab:red"),
                 ("t beyond 1e-4 relative", 1, "tab:orange"),
                 ("other primitive (ties included)", 2, "tab:gray"))
        top = max([1] + [peer[k][i] for k in names for _, i, _ in parts])
        for offset, (label, i, color) in enumerate(parts):
            values = [peer[k][i] for k in names]
            ax.bar([xi + (offset - 1) * width for xi in x], values, width, label=label,
                   color=color)
        for xi, k in zip(x, names):
            ax.text(xi, top * 1.05, f"of {peer[k][3]}", ha="center", fontsize=7)
        ax.set_xticks(list(x))
        ax.set_xticklabels(names, fontsize=7)
        ax.set_ylim(0, top * 1.8)
        ax.set_ylabel("rays")
        ax.set_title("Embree against clbvh on the same rays (every ray compared)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    save(fig, out, "accuracy", caption)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", help="JSON lines from clbvh bench (.gz too)")
    parser.add_argument("--out", default="out/charts", help="output folder (out/charts)")
    parser.add_argument("--scenes", default="",
                        help="comma-separated scenes for the per-scene charts (default: all)")
    parser.add_argument("--dpi", type=int, default=110, help="PNG resolution (110)")
    args = parser.parse_args()
    global DPI
    DPI = args.dpi
    rows = read(args.files)
    if not rows:
        sys.exit("no JSON lines in " + ", ".join(args.files))
    os.makedirs(args.out, exist_ok=True)
    wanted = {s for s in args.scenes.split(",") if s}
    caption = machine_caption(rows)
    chart_build_vs_sah(rows, args.out, caption, wanted)
    chart_time_to_image(rows, args.out, caption, wanted)
    chart_speed_vs_memory(rows, args.out, caption, wanted)
    chart_wg_sweep(rows, args.out, caption)
    chart_accuracy(rows, args.out, caption)


if __name__ == "__main__":
    main()
