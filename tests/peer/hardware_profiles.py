#!/usr/bin/env python3
"""Every shipped profile on the hardware path (issue 30): the simulated devices as separate
processes (`hilbench sim bench`, the host's clock), the runs through its station file one after
another on the same bench, as a shift runs units, each expected to PASS; then a bench whose
magnetometer line garbles one frame in 200, where a run must FAIL on mag_samples_lost (the
measurement a hardware run makes from the sample grid).

usage: hardware_profiles.py HILBENCH PROFILES_DIR DROPPING_SIM_CONFIG WORKDIR [PART]
PART: all (the default: every profile, then the dropping bench), `shift` (every shipped profile but
calibration.yaml, one after another on one bench), `calibration` (calibration.yaml alone) or
`dropping` (the dropping bench alone). ctest runs the last three as three tests, which the suite runs
beside each other and beside the rest (each part waits on the host's clock, not on the CPU).
"""
import glob
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import simbench

hilbench, profiles_dir, dropping, work = sys.argv[1:5]
part = sys.argv[5] if len(sys.argv) > 5 else "all"
if part not in ("all", "shift", "calibration", "dropping"):
    sys.exit("usage: part is all, shift, calibration or dropping, not '%s'" % part)
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
problems = []


def bench(name, *args):
    station = os.path.join(work, name + ".station.yaml")
    return simbench.start(hilbench, station, *args), station


stop = simbench.stop


def run(profile, station, name):
    out = os.path.join(work, name)
    t0 = time.monotonic()
    r = subprocess.run([hilbench, "run", profile, "--station-config", station, "--yes", "--out", out,
                        "--db", "", "--quiet"], capture_output=True, text=True, timeout=1800)
    res = json.load(open(os.path.join(out, "results.json"))) if os.path.exists(
        os.path.join(out, "results.json")) else {}
    print("%-12s exit %d in %5.1f s: %s" % (name, r.returncode, time.monotonic() - t0,
                                            (r.stdout.splitlines() or ["?"])[0]))
    return r, res


profiles = sorted(glob.glob(os.path.join(profiles_dir, "*.yaml")))
calibration = os.path.join(profiles_dir, "calibration.yaml")
if part == "shift":
    profiles = [x for x in profiles if x != calibration]
elif part == "calibration":
    profiles = [calibration]
elif part == "dropping":
    profiles = []
if profiles:
    p, station = bench("bench")
    try:
        for prof in profiles:
            name = os.path.splitext(os.path.basename(prof))[0]
            r, res = run(prof, station, name)
            if r.returncode != 0 or res.get("verdict") != "PASS":
                problems.append("%s on the hardware path: exit %d, %s" % (name, r.returncode,
                                                                          r.stdout + r.stderr))
    finally:
        stop(p)

if part in ("all", "dropping"):
    p, station = bench("dropping", "--sim-config", dropping)
    try:
        r, res = run(os.path.join(profiles_dir, "short.yaml"), station, "dropping")
        lost = [m for m in res.get("measurements", []) if m["name"] == "mag_samples_lost"]
        if r.returncode != 1 or not lost or lost[0]["outcome"] != "FAIL" or lost[0]["value"] < 5:
            problems.append("a line garbling one frame in 200 did not fail mag_samples_lost: "
                            "exit %d, %s" % (r.returncode, lost))
        else:
            print("dropping: mag_samples_lost = %d samples, FAIL as it should" % lost[0]["value"])
    finally:
        stop(p)

for x in problems:
    print("FAIL: " + x)
sys.exit(1 if problems else 0)
