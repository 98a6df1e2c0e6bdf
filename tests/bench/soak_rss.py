#!/usr/bin/env python3
"""Memory and disk of a long simulated run (issue 17, item 4): `hilbench run --sim` of a profile
lasting HOURS simulated hours (sphere coverage, then roll sines and pitch moves over and over, the
HMR2300R at 154 Hz), its resident memory sampled from /proc every 0.2 s (the RSS curve), the peak
from the kernel (wait4's ru_maxrss), and the run folder's sizes. The anchors beside them: the raw
captures' bytes (what the devices sent; the derived files are given as a multiple of it) and the
rows the run made.

    tests/bench/soak_rss.py [--hours 1] [--hilbench build/bin/hilbench] [--keep DIR] [--compress]

Bytes per sample are printed beside the sizes (the magnetometer's raw frame against a mag.csv row);
--compress runs `hilbench run --compress` (the per-sample CSVs as .csv.gz) and gives those files.

No display: the report's plots are left out (they are measured by `hilbench analyze`, README).
"""
import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

BLOCK_S = 36.8  # one repeat block of the profile below, nominal


def profile(hours):
    count = max(1, round(hours * 3600 / BLOCK_S))
    return f"""# {hours} simulated hours (tests/bench/soak_rss.py)
name: soak
description: long-run memory benchmark
sensors:
  hmr2300r: {{format: binary, rate_hz: 154}}
  bn250: {{rate_hz: 1}}
defaults: {{rate_dps: 150, accel_dps2: 300}}
steps:
  - sphere_coverage: {{points: 24, hold_s: 0.4}}
  - repeat:
      count: {count}
      steps:
        - sine: {{axis: roll, amplitude_deg: 60, frequency_hz: 0.5, duration_s: 30}}
        - move: {{pitch_deg: 30}}
        - hold: {{duration_s: 4}}
        - move: {{pitch_deg: 0}}
limits:
  - {{name: mag_samples_lost, unit: "samples", high: 0}}
"""


def rss_mb(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def sizes(run_dir):
    raw, derived = 0, {}
    for root, _, files in os.walk(run_dir):
        for name in files:
            path = os.path.join(root, name)
            if name.endswith(".bin"):
                raw += os.path.getsize(path)
            elif name.endswith((".csv", ".csv.gz")) and os.path.basename(root) != "raw":
                derived[os.path.relpath(path, run_dir)] = os.path.getsize(path)
    return raw, derived


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--hilbench", default=os.path.join(os.path.dirname(__file__), "../../build/bin/hilbench"))
    ap.add_argument("--keep", help="make the run folder here and keep it")
    ap.add_argument("--compress", action="store_true",
                    help="hilbench run --compress: the per-sample CSVs as .csv.gz")
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="hilbench-soak-")
    try:
        prof = os.path.join(work, "soak.yaml")
        with open(prof, "w") as f:
            f.write(profile(a.hours))
        out = a.keep or os.path.join(work, "run")
        env = dict(os.environ, XDG_DATA_HOME=os.path.join(work, "data"))
        env.pop("DISPLAY", None)
        t0 = time.monotonic()
        cmd = [a.hilbench, "run", "--sim", prof, "--out", out, "--db", "", "--quiet"]
        p = subprocess.Popen(cmd + (["--compress"] if a.compress else []),
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        curve = []
        while p.poll() is None:
            r = rss_mb(p.pid)
            if r is not None:
                curve.append((time.monotonic() - t0, r))
            time.sleep(0.2)
        # The kernel's peak for the reaped child (our only one): ru_maxrss of RUSAGE_CHILDREN.
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        wall_s = time.monotonic() - t0
        log = p.stdout.read()
        if p.returncode != 0:
            print(log)
            sys.exit(f"hilbench run failed (exit {p.returncode})")
        raw, derived = sizes(out)
        simulated = [l for l in log.splitlines() if l.startswith("simulated")]
        print(f"soak of {a.hours:g} simulated h: {simulated[0] if simulated else ''}; {wall_s:.1f} s wall")
        print("RSS curve (wall s: MB), every 2 s:")
        step = max(1, int(2 / 0.2))
        print("  " + "  ".join(f"{t:.0f}:{r:.0f}" for t, r in curve[::step]))
        print(f"peak RSS {peak_mb:.0f} MB (ru_maxrss; sampled max {max(r for _, r in curve):.0f} MB)")
        total = sum(derived.values())
        print(f"raw captures (anchor) {raw / 1e6:.1f} MB; derived CSVs "
              f"{'(compressed) ' if a.compress else ''}{total / 1e6:.1f} MB = {total / raw:.2f}x raw")
        samples = 0
        try:
            with open(os.path.join(out, "results.json")) as f:
                for m in json.load(f).get("measurements", []):
                    if m.get("name") == "mag_samples":
                        samples = int(m["value"])
        except (OSError, ValueError):
            pass
        mag_raw = sum(os.path.getsize(os.path.join(out, "raw", n)) for n in os.listdir(
            os.path.join(out, "raw")) if n.endswith(".bin") and not n.startswith("bn250"))
        mag = "mag.csv.gz" if a.compress else "mag.csv"
        if samples:
            print(f"{samples} samples: the magnetometer's raw capture {mag_raw / samples:.1f} B a "
                  f"sample, a {mag} row {derived.get(mag, 0) / samples:.1f} B")
        for name, b in sorted(derived.items(), key=lambda kv: -kv[1]):
            print(f"  {name:<16} {b / 1e6:8.2f} MB  {b / raw:5.2f}x")
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
