#!/usr/bin/env python3
"""Training throughput with robots spread over Zenoh robot hosts against one iceoryx2 sim.

Runs the same lockstep training twice with `host-trainer` (release build):
  1. one sim process over iceoryx2 with H x R robots (`train`, the default carrier);
  2. the trainer listening on Zenoh (tcp/127.0.0.1) with H robot-host processes
     (`sim-serve --connect`), each owning R robots (every host simulates the whole world and sends
     its own robots' frames, docs/sim.md "Several robot hosts"),
and prints one JSON object: environment steps per second of each (from progress.csv, between the
first row at or after 10% of the steps and the last row, so process start-up and the wait for the
hosts are not counted), their ratio (zenoh / iceoryx2; goal >= 0.8), the CPU count and
/proc/loadavg before, between and after. Not a timed assertion: a figure to report.

  scripts/bench-hosts.py [--hosts 4] [--robots-per-host 4] [--steps 2000]
                         [--config configs/env2.toml] [--bin target/release/host-trainer]
                         [--set KEY=VALUE ...]
"""
import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def loadavg():
    with open("/proc/loadavg") as f:
        return f.read().split()[:3]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train_args(a, runs, name):
    return [
        a.bin, "train", "--config", a.config, "--name", name,
        "--steps", str(a.steps), "--no-eval",
        "--set", f"run.runs_dir={json.dumps(runs)}",
        "--set", f"robots.count={a.hosts * a.robots_per_host}",
        "--set", "run.plots=false",
        "--set", "run.progress_every_s=0.5",
        "--set", "run.validate_every_steps=0",
    ] + [x for kv in a.set for x in ("--set", kv)]


def rate(run_dir, steps):
    """env steps/s between the first progress row at >= 10% of the steps and the last row."""
    rows = []
    with open(os.path.join(run_dir, "progress.csv")) as f:
        head = f.readline().strip().split(",")
        wi, si = head.index("wall_s"), head.index("env_step")
        for line in f:
            c = line.strip().split(",")
            rows.append((float(c[wi]), int(c[si])))
    rows = [r for r in rows if r[1] >= steps // 10]
    if len(rows) < 2 or rows[-1][0] <= rows[0][0]:
        raise SystemExit(f"{run_dir}/progress.csv: too few rows to measure (run more --steps)")
    (w0, s0), (w1, s1) = rows[0], rows[-1]
    return (s1 - s0) / (w1 - w0), s1 - s0, w1 - w0


def summary(run_dir):
    with open(os.path.join(run_dir, "summary.json")) as f:
        return json.load(f)


def wait(p, what, limit_s):
    try:
        return p.wait(timeout=limit_s)
    except subprocess.TimeoutExpired:
        p.kill()
        raise SystemExit(f"{what} did not finish within {limit_s} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hosts", type=int, default=4)
    ap.add_argument("--robots-per-host", type=int, default=4)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--config", default="configs/env2.toml")
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/host-trainer"))
    ap.add_argument("--limit-s", type=int, default=1800, help="per run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for both runs (repeatable), as `train --set`")
    a = ap.parse_args()
    if a.hosts < 1 or a.robots_per_host < 1 or a.steps < 20:
        raise SystemExit("--hosts and --robots-per-host must be >= 1, --steps >= 20")
    if not os.access(a.bin, os.X_OK):
        raise SystemExit(f"{a.bin}: not built (cargo build --release -p host-trainer)")
    out = {"hosts": a.hosts, "robots_per_host": a.robots_per_host, "set": a.set,
           "robots": a.hosts * a.robots_per_host, "steps": a.steps, "config": a.config,
           "cpus": os.cpu_count(), "loadavg_start": loadavg()}
    with tempfile.TemporaryDirectory(prefix="bench-hosts-") as runs:
        t = time.time()
        p = subprocess.Popen(train_args(a, runs, "iceoryx2"), cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if wait(p, "the iceoryx2 run", a.limit_s) != 0:
            raise SystemExit("the iceoryx2 run failed")
        r, n, w = rate(os.path.join(runs, "iceoryx2"), a.steps)
        out["iceoryx2"] = {"env_steps_per_s": r, "measured_steps": n, "measured_s": w,
                           "run_wall_s": time.time() - t}
        out["loadavg_between"] = loadavg()

        ep = f"tcp/127.0.0.1:{free_port()}"
        names = [f"h{i}" for i in range(a.hosts)]
        t = time.time()
        trainer = subprocess.Popen(
            train_args(a, runs, "zenoh")
            + ["--transport", "zenoh", "--listen", ep, "--hosts", ",".join(names)],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        run = os.path.join(runs, "zenoh")
        while not all(os.path.isfile(os.path.join(run, f))
                      for f in ("config.toml", "run_id", "auth.key")):
            if trainer.poll() is not None:
                raise SystemExit("the Zenoh trainer ended before writing its run files")
            time.sleep(0.05)
        hosts = []
        for i, h in enumerate(names):
            lo = i * a.robots_per_host
            hosts.append(subprocess.Popen(
                [a.bin, "sim-serve", "--run", run, "--connect", ep, "--host", h,
                 "--robots", f"{lo}..{lo + a.robots_per_host}"],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        try:
            if wait(trainer, "the Zenoh run", a.limit_s) != 0:
                raise SystemExit("the Zenoh run failed")
        finally:
            for h in hosts:
                try:
                    h.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    h.kill()
        r, n, w = rate(run, a.steps)
        s = summary(run)
        out["zenoh"] = {"env_steps_per_s": r, "measured_steps": n, "measured_s": w,
                        "run_wall_s": time.time() - t,
                        "incomplete_groups": s["counters"]["incomplete_groups"],
                        "dropped_frames": s["counters"]["dropped_frames"]}
    out["loadavg_end"] = loadavg()
    out["ratio_zenoh_to_iceoryx2"] = out["zenoh"]["env_steps_per_s"] / out["iceoryx2"]["env_steps_per_s"]
    out["goal_ratio_0_8"] = out["ratio_zenoh_to_iceoryx2"] >= 0.8
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
