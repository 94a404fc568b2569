#!/usr/bin/env python3
"""Tables of the zero-shot tests written by scripts/transfer-tests.sh.

Usage: scripts/transfer-report.py DIR  (prints markdown: per robot count, each map's median team
success / collisions per 5,000 robot-steps for the policy, its advisor alone and chance, the
policy's collisions by source, the share of the policy's robot steps driven by advice when stuck
(`agent.advice.stuck_steps`; "-" in files written before eval reported it), and the medians over the
public ROS maps)."""
import json
import statistics
import sys
from pathlib import Path

MAPS = ["env1", "env2", "corridor_swap", "crossing",
        "turtlebot3_world", "small_house", "small_warehouse", "depot"]
ROS = MAPS[4:]


def load(d, m, n, driver):
    f = Path(d) / f"{m}-{n}-{driver}.json"
    return json.loads(f.read_text()) if f.exists() else None


def cell(r):
    if r is None:
        return "not run"
    s = r.get("median_team_success")
    steps = r["agents"] * r["runs"] * r["steps_per_run"]
    rate = 5000.0 * r["collisions"] / steps
    return ("no data" if s is None else f"{100 * s:.1f}%") + f" / {rate:.2f}"


def stuck_share(r):
    v = (r or {}).get("stuck_advice_step_share")
    return "-" if v is None else f"{100 * v:.1f}%"


def main(d):
    for n in (2, 8):
        print(f"## {n} robots\n")
        print("| map | policy | advisor alone | chance | policy collisions by source "
              "| policy steps on advice when stuck |")
        print("|---|---|---|---|---|---|")
        med = {"policy": [], "advice": []}
        for m in MAPS:
            rs = {k: load(d, m, n, k) for k in ("policy", "advice", "random")}
            src = (rs["policy"] or {}).get("collision_sources") or {}
            by = ", ".join(f"{k} {v}" for k, v in sorted(src.items())) or "-"
            print(f"| {m} | {cell(rs['policy'])} | {cell(rs['advice'])} | {cell(rs['random'])} | {by} "
                  f"| {stuck_share(rs['policy'])} |")
            if m in ROS:
                for k in med:
                    s = (rs[k] or {}).get("median_team_success")
                    if s is not None:
                        med[k].append(s)
        def median(v):
            return f"{100 * statistics.median(v):.1f}%" if v else "no data"
        print(f"\nMedian over the four ROS maps: policy {median(med['policy'])}, "
              f"advisor alone {median(med['advice'])}.\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: scripts/transfer-report.py DIR")
    main(sys.argv[1])
