#!/usr/bin/env python3
"""`hilbench filter` on a log stamped by a host on receipt (issue 30, point 8): the bursts are
found, the filter runs on the sensor's grid (column t_grid_s), the command says so, and it beats
raw; --timing stamped keeps the stamps and warns. The log: a 0.3 Hz sine sampled at 75 Hz, read
by a host that wakes every 30..80 ms and stamps what waits 3.3 ms apart.
usage: filter_timing.py HILBENCH WORKDIR"""
import csv
import math
import os
import random
import subprocess
import sys

hilbench, work = sys.argv[1:3]
os.makedirs(work, exist_ok=True)
rng = random.Random(7)
n, rate = 6000, 75.0
truth = [0.3 * math.sin(2 * math.pi * 0.3 * i / rate) + 0.1 * math.sin(2 * math.pi * 0.05 * i / rate)
         for i in range(n)]
z = [v + rng.gauss(0, 0.01) for v in truth]
stamps, wake, i = [], 0.05, 0
while i < n:
    at = wake
    while i < n and i / rate + 1e-3 <= wake:
        stamps.append(max(at, stamps[-1] + 1e-4 if stamps else 0.0))
        at = stamps[-1] + 3.3e-3
        i += 1
    wake = max(at, wake) + rng.uniform(0.03, 0.08)
log = os.path.join(work, "receipt.csv")
with open(log, "w") as f:
    f.write("t_s,x_gauss\n")
    for t, v in zip(stamps, z):
        f.write(f"{t:.6f},{v:.6f}\n")
problems = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        problems.append(what)


def mae(xs):
    return sum(abs(a - b) for a, b in zip(xs, truth)) / n


def filt(name, *args):
    out = os.path.join(work, name + ".csv")
    p = subprocess.run([hilbench, "filter", "--input", log, "--column", "x_gauss", "--output", out,
                        "--force", *args], capture_output=True, text=True)
    rows = list(csv.DictReader(open(out))) if p.returncode == 0 else []
    return p, rows


p, rows = filt("auto")
check(p.returncode == 0, "auto: exit 0 (" + p.stderr.strip().replace("\n", " | ") + ")")
check("look like receipt times" in p.stderr and "on the sensor's grid: 75" in p.stderr,
      "auto: says the stamps are receipt times and the grid's rate")
check(rows and "t_grid_s" in rows[0], "auto: the grid is a column of the output")
restarts = int(p.stderr.split(" restarts")[0].rsplit(" ", 1)[1]) if " restarts" in p.stderr else -1
check(0 <= restarts <= 1, f"auto: no restart storm ({restarts})")
raw, grid = mae(z), mae([float(r["filtered"]) for r in rows]) if rows else 1.0
check(raw / grid > 1.5, f"auto: better than raw ({raw / grid:.2f}x)")
p, rows = filt("stamped", "--timing", "stamped")
check(p.returncode == 0 and "warning" in p.stderr and "--timing stamped" in p.stderr,
      "stamped: filtered as stamped, with a warning")
check(rows and "t_grid_s" not in rows[0], "stamped: no grid column")
restarts = int(p.stderr.split(" restarts")[0].rsplit(" ", 1)[1]) if " restarts" in p.stderr else -1
check(restarts > 50, f"stamped: the storm it avoids ({restarts} restarts)")
p, _ = filt("given", "--rate-hz", "80")
check("not 1/80 Hz" in p.stderr, "a rate the stamps contradict is said to be one")
if problems:
    print("FAILED:", "; ".join(problems))
    sys.exit(1)
print("PASS")
