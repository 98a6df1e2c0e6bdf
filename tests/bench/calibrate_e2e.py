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

HILBENCH = os.path.join(os.path.dirname(__file__), "..", "..", "build", "bin", "hilbench")
if len(sys.argv) > 1 and sys.argv[1] != "--numpy-only":
    HILBENCH = sys.argv[1]
# numpy under each BLAS Debian offers, by library path (the alternatives pick one for the system).
ARCH = "/usr/lib/x86_64-linux-gnu"
BLAS = {"reference BLAS": f"{ARCH}/blas:{ARCH}/lapack", "OpenBLAS": f"{ARCH}/openblas-pthread"}
N = 1_000_000
rng = np.random.default_rng(7)
# Samples of a 0.55 G field over the sphere through soft and hard iron, 2 mG noise.
u = rng.normal(size=(N, 3))
u /= np.linalg.norm(u, axis=1)[:, None]
S = np.array([[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]])
m = 0.55 * u @ S.T + np.array([0.12, -0.08, 0.05]) + rng.normal(0, 0.002, (N, 3))
t = np.arange(N) / 154.0
if len(sys.argv) > 2 and sys.argv[1] == "--numpy-only":
    path = sys.argv[2]
else:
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


def blas_loaded():
    """The BLAS numpy runs on, from this process's mappings, and OpenBLAS's kernel."""
    with open("/proc/self/maps") as f:
        libs = {line.split()[-1] for line in f if "blas" in line}
    name = ", ".join(sorted(os.path.basename(x) for x in libs)) or "?"
    if any("openblas" in x for x in libs):
        import ctypes
        lib = ctypes.CDLL(next(x for x in libs if "openblas" in x))
        lib.openblas_get_corename.restype = ctypes.c_char_p
        name += " (kernel " + lib.openblas_get_corename().decode() + ")"
    return name


if len(sys.argv) > 2 and sys.argv[1] == "--numpy-only":
    np.dot(np.ones((2, 2)), np.ones((2, 2)))  # loads the BLAS
    print(f"{best_of(loadtxt_way)} {best_of(csv_way, 1)} {blas_loaded()}")
    sys.exit(0)

print(f"input: {N} rows, {size_mb:.1f} MB ({path})")
anchors = []
for blas, libpath in BLAS.items():
    env = dict(os.environ, LD_LIBRARY_PATH=libpath)
    out = subprocess.run([sys.executable, __file__, "--numpy-only", path], env=env,
                         capture_output=True, text=True, check=True).stdout.split(maxsplit=2)
    anchors.append((blas, float(out[0]), float(out[1]), out[2].strip()))
    print(f"numpy.loadtxt + lstsq on {blas} [{out[2].strip()}]: {float(out[0]):.3f} s; "
          f"csv module + lstsq {float(out[1]):.3f} s")
for method in ("ellipsoid", "paper"):
    t_h, rss = hilbench(method)
    print(f"hilbench calibrate --method {method}: {t_h:.3f} s, peak RSS {rss:.0f} MB "
          f"({rss / size_mb:.2f}x the file)")
    for blas, t_loadtxt, t_csv, _ in anchors:
        print(f"  vs numpy.loadtxt + lstsq ({blas}) {t_loadtxt / t_h:.1f}x faster, "
              f"vs csv module + lstsq {t_csv / t_h:.1f}x")
