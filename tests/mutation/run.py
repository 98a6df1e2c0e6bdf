#!/usr/bin/python3
"""The mutation pass: does the suite catch a small, plausible bug in the code it guards?

Each mutant of tests/mutation/mutants.py is put, one at a time, into a scratch clone of this
checkout (HEAD plus its uncommitted changes), which is rebuilt; then the tests the mutant names run
first, and when they all pass, the rest of the suite (the slow tests aside, as in the README's quick
run). A mutant is killed when a test fails, survives when none does; a survivor that mutants.py
explains as equivalent counts as explained. The report goes to WORK/report.md and the score to
stdout; the exit status is 1 when any mutant survives unexplained (or does not build).

    ./hilbench mutate                 # every mutant (about 40 min on 2 cores)
    ./hilbench mutate --only ID,ID    # some of them
    ./hilbench mutate --list          # what there is
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
from mutants import MUTANTS  # noqa: E402

# The slow tests (the README's quick run leaves them out): a mutant's own tests may name them.
SLOW = ("can_kernel_vm|fuzz_short|records_eight_stations|station_view_browser|hardware_profiles|"
        "peer_gpsd|bench_owner")


def sh(cmd, cwd=None, log=None, check=True):
    with open(log, "w") if log else open(os.devnull, "w") as out:
        rc = subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT).returncode
    if check and rc != 0:
        sys.exit(f"mutate: {' '.join(cmd)} failed (rc {rc})" + (f": see {log}" if log else ""))
    return rc


def scratch_copy(src):
    """A clone of HEAD with the checkout's uncommitted changes on it (untracked files too)."""
    if not os.path.isdir(os.path.join(src, ".git")):
        sh(["git", "clone", "--quiet", "--no-hardlinks", ROOT, src])
    sh(["git", "fetch", "--quiet", ROOT, "HEAD"], cwd=src)
    sh(["git", "reset", "--quiet", "--hard", "FETCH_HEAD"], cwd=src)
    sh(["git", "clean", "--quiet", "-fd", "-e", "build"], cwd=src)
    diff = subprocess.run(["git", "diff", "--binary", "HEAD"], cwd=ROOT, capture_output=True,
                          check=True).stdout
    if diff:
        subprocess.run(["git", "apply", "--whitespace=nowarn"], cwd=src, input=diff, check=True)
    untracked = subprocess.run(["git", "ls-files", "--others", "--exclude-standard", "-z"],
                               cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, untracked):
        dst = os.path.join(src, f.decode())
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f.decode()), dst)


def edits(m):
    return [(m["find"], m["replace"])] + list(m.get("also", []))


def apply(src, m):
    """The mutant's text into its file; returns the original. Each find must occur exactly once."""
    path = os.path.join(src, m["file"])
    with open(path) as f:
        original = f.read()
    text = original
    for find, replace in edits(m):
        n = text.count(find)
        if n != 1:
            raise ValueError(f"{m['id']}: {m['file']} holds its text {n} times (must be once): "
                             "the code moved; update tests/mutation/mutants.py")
        text = text.replace(find, replace)
    with open(path, "w") as f:
        f.write(text)
    return path, original


