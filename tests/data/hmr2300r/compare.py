#!/usr/bin/env python3
"""compare.py DECODED.csv EXPECTED.csv: the samples `hilbench decode` wrote are the golden ones
(counts exactly, gauss to 1e-6)."""
import csv
import sys

got = list(csv.DictReader(open(sys.argv[1])))
want = list(csv.DictReader(open(sys.argv[2])))
if len(got) != len(want):
    sys.exit("%d samples decoded, %d expected" % (len(got), len(want)))
for i, (g, w) in enumerate(zip(got, want)):
    for k in ("x_counts", "y_counts", "z_counts"):
        if int(g[k]) != int(w[k]):
            sys.exit("sample %d: %s %s, expected %s" % (i, k, g[k], w[k]))
    for k in ("x_gauss", "y_gauss", "z_gauss"):
        if abs(float(g[k]) - float(w[k])) > 1e-6:
            sys.exit("sample %d: %s %s, expected %s" % (i, k, g[k], w[k]))
print("%d samples as expected" % len(got))
