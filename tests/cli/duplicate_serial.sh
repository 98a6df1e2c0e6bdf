#!/bin/bash
# Units on one run that report the same serial number: two `sim bench` processes, each simulating
# the same units, named by one station file (the hardware path, devices in other processes).
#   ports: each bench's HMR2300R on a port of its own, both 2300R-00417;
#   rs485: bench a's line of four units and bench b's unit #1, which is 2300R-01101 as a's #1 is
#          (a refusal of a polled unit once dereferenced its driver, which it has none of: SIGSEGV).
# `doctor` names the pair before any run. The run is refused before anything moves, ERROR naming
# the unit; the units accepted before it are the run's only units (results.json, junit.xml, the
# database) and the refused one is in no record; nothing is written outside the run folder (the
# refused unit had no folder: its results.json once went to the working directory) and the bytes
# it sent are kept; `analyze` on the folder says there is nothing to analyse.
#   usage: duplicate_serial.sh HILBENCH WORK_DIR
set -euo pipefail
hb=$(realpath "$1") work=$2 root=$(cd "$(dirname "$0")/../.." && pwd)
rm -rf "$work" && mkdir -p "$work"
pids=()
trap 'kill "${pids[@]}" 2>/dev/null || true' EXIT
status=0
fail() { echo "$1"; status=1; }

one_case() {  # NAME SIM_CONFIG SERIAL REFUSED_RE DOCTOR_RE ACCEPTED REFUSED_CAPTURE
  local name=$1 cfg=$2 serial=$3 refused=$4 pair=$5 accepted=$6 capture=$7 d=$work/$1
  mkdir -p "$d/cwd"
  for b in a b; do
    "$hb" sim bench --sim-config "$cfg" --write-station "$d/$b.yaml" >"$d/$b.out" 2>&1 &
    pids+=($!)
  done
  for b in a b; do
    for _ in $(seq 600); do [ -s "$d/$b.yaml" ] && break; sleep 0.05; done
    [ -s "$d/$b.yaml" ] || { fail "$name: sim bench $b never wrote its station file: $(cat "$d/$b.out")"; return; }
  done
  # Bench a's table, receiver and units, then bench b's first unit.
  local extra
  extra=$(grep -m1 '^  - {' "$d/b.yaml")
  awk -v extra="$extra" '/^gnss:/ { print extra } { print }' "$d/a.yaml" >"$d/two.yaml"
  set +e
  "$hb" doctor --station-config "$d/two.yaml" --db "$d/doctor.db" >"$d/doctor.out" 2>&1
  local drc=$?
  (cd "$d/cwd" && "$hb" run "$root/fixtures/profiles/short.yaml" --station-config "$d/two.yaml" \
    --yes --out "$d/run" --db "$d/runs.db") >"$d/out" 2>&1
  local rc=$?
  "$hb" analyze "$d/run" >"$d/analyze.out" 2>&1
  local arc=$?
  set -e
  [ "$drc" = 1 ] && grep -qE "^FAIL  magnetometers $pair: both report serial number $serial: two units cannot be told apart" "$d/doctor.out" ||
    fail "$name: doctor (exit $drc) does not name the pair: $(cat "$d/doctor.out")"
  [ "$rc" = 2 ] || fail "$name: run exit $rc, not 2 (ERROR): $(tail -n 20 "$d/out")"
  grep -qE "verdict: ERROR - $refused reports serial number $serial, as another unit on this run does: two units cannot be told apart" "$d/out" ||
    fail "$name: no ERROR naming the unit: $(cat "$d/out")"
  [ -z "$(ls -A "$d/cwd")" ] || fail "$name: written outside the run folder: $(ls -A "$d/cwd")"
  python3 - "$d/run" "$accepted" <<'PY' || fail "$name: records"
import json, sqlite3, sys, xml.etree.ElementTree as ET
run, accepted = sys.argv[1], sys.argv[2].split(",")
res = json.load(open(f"{run}/results.json"))
assert [u["serial"] for u in res["units"]] == accepted, res["units"]
assert res["verdict"] == "ERROR", res["verdict"]
suites = [{p.get("name"): p.get("value") for p in s.iter("property")}
          for s in ET.parse(f"{run}/junit.xml").getroot().iter("testsuite")]
assert [s["unit"] for s in suites] == accepted, suites
rows = [r[0] for r in sqlite3.connect(run + "/../runs.db").execute("select serial from units")]
assert sorted(rows) == sorted(accepted), rows
PY
  [ -s "$d/run/raw/$capture" ] || fail "$name: the refused unit's bytes are not kept ($capture)"
  [ "$arc" = 2 ] && grep -qE "the run ended ERROR before it logged anything \(.*two units cannot be told apart\): there is nothing to analyse" "$d/analyze.out" ||
    fail "$name: analyze (exit $arc): $(cat "$d/analyze.out")"
}

one_case ports "$root/fixtures/sim/default.yaml" 2300R-00417 "HMR2300R on /dev/pts/[0-9]+" \
  "/dev/pts/[0-9]+ and /dev/pts/[0-9]+" 2300R-00417 magnetometer-2.bin
one_case rs485 "$root/fixtures/sim/rs485_bus.yaml" 2300R-01101 \
  "HMR2300R #1 on RS-485 line /dev/pts/[0-9]+" "/dev/pts/[0-9]+ #1 and /dev/pts/[0-9]+ #1" \
  2300R-01101,2300R-01102,2300R-01103,2300R-01104 magnetometer-5.bin
[ "$status" = 0 ] && echo "units with one serial: doctor names them, the run refuses them, the accepted units alone recorded, nothing outside the run folder"
exit $status
