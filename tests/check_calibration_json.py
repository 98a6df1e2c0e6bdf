#!/usr/bin/python3
"""Checks a calibration JSON against issue 6's CLI contract and the generator of tests/data/mag_sphere.csv
(hard iron 0.3, -0.2, 0.1 gauss; field 0.5 G scaled by 1.05/0.95/1.02 with a 0.02 cross term)."""
import json
import sys

j = json.load(open(sys.argv[1]))
for key in ["method", "n_samples", "n_used", "offset", "matrix", "radii", "field_magnitude",
            "residual_rms_pct", "quality"]:
    assert key in j, f"missing '{key}'"
assert j["n_samples"] == 400, j["n_samples"]
for got, want in zip(j["offset"], [0.3, -0.2, 0.1]):
    assert abs(got - want) < 0.002, (j["offset"], "offset")
assert len(j["matrix"]) == 3 and all(len(r) == 3 for r in j["matrix"])
for name, gate in j["quality"].items():
    assert {"value", "limit", "pass"} <= gate.keys(), name
assert j["residual_rms_pct"] < 0.5, j["residual_rms_pct"]
print("calibration JSON: contract and values as generated")