def ctest(build, args, log):
    """Runs ctest under a virtual X server (the plots); returns (passed, failed test names)."""
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24", "ctest", "--output-on-failure",
           "--no-tests=error", "--timeout", "600"] + args
    rc = sh(cmd, cwd=build, log=log, check=False)
    with open(log, errors="replace") as f:
        text = f.read()
    # "  12 - Suite.Name/param  # GetParam() = ... (Failed)": the test's name, its state.
    failed = re.findall(r"^\s*\d+ - (\S+).*\((?:Failed|Timeout|SEGFAULT|Subprocess aborted|"
                        r"Child aborted|Exception|Not Run|[^)]*)\)\s*$", text, re.M)
    if rc != 0 and not failed:
        failed = ["(ctest: " + (text.strip().splitlines() or ["no output"])[-1] + ")"]
    return rc == 0, failed


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=f"/tmp/hilbench-mutation-{os.getuid()}",
                    help="the scratch folder (clone, build, logs, report)")
    ap.add_argument("--only", help="comma-separated mutant ids")
    ap.add_argument("--list", action="store_true", help="list the mutants and stop")
    ap.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 2, help="ctest -j")
    a = ap.parse_args()

    ids = [m["id"] for m in MUTANTS]
    if len(set(ids)) != len(ids):
        sys.exit("mutate: two mutants share an id")
    chosen = MUTANTS
    if a.only:
        want = a.only.split(",")
        unknown = [w for w in want if w not in ids]
        if unknown:
            sys.exit(f"mutate: no mutant {', '.join(unknown)} (--list shows them)")
        chosen = [m for m in MUTANTS if m["id"] in want]
    if a.list:
        for m in chosen:
            print(f"{m['id']:42} {m['area']:9} {m['file']}: {m['why']}")
        return 0

    src, logs = os.path.join(a.work, "src"), os.path.join(a.work, "logs")
    build = os.path.join(src, "build")
    os.makedirs(logs, exist_ok=True)
    print(f"mutate: scratch clone in {src}", flush=True)
    scratch_copy(src)
    for m in chosen:  # every text found before an hour is spent
        path, original = apply(src, m)
        with open(path, "w") as f:
            f.write(original)
    if not os.path.isfile(os.path.join(build, "build.ninja")):
        sh(["cmake", "-S", src, "-B", build, "-G", "Ninja", "-DCMAKE_BUILD_TYPE=Release"],
           log=os.path.join(logs, "configure.log"))
    print("mutate: building the unmutated copy", flush=True)
    sh(["ninja", "-C", build], log=os.path.join(logs, "build.log"))
    quick = ["-j", str(a.jobs), "-E", SLOW]
    print("mutate: the unmutated suite must pass first", flush=True)
    ok, failed = ctest(build, quick, os.path.join(logs, "baseline.log"))
    if not ok:
        sys.exit(f"mutate: the suite fails without a mutant ({', '.join(failed)}): see "
                 f"{logs}/baseline.log")

    results = []
    t_all = time.monotonic()
    for k, m in enumerate(chosen, 1):
        t0 = time.monotonic()
        path, original = apply(src, m)
        try:
            blog = os.path.join(logs, m["id"] + ".build.log")
            if sh(["ninja", "-C", build], log=blog, check=False) != 0:
                status, by = "does not build", f"see {blog}"
            else:
                ok, failed = ctest(build, ["-j", str(a.jobs), "-R", m["kill"]],
                                   os.path.join(logs, m["id"] + ".named.log"))
                if not ok:
                    status, by = "killed", ", ".join(failed)
                else:
                    ok, failed = ctest(build, quick + ["--stop-on-failure"],
                                       os.path.join(logs, m["id"] + ".suite.log"))
                    if not ok:
                        status, by = "killed", ", ".join(failed) + " (not a named test)"
                    elif m.get("equivalent"):
                        status, by = "equivalent", m["equivalent"]
                    else:
                        status, by = "SURVIVED", "no test failed"
        finally:
            with open(path, "w") as f:
                f.write(original)
        secs = time.monotonic() - t0
        results.append((m, status, by, secs))
        print(f"mutate: [{k}/{len(chosen)}] {m['id']}: {status} ({secs:.0f} s): {by}", flush=True)

    killed = sum(r[1] == "killed" for r in results)
    explained = sum(r[1] == "equivalent" for r in results)
    bad = [r for r in results if r[1] not in ("killed", "equivalent")]
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    lines = [f"# Mutation pass: {killed} of {len(results)} killed, {explained} equivalent, "
             f"{len(bad)} not caught",
             "", f"Commit {head} (plus uncommitted changes), {time.strftime('%Y-%m-%d')}, "
             f"{(time.monotonic() - t_all) / 60:.0f} min.", "",
             "| mutant | area | the bug | result | caught by |", "|---|---|---|---|---|"]
    for m, status, by, _ in results:
        lines.append(f"| `{m['id']}` | {m['area']} | {m['why']} | {status} | {by} |")
    report = os.path.join(a.work, "report.md")
    with open(report, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"mutate: {killed} of {len(results)} killed, {explained} equivalent, {len(bad)} not "
          f"caught; the table: {report}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
