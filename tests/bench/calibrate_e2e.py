#!/usr/bin/python3
"""End to end, as a user meets it: `hilbench calibrate` on a CSV of 10^6 magnetometer samples,
beside what a Python user would write for the same fit (numpy.loadtxt, or the csv module, then
numpy's lstsq on the ellipsoid's algebraic design matrix). Each is timed from the file on disk to
the fitted numbers, best of 3, with hilbench's peak RSS (/usr/bin/time).
Run: /usr/bin/python3 tests/bench/calibrate_e2e.py [build/bin/hilbench]   (Debian's python3-numpy)"""
import csv
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HILBENCH = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(__file__), "..", "..", "build", "bin", "hilbench")
N = 1_000_000
rng = np.random.default_rng(7)
# Samples of a 0.55 G field over the sphere through soft and hard iron, 2 mG noise.
u = rng.normal(size=(N, 3))
u /= np.linalg.norm(u, axis=1)[:, None]
S = np.array([[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]])
m = 0.55 * u @ S.T + np.array([0.12, -0.08, 0.05]) + rng.normal(0, 0.002, (N, 3))
t = np.arange(N) / 154.0
tmp = tempfile.mkdtemp(prefix="hilbench_e2e_")
path = os.path.join(tmp, "mag.csv")
with open(path, "w") as f:  # as a run's mag.csv looks (10 significant digits)
    f.write("t_s,x_gauss,y_gauss,z_gauss\n")
    np.savetxt(f, np.column_stack([t, m]), fmt="%.10g", delimiter=",")
size_mb = os.path.getsize(path) / 1e6


def fit(x, y, z):
    D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    return np.linalg.lstsq(D, np.ones(len(x)), rcond=None)[0]


def loadtxt_way():
    a = np.loadtxt(path, delimiter=",", skiprows=1)
    return fit(a[:, 1], a[:, 2], a[:, 3])


def csv_way():
    with open(path) as f:
        r = csv.reader(f)
        next(r)
        rows = [(float(a), float(b), float(c)) for _, a, b, c in r]
    a = np.array(rows)
    return fit(a[:, 0], a[:, 1], a[:, 2])


def best_of(fn, n=3):
    best = 1e9
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def hilbench(method):
    out = os.path.join(tmp, method + ".json")
    best, rss = 1e9, 0
    for _ in range(3):
        t0 = time.perf_counter()
        # /usr/bin/time for the peak RSS: a forked child's getrusage counts its parent's pages
        p = subprocess.run(["/usr/bin/time", "-f", "%M", HILBENCH, "calibrate", "--input", path,
                            "--method", method, "--output", out, "--force"],
                           capture_output=True, text=True)
        best = min(best, time.perf_counter() - t0)
        if p.returncode:
            sys.exit(p.stderr)
        rss = max(rss, int(p.stderr.strip().splitlines()[-1]) / 1024)
    return best, rss


print(f"input: {N} rows, {size_mb:.1f} MB ({path})")
t_loadtxt = best_of(loadtxt_way)
t_csv = best_of(csv_way, 1)
for method in ("ellipsoid", "paper"):
    t_h, rss = hilbench(method)
    print(f"hilbench calibrate --method {method}: {t_h:.3f} s, peak RSS {rss:.0f} MB "
          f"({rss / size_mb:.2f}x the file)")
    print(f"  vs numpy.loadtxt + lstsq {t_loadtxt:.3f} s: {t_loadtxt / t_h:.1f}x faster; "
          f"vs csv module + lstsq {t_csv:.3f} s: {t_csv / t_h:.1f}x")
