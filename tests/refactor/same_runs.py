#!/usr/bin/python3
"""Two builds of hilbench, the same seeds: are the run folders the same, byte for byte?

A check for a change that must not change what a run gives (a refactoring): each case below is run
by both programs in simulated mode with the same seed, and every file of the two run folders is
compared. What differs between two runs of one program is masked first, and only that: wall-clock
times, the run's UUID, the free TCP port and pseudo-terminals of the simulated devices, the code
version, the run folder's own path, and the manifest's hashes of the files (compared themselves). Everything else (samples, raw bytes, CSVs,
calibration, results, plots) must be equal.

  tests/refactor/same_runs.py OLD_HILBENCH NEW_HILBENCH [WORK_DIR] [--can]

Run it under xvfb-run for the plots. --can adds the CAN case (the short profile, the simulated
CiA 402 drives on vcan0): both programs run in a kernel with vcan through tests/canvm/canvm.sh (this
host's, or a QEMU guest's: about two minutes), the folders brought back over the guest's console.
"""
import base64
import hashlib
import io
import json
import pathlib
import re
import shutil
import subprocess
import sys
import tarfile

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


def compare(a: pathlib.Path, b: pathlib.Path, a_path: bytes = b"", b_path: bytes = b""):
    """a_path, b_path: where the folders were written, if not where they are now (a guest's)."""
    a_path, b_path = a_path or bytes(a), b_path or bytes(b)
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
            x = masked(x.replace(a_path, b"<out>").replace(version(a), b"<version>"))
            y = masked(y.replace(b_path, b"<out>").replace(version(b), b"<version>"))
            if rel.name == "manifest.json":
                jx, jy = json.loads(x), json.loads(y)
                for j in (jx, jy):  # hashes of files compared here themselves (versions and all)
                    j.pop("record_sha256", None)
                x, y = json.dumps(jx, sort_keys=True).encode(), json.dumps(jy, sort_keys=True).encode()
            if x == y:
                continue
        problems.append(f"{rel} differs ({len(x)} and {len(y)} bytes)")
    return problems, len(fa)


def can_case(old, new, work: pathlib.Path):
    """Both programs on vcan0 in a kernel that has it; returns (exit old, exit new, old, new,
    the folders' paths there)."""
    stage = work / "can"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    shutil.copy(old, stage / "hilbench_old")  # canvm.sh names a program by its file's name
    magnetic = pathlib.Path(new).resolve().parents[1] / "share" / "magnetic"
    if not magnetic.is_dir():
        sys.exit(f"--can: no {magnetic} beside the new program (its build's share/magnetic)")
    p = subprocess.run(["bash", str(ROOT / "tests/canvm/canvm.sh"), str(stage / "vm"),
                        str(ROOT / "tests/refactor/same_runs_can_guest.sh"),
                        str(stage / "hilbench_old"), str(new), str(FIX), str(magnetic)],
                       capture_output=True, text=True)
    lines = p.stdout.splitlines()
    try:
        begin, end = lines.index("SAME-RUNS-TAR-BEGIN"), lines.index("SAME-RUNS-TAR-END")
    except ValueError:
        sys.exit("--can: the guest gave no run folders (canvm exit %d):\n%s%s"
                 % (p.returncode, p.stdout[-2000:], p.stderr[-2000:]))
    tarfile.open(fileobj=io.BytesIO(base64.b64decode("".join(lines[begin + 1:end])))).extractall(stage)
    rc = {}
    for line in lines[:begin]:
        m = re.match(r"same-runs: (old|new) exit (\d+)", line)
        if m:
            rc[m.group(1)] = int(m.group(2))
    guest = b"/tmp/same_runs_can/can."
    return rc.get("old", -1), rc.get("new", -1), stage / "can.old", stage / "can.new", guest


def report(case, ra, rb, problems, n, new_dir):
    if ra != rb:
        problems.insert(0, f"exit {ra} and {rb}")
    digest = hashlib.sha256(b"".join(sorted(
        masked((new_dir / "results.json").read_bytes()).splitlines()))).hexdigest()[:12]
    print(f"{case}: exit {rb}, {n} files, " + ("the same" if not problems else "DIFFERENT")
          + f" (results.json {digest})")
    for p in problems:
        print("  " + p)
    return bool(problems)


def main():
    args = [a for a in sys.argv[1:] if a != "--can"]
    old, new = args[0], args[1]
    work = pathlib.Path(args[2] if len(args) > 2 else "/tmp/hilbench-same-runs")
    work.mkdir(parents=True, exist_ok=True)
    bad = 0
    for case in CASES:
        ra, oa = run(old, case, work / f"{case}.old")
        rb, ob = run(new, case, work / f"{case}.new")
        problems, n = compare(work / f"{case}.old", work / f"{case}.new")
        bad += report(case, ra, rb, problems, n, work / f"{case}.new")
    if "--can" in sys.argv[1:]:
        ra, rb, a, b, guest = can_case(old, new, work)
        problems, n = compare(a, b, guest + b"old", guest + b"new")
        bad += report("can", ra, rb, problems, n, b)
    sys.exit(1 if bad else 0)


main()
