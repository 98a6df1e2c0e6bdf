#!/usr/bin/python3
"""Two builds of hilbench, the same seeds: are the run folders the same, byte for byte?

A check for a change that must not change what a run gives (a refactoring): each case below is run
by both programs in simulated mode with the same seed, and every file of the two run folders is
compared. What differs between two runs of one program is masked first, and only that: wall-clock
times, the run's UUID, the free TCP port and pseudo-terminals of the simulated devices, the code
version, the run folder's own path, and the manifest's hashes of the files (compared themselves). Everything else (samples, raw bytes, CSVs,
calibration, results, plots) must be equal.

  tests/refactor/same_runs.py OLD_HILBENCH NEW_HILBENCH [WORK_DIR]

Run it under xvfb-run for the plots. CAN runs need a kernel with vcan (tests/canvm): not here.
"""
import hashlib
import json
import pathlib
import re
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIX = ROOT / "fixtures"
CASES = {
    "acceptance": ["run", str(FIX / "profiles/acceptance.yaml"), "--sim", "--seed", "11",
                   "--sim-config", str(FIX / "sim/default.yaml")],
    "four_units": ["run", str(FIX / "profiles/short.yaml"), "--sim", "--seed", "12",
                   "--sim-config", str(FIX / "sim/four_units.yaml")],
    "rs485": ["run", str(FIX / "profiles/short.yaml"), "--sim", "--seed", "13",
              "--sim-config", str(FIX / "sim/rs485_bus.yaml")],
    "spin_moving": ["run", str(FIX / "profiles/spin.yaml"), "--sim", "--seed", "14",
                    "--sim-config", str(FIX / "sim/moving_receiver.yaml")],
}
MASKS = [
    (rb"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z", b"<utc>"),
    (rb"127\.0\.0\.1:\d+", b"127.0.0.1:<port>"),
    (rb"/dev/pts/\d+", b"/dev/pts/<n>"),
    (rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", b"<uuid>"),
    (rb'"(wall_seconds|wall_seconds_live)": [0-9.e+-]+', rb'"\1": 0'),
    (rb"in [0-9.]+ s wall \([0-9.]+x real time\)", b"in <wall>"),
]
def masked(data: bytes) -> bytes:
    for pat, rep in MASKS:
        data = re.sub(pat, rep, data)
    return data


def run(hilbench, case, out):
    shutil.rmtree(out, ignore_errors=True)
    cmd = [hilbench] + CASES[case] + ["--quiet", "--out", str(out), "--db", ""]
    p = subprocess.run(cmd, capture_output=True, text=True)
    return p.returncode, p.stdout + p.stderr


def version(run: pathlib.Path) -> bytes:
    """The code version the run names itself with (git describe of its program)."""
    return json.loads((run / "manifest.json").read_bytes())["code_version"].encode()


def compare(a: pathlib.Path, b: pathlib.Path):
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    problems = []
    if fa != fb:
        problems.append(f"files: only old {sorted(set(fa) - set(fb))}, only new {sorted(set(fb) - set(fa))}")
    for rel in sorted(set(fa) & set(fb)):
        x, y = (a / rel).read_bytes(), (b / rel).read_bytes()
        if x == y:
            continue
        if rel.suffix in (".json", ".log", ".xml", ".html", ".csv", ".js"):
            x = masked(x.replace(bytes(a), b"<out>").replace(version(a), b"<version>"))
            y = masked(y.replace(bytes(b), b"<out>").replace(version(b), b"<version>"))
            if rel.name == "manifest.json":
                jx, jy = json.loads(x), json.loads(y)
                for j in (jx, jy):  # hashes of files compared here themselves (versions and all)
                    j.pop("record_sha256", None)
                x, y = json.dumps(jx, sort_keys=True).encode(), json.dumps(jy, sort_keys=True).encode()
            if x == y:
                continue
        problems.append(f"{rel} differs ({len(x)} and {len(y)} bytes)")
    return problems, len(fa)


def main():
    old, new = sys.argv[1], sys.argv[2]
    work = pathlib.Path(sys.argv[3] if len(sys.argv) > 3 else "/tmp/hilbench-same-runs")
    work.mkdir(parents=True, exist_ok=True)
    bad = 0
    for case in CASES:
        ra, oa = run(old, case, work / f"{case}.old")
        rb, ob = run(new, case, work / f"{case}.new")
        problems, n = compare(work / f"{case}.old", work / f"{case}.new")
        if ra != rb:
            problems.insert(0, f"exit {ra} and {rb}")
        digest = hashlib.sha256(b"".join(sorted(
            masked((work / f"{case}.new" / "results.json").read_bytes()).splitlines()))).hexdigest()[:12]
        print(f"{case}: exit {rb}, {n} files, " + ("the same" if not problems else "DIFFERENT")
              + f" (results.json {digest})")
        for p in problems:
            print("  " + p)
        bad += bool(problems)
    sys.exit(1 if bad else 0)


main()
