#!/usr/bin/env python3
"""`hilbench calibrate` uses the field it is given and says so in its exit code (issue 30).
tests/data/mag_sphere.csv: a 0.5 G field with hard iron (0.3, -0.2, 0.1) G (its generator's values).
usage: calibrate_gates.py HILBENCH MAG_SPHERE_CSV WORKDIR"""
import json
import os
import subprocess
import sys

hilbench, csv, work = sys.argv[1:4]
os.makedirs(work, exist_ok=True)
problems = []


def calibrate(name, *args):
    out = os.path.join(work, name + ".json")
    p = subprocess.run([hilbench, "calibrate", "--input", csv, "--method", "ellipsoid", "--output",
                        out, "--force", *args], capture_output=True, text=True)
    j = json.load(open(out)) if os.path.exists(out) and p.returncode in (0, 1) else None
    return p, j


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        problems.append(what)


p, none = calibrate("none")
check(p.returncode == 0, "no field: exit 0")
check("radius_vs_expected" not in none["quality"], "no field: no radius gate")
check("not judged" in p.stderr, "no field: says which gates are not judged")
p, right = calibrate("right", "--field-ned", "0.3,0.4,0")  # |B| = 0.5
check(p.returncode == 0, "the field as generated (0.5): exit 0")
check(right["quality"]["radius_vs_expected"]["pass"], "the field as generated: radius gate passes")
check(right["quality"]["offset_in_range"]["pass"], "offset 0.3 within twice 0.5: passes")
p, five = calibrate("five", "--field-ned", "2.5,0,0")
check(p.returncode == 1, "a field 5x the fit's radius: exit 1")
check(five is not None and five["quality"]["radius_vs_expected"]["pass"] is False,
      "a field 5x the fit's radius: radius_vs_expected fails in the JSON")
check("radius_vs_expected failed" in p.stderr, "a field 5x the fit's radius: named on stderr")
p, small = calibrate("small", "--field-ned", "0.1,0,0")
check(p.returncode == 1 and small["quality"]["offset_in_range"]["pass"] is False,
      "offset 0.3 beyond twice |B| = 0.1: the offset gate fails, exit 1")
p, wmm = calibrate("wmm", "--lat", "40", "--lon", "116", "--alt", "50", "--date", "2026-06-01")
check(open(os.path.join(work, "wmm.json")).read() != open(os.path.join(work, "none.json")).read(),
      "a site and date change the calibration written (the fit scaled to the field)")
check("radius_vs_expected" in wmm["quality"], "a site and date: the radius gate is judged")
p, _ = calibrate("bad", "--field-ned", "1,2")
check(p.returncode == 2 and "--field-ned" in p.stderr, "a malformed --field-ned: exit 2, named")
sys.exit(1 if problems else 0)
