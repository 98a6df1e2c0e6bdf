#!/bin/bash
# Two units on one run that report the same serial number (two benches' simulated HMR2300Rs, each
# 2300R-00417, named by one station file: the hardware path, devices in other processes). The run
# is refused before anything moves, ERROR naming the pair; the unit accepted first is the run's
# only unit (results.json, junit.xml, the database) and the refused one is in no record; nothing is
# written outside the run folder (the refused unit had no folder: its results.json once went to
# the working directory) and the bytes it sent are kept; `analyze` on the folder says there is
# nothing to analyse; and `doctor` names the pair before any run.   usage: duplicate_serial.sh HILBENCH WORK
set -euo pipefail
hb=$(realpath "$1") work=$2 root=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work" && mkdir -p "$work/cwd"
pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true' EXIT
for b in a b; do
  "$hb" sim bench --write-station "$work/$b.yaml" >"$work/$b.out" 2>&1 &
  pids+=($!)
done
for b in a b; do
  for _ in $(seq 600); do [ -s "$work/$b.yaml" ] && break; sleep 0.05; done
  [ -s "$work/$b.yaml" ] || { echo "sim bench $b never wrote its station file"; cat "$work/$b.out"; exit 1; }
done
# Bench a's table and receiver, both benches' magnetometers.
second=$(sed -n 's/^  - {port: \(.*\)}$/\1/p' "$work/b.yaml")
sed "s|^magnetometers:\$|magnetometers:\n  - {port: $second}|" "$work/a.yaml" >"$work/two.yaml"
[ "$(grep -c '{port: /dev/' "$work/two.yaml")" = 3 ] || { echo "station file:"; cat "$work/two.yaml"; exit 1; }
status=0
fail() { echo "$1"; status=1; }
# doctor finds it before a run is tried.
set +e
"$hb" doctor --station-config "$work/two.yaml" --db "$work/doctor.db" >"$work/doctor.out" 2>&1
drc=$?
set -e
[ "$drc" = 1 ] && grep -q "^FAIL  magnetometers /dev/pts/[0-9]* and /dev/pts/[0-9]*: both report serial number 2300R-00417: two units cannot be told apart" "$work/doctor.out" ||
  fail "doctor (exit $drc) does not name the pair: $(cat "$work/doctor.out")"
set +e
(cd "$work/cwd" && "$hb" run "$root/fixtures/profiles/short.yaml" \
  --station-config "$work/two.yaml" --yes --out "$work/run" --db "$work/runs.db") >"$work/out" 2>&1
rc=$?
set -e
[ "$rc" = 2 ] || fail "exit $rc, not 2 (ERROR)"
grep -q 'verdict: ERROR - HMR2300R on .* reports serial number 2300R-00417, as another unit on this run does: two units cannot be told apart' "$work/out" ||
  fail "no ERROR naming the pair"
[ -z "$(ls -A "$work/cwd")" ] || fail "written outside the run folder: $(ls -A "$work/cwd")"
python3 - "$work/run" <<'PY' || status=1
import json, sys, xml.etree.ElementTree as ET
run = sys.argv[1]
res = json.load(open(f"{run}/results.json"))
units = [(u["serial"], u["verdict"]) for u in res["units"]]
assert units == [("2300R-00417", "ERROR")], units
assert res["verdict"] == "ERROR", res["verdict"]
suites = [{p.get("name"): p.get("value") for p in s.iter("property")}
          for s in ET.parse(f"{run}/junit.xml").getroot().iter("testsuite")]
assert [s["unit"] for s in suites] == ["2300R-00417"], suites
assert suites[0]["verdict"] == "ERROR", suites[0]
PY
rows=$(python3 -c "import sqlite3,sys; print(sqlite3.connect(sys.argv[1]).execute('select group_concat(serial) from units').fetchone()[0])" "$work/runs.db" 2>&1) || true
[ "$rows" = "2300R-00417" ] || fail "units in the database: $rows (expected 2300R-00417 alone)"
[ -s "$work/run/raw/magnetometer-2.bin" ] || fail "the refused unit's bytes are not kept"
# Re-analysis of a run that never logged says so, rather than naming a missing capture file.
set +e
"$hb" analyze "$work/run" >"$work/analyze.out" 2>&1
arc=$?
set -e
[ "$arc" = 2 ] && grep -q "the run ended ERROR before it logged anything (HMR2300R on .* two units cannot be told apart): there is nothing to analyse" "$work/analyze.out" ||
  fail "analyze (exit $arc): $(cat "$work/analyze.out")"
[ "$status" = 0 ] && echo "two units with one serial: refused, one unit recorded, nothing outside the run folder"
exit $status
