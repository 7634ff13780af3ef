#!/usr/bin/env python3
"""The tables of analysis/sweeps/policies/README.md. First, from each scene's summary.json:
per scene, policy and lens (and speed), the paired active − baseline difference of the APE
with its 95 % bootstrap interval (bold when it excludes 0), and the measures that say why
(the time the VO was lost, tracks a frame, the view's coverage and position information,
the share of occlusion tracks), as `gaze sweep` computed them. Second, from results.csv:
each policy's active APE against the report's springs' on the same seed (the baseline is
the same camera whatever the policy), the mean paired difference with a 95 % percentile
bootstrap interval (10000 resamples, seed 0). Standard library only.

Usage: scripts/policies-table.py [analysis/sweeps/policies]
"""

import csv
import json
import random
import sys
from pathlib import Path

LENSES = {"vi-sensor-rail.toml": "98° ideal", "euroc-rail.toml": "EuRoC"}
SHOWN = [
    ("ape_rmse", "APE RMSE, m", 4),
    ("lost_time", "VO lost, s", 1),
    ("tracked_mean", "tracks", 1),
    ("coverage_mean", "coverage", 2),
    ("position_information_mean", "position info", 2),
    ("occlusion_tracks", "occlusion %", 1),
]


def cell_rows(scene, summary):
    for cell in summary["cells"]:
        p = cell["parameters"]
        comparison = cell.get("comparison")
        if not comparison:
            continue
        metrics = {m["metric"]: m for m in comparison["metrics"]}
        lens = LENSES.get(Path(p.get("rig.profile", "")).name, p.get("rig.profile", ""))
        yield scene, p.get("controller.policy", ""), lens, p.get("rail.cruise_speed_m_s"), metrics


def fmt(metric, digits):
    if metric is None or metric.get("difference") is None:
        return "–"
    b, a = metric["baseline"]["mean"], metric["active"]["mean"]
    lo, hi = metric["ci95"]
    text = f"{b:.{digits}f} → {a:.{digits}f}"
    if metric["metric"] == "ape_rmse":
        sign = "**" if lo > 0 or hi < 0 else ""
        text += f" ({sign}{metric['difference']:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]{sign})"
    return text


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "analysis/sweeps/policies")
    header = ["scene", "policy", "lens", "speed m/s"] + [title for _, title, _ in SHOWN]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for scene in ["rail", "receding", "sparse"]:
        path = root / scene / "summary.json"
        if not path.exists():
            continue
        summary = json.loads(path.read_text())
        rows = sorted(cell_rows(scene, summary), key=lambda r: (r[2], r[1], r[3] or 0))
        for scene_name, policy, lens, speed, metrics in rows:
            values = [fmt(metrics.get(name), digits) for name, _, digits in SHOWN]
            print("| " + " | ".join([scene_name, policy, lens, str(speed)] + values) + " |")
    against_report(root)


def against_report(root):
    print()
    print("| scene | lens | speed m/s | policy | active APE − report's, m (95 % CI) | n |")
    print("|---|---|---|---|---|---|")
    for scene in ["rail", "receding", "sparse"]:
        path = root / scene / "results.csv"
        if not path.exists():
            continue
        ape = {}
        for row in csv.DictReader(path.open()):
            if row["status"] != "ok" or row["gaze"] not in ("on", "active"):
                continue
            lens = LENSES.get(Path(row["rig.profile"]).name, row["rig.profile"])
            key = (lens, row["rail.cruise_speed_m_s"], row["controller.policy"])
            ape.setdefault(key, {})[row["seed"]] = float(row["ape_rmse"])
        for (lens, speed, policy), by_seed in sorted(ape.items()):
            report = ape.get((lens, speed, "report"), {})
            if policy == "report" or not report:
                continue
            d = [by_seed[s] - report[s] for s in by_seed if s in report]
            rng = random.Random(0)
            means = sorted(
                sum(rng.choice(d) for _ in d) / len(d) for _ in range(10000)
            )
            lo, hi = means[249], means[9749]
            mean = sum(d) / len(d)
            bold = "**" if lo > 0 or hi < 0 else ""
            print(
                f"| {scene} | {lens} | {speed} | {policy} | "
                f"{bold}{mean:+.4f} [{lo:+.4f}, {hi:+.4f}]{bold} | {len(d)} |"
            )


if __name__ == "__main__":
    main()
