#!/usr/bin/python3
"""numpy's lstsq on the design matrices of hilbench's three calibration fits, 10^6 samples, built from the
same simulated bench data as tests/bench/bench_calibration.cpp (attitudes over the sphere, soft and hard
iron, 2 mG noise). Only the solve is timed (building the matrix is not), which favours numpy.
Run: /usr/bin/python3 tests/bench/numpy_lstsq.py  (Debian's python3-numpy): once on Debian's reference
BLAS and once on OpenBLAS (libopenblas0-pthread), chosen by library path, each naming the library
and OpenBLAS's kernel."""
import os
import subprocess
import sys
import time

ARCH = "/usr/lib/x86_64-linux-gnu"
BLAS = {"reference BLAS": f"{ARCH}/blas:{ARCH}/lapack", "OpenBLAS": f"{ARCH}/openblas-pthread"}
if os.environ.get("HILBENCH_BLAS") is None:
    for blas, libpath in BLAS.items():
        sys.stdout.flush()
        subprocess.run([sys.executable, __file__], check=True,
                       env=dict(os.environ, LD_LIBRARY_PATH=libpath, HILBENCH_BLAS=blas))
    sys.exit(0)

import numpy as np  # noqa: E402  (after the library path is set)

N = 1_000_000
rng = np.random.default_rng(42)
h_n = np.array([0.28, -0.07, 0.47])
S = np.array([[1.05, 0.03, -0.02], [0.03, 0.97, 0.01], [-0.02, 0.01, 1.02]])
b = np.array([0.12, -0.08, 0.05])


def rot(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R = np.empty((len(roll), 3, 3))
    R[:, 0, 0] = cy * cp; R[:, 0, 1] = cy * sp * sr - sy * cr; R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp; R[:, 1, 1] = sy * sp * sr + cy * cr; R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp;     R[:, 2, 1] = cp * sr;                R[:, 2, 2] = cp * cr
    return R


d = np.pi / 180
R = rot(rng.uniform(-180, 180, N) * d, rng.uniform(-85, 85, N) * d, rng.uniform(-180, 180, N) * d)
r = np.einsum('nji,j->ni', R, h_n)  # R^T h_n
m = r @ S.T + b + rng.normal(0, 0.002, (N, 3))
x, y, z = m.T

designs = {
    "paper (H k = 1, 9 columns)": (np.column_stack([x*x, y*y, z*z, x*y, x*z, y*z, x, y, z]), np.ones(N)),
    "ellipsoid (general quadric, 9 columns + constant)": (
        np.column_stack([x*x, y*y, z*z, 2*x*y, 2*x*z, 2*y*z, 2*x, 2*y, 2*z]), np.ones(N)),
    "truth (m = A r + b, 4 columns, 3 right-hand sides)": (np.column_stack([r, np.ones(N)]), m),
}
np.dot(np.ones((2, 2)), np.ones((2, 2)))  # loads the BLAS
with open("/proc/self/maps") as f:
    libs = sorted({line.split()[-1] for line in f if "blas" in line or "lapack" in line})
kernel = ""
if any("openblas" in x for x in libs):
    import ctypes
    lib = ctypes.CDLL(next(x for x in libs if "openblas" in x))
    lib.openblas_get_corename.restype = ctypes.c_char_p
    kernel = ", kernel " + lib.openblas_get_corename().decode()
print(f"{os.environ['HILBENCH_BLAS']}: {', '.join(os.path.basename(x) for x in libs)}{kernel}")
for name, (A, rhs) in designs.items():
    best = 1e9
    for _ in range(3):
        t0 = time.perf_counter()
        np.linalg.lstsq(A, rhs, rcond=None)
        best = min(best, time.perf_counter() - t0)
    print(f"numpy lstsq {name}: {best * 1000:.1f} ms")
