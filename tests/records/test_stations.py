#!/usr/bin/python3
"""Eight stations, one PostgreSQL server (issue 14).

Phase 1: 8 station processes in parallel, 25 simulated runs each, into the suite's server: exactly
200 runs stored, each once, each the run folder's own UUID. `hilbench history` and `hilbench stats`
seen from a ninth place (its own data folder and working folder) show every station; the stats
agree with Python's `statistics` over the run folders' results.json (computed here, not read back).
Phase 2: the same again, with the server stopped in the middle and started again: the runs that
could not reach it keep their record in their station's outbox and the next runs send them; then
one more run per station with the server down, sent by `hilbench sync` once it is back. The totals
are exact (408, none twice, none lost). (25 runs a station keep eight writers at the server at
once through each phase; 50 took twice the time and proved nothing more.)

usage: test_stations.py HILBENCH PROFILE PG_SERVER_SH PG_DIR WORK_DIR
"""
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import time

HILBENCH, PROFILE, PG_SH, PG_DIR, WORK = sys.argv[1:6]
# A database of its own on the suite's server: the totals are this test's runs alone.
URI = subprocess.run(["bash", PG_SH, "db", PG_DIR, "stations"], check=True, capture_output=True,
                     text=True).stdout.strip()
STATIONS, RUNS = 8, 25
MEASUREMENT = "cal_residual_rms_pct"


def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)


def env_of(home):
    e = dict(os.environ)
    e["XDG_DATA_HOME"] = home  # each station its own outbox, as on its own machine
    e.pop("DISPLAY", None)  # no plots: the records are what is tested
    return e


def hb(*args, home, cwd=None, check=True):
    p = subprocess.run([HILBENCH, *args], env=env_of(home), cwd=cwd, capture_output=True, text=True)
    if check and p.returncode != 0:
        fail(f"hilbench {' '.join(args)}: rc {p.returncode}\n{p.stdout}\n{p.stderr}")
    return p


def start_stations(phase):
    procs = []
    for i in range(1, STATIONS + 1):
        sdir = os.path.join(WORK, phase, f"st-{i}")
        os.makedirs(sdir)
        # One station: its runs one after the other, as an operator would start them.
        script = (
            f'for k in $(seq 1 {RUNS}); do "{HILBENCH}" run "{PROFILE}" --sim --quiet '
            f'--seed $(( {i} * 1000 + k )) --unit SN-{i}-$k --station st-{i} --db "{URI}" '
            f'--out "{sdir}/run-$k" >/dev/null 2>>"{sdir}/stderr.txt"; done')
        procs.append(subprocess.Popen(["bash", "-c", script], env=env_of(os.path.join(sdir, "data"))))
    return procs


def run_folders(phase):
    out = []
    for i in range(1, STATIONS + 1):
        for k in range(1, RUNS + 1):
            d = os.path.join(WORK, phase, f"st-{i}", f"run-{k}")
            if not os.path.exists(os.path.join(d, "manifest.json")):
                fail(f"{d}: the run made no folder")
            out.append((f"st-{i}", *load_run(d)))
    return out


def load_run(d):
    with open(os.path.join(d, "manifest.json")) as f:
        man = json.load(f)
    with open(os.path.join(d, "results.json")) as f:
        res = json.load(f)
    return man, res


def history(home):
    p = hb("history", "--db", URI, "--format", "json", "--limit", "0", home=home, cwd=home)
    return json.loads(p.stdout)


def check_totals(rows, folders, expected):
    uuids = [r["run_uuid"] for r in rows]
    if len(rows) != expected:
        fail(f"{len(rows)} runs stored, {expected} made")
    if len(set(uuids)) != len(uuids):
        fail(f"{len(uuids) - len(set(uuids))} runs stored twice")
    made = {m["run_uuid"] for _, m, _ in folders}
    missing = made - set(uuids)
    if missing:
        fail(f"{len(missing)} runs lost, e.g. {sorted(missing)[:3]}")
    for key in ("run_uuid", "unit", "station", "outcome", "started_utc", "profile"):
        if key not in rows[0]:
            fail(f"history --format json: no '{key}' in {rows[0]}")
    starts = [r["started_utc"] for r in rows]
    if starts != sorted(starts, reverse=True):
        fail("history is not newest first")


def close(a, b, what):
    if a is None or b is None:
        if a != b:
            fail(f"{what}: hilbench {a}, Python {b}")
        return
    if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
        fail(f"{what}: hilbench {a!r}, Python {b!r}")


def check_stats(folders, home):
    p = hb("stats", "--db", URI, "--measurement", MEASUREMENT, "--format", "json", home=home, cwd=home)
    got = json.loads(p.stdout)
    # The store's order (start time, then row id) is the individuals chart's: Cpk's sigma is the
    # mean moving range / d2 = 1.128 in that order, Ppk's the overall standard deviation.
    order = {r["run_uuid"]: (r["started_utc"], r["id"]) for r in history(home)}
    by_station = {}
    for station, man, res in sorted(folders, key=lambda f: order[f[1]["run_uuid"]]):
        for m in res["measurements"]:
            if m["name"] == MEASUREMENT and m.get("value") is not None:
                by_station.setdefault(station, []).append((m["value"], m["outcome"]))

    def expect(values, got_part, what):
        xs = [v for v, _ in values]
        checked = [o for _, o in values if o in ("PASS", "MARGINAL", "FAIL")]
        close(got_part["n"], len(xs), what + " n")
        close(got_part["mean"], statistics.fmean(xs), what + " mean")
        close(got_part["sigma"], statistics.stdev(xs), what + " sigma")
        close(got_part["min"], min(xs), what + " min")
        close(got_part["max"], max(xs), what + " max")
        close(got_part["yield"], sum(o != "FAIL" for o in checked) / len(checked), what + " yield")
        high = got_part["high"]
        close(got_part["ppk"], (high - statistics.fmean(xs)) / (3 * statistics.stdev(xs)), what + " ppk")
        mr_bar = statistics.fmean(abs(b - a) for a, b in zip(xs, xs[1:]))
        close(got_part["cpk"], (high - statistics.fmean(xs)) / (3 * mr_bar / 1.128), what + " cpk")

    everything = [x for _, man, res in sorted(folders, key=lambda f: order[f[1]["run_uuid"]])
                  for x in [(m["value"], m["outcome"]) for m in res["measurements"]
                            if m["name"] == MEASUREMENT and m.get("value") is not None]]
    expect(everything, got, "all stations")
    if got["measurement"] != MEASUREMENT:
        fail(f"stats names {got['measurement']}")
    if sorted(got["stations"]) != sorted(by_station):
        fail(f"stats stations {sorted(got['stations'])}, runs made at {sorted(by_station)}")
    for s, values in by_station.items():
        expect(values, got["stations"][s], s)
    return got


def main():
    shutil.rmtree(WORK, ignore_errors=True)
    os.makedirs(WORK)
    ninth = os.path.join(WORK, "ninth")  # another machine's point of view: nothing of the stations
    os.makedirs(ninth)

    # Phase 1: all eight at once.
    t0 = time.monotonic()
    for p in start_stations("phase1"):
        p.wait()
    folders1 = run_folders("phase1")
    print(f"phase 1: {STATIONS} x {RUNS} runs in {time.monotonic() - t0:.1f} s")
    rows = history(ninth)
    check_totals(rows, folders1, STATIONS * RUNS)
    for i in range(1, STATIONS + 1):
        n = sum(r["station"] == f"st-{i}" for r in rows)
        if n != RUNS:
            fail(f"st-{i}: {n} runs in the database, {RUNS} made")
    stats = check_stats(folders1, ninth)
    print(f"phase 1: {STATIONS * RUNS} runs stored once each; {MEASUREMENT} n {stats['n']} mean {stats['mean']:.4f} "
          f"sigma {stats['sigma']:.4f} yield {stats['yield']} cpk {stats['cpk']:.3f}, as Python's")
    # The table view names the database.
    table = hb("history", "--db", URI, "--station", "st-3", "--limit", "5", home=ninth).stdout
    if not table.startswith(f"database: {URI} (postgresql, schema 1)"):
        fail(f"history does not name its database:\n{table}")

    # Phase 2: the server goes away in the middle.
    t0 = time.monotonic()
    procs = start_stations("phase2")
    while len(history(ninth)) < STATIONS * RUNS + STATIONS * RUNS * 2 // 5:  # 40 % into phase 2
        if all(p.poll() is not None for p in procs):
            fail("the stations ended before the outage")
        time.sleep(0.3)
    subprocess.run(["bash", PG_SH, "stop", PG_DIR], check=True)
    down_at = time.monotonic()
    time.sleep(4)
    subprocess.run(["bash", PG_SH, "restart", PG_DIR], check=True)
    print(f"phase 2: server down {time.monotonic() - down_at:.1f} s")
    for p in procs:
        p.wait()
    folders2 = run_folders("phase2")
    spooled = 0
    for i in range(1, STATIONS + 1):
        with open(os.path.join(WORK, "phase2", f"st-{i}", "stderr.txt")) as f:
            spooled += f.read().count("until `hilbench sync` sends it")
    if spooled == 0:
        fail("no run went to the outbox: the outage was not seen")
    # And a run each while the server is down once more, so that `hilbench sync` has work.
    subprocess.run(["bash", PG_SH, "stop", PG_DIR], check=True)
    for i in range(1, STATIONS + 1):
        sdir = os.path.join(WORK, "phase2", f"st-{i}")
        p = hb("run", PROFILE, "--sim", "--quiet", "--seed", str(i * 1000 + RUNS + 1), "--unit",
               f"SN-{i}-{RUNS + 1}", "--station", f"st-{i}", "--db", URI, "--out",
               os.path.join(sdir, f"run-{RUNS + 1}"), home=os.path.join(sdir, "data"), check=False)
        if "until `hilbench sync` sends it" not in p.stderr:
            fail(f"st-{i}: a run with the server down did not keep its record:\n{p.stderr}")
        folders2.append((f"st-{i}", *load_run(os.path.join(sdir, f"run-{RUNS + 1}"))))
    subprocess.run(["bash", PG_SH, "restart", PG_DIR], check=True)
    synced = 0
    for i in range(1, STATIONS + 1):
        home = os.path.join(WORK, "phase2", f"st-{i}", "data")
        out = hb("sync", "--db", URI, home=home).stdout
        synced += int(out.split(": ")[1].split(" stored")[0])
        outbox = os.path.join(home, "hilbench", "outbox")
        if os.path.isdir(outbox) and os.listdir(outbox):
            fail(f"st-{i}: the outbox still holds {os.listdir(outbox)}")
    rows = history(ninth)
    if synced != STATIONS:
        fail(f"hilbench sync sent {synced} records, {STATIONS} were waiting")
    check_totals(rows, folders1 + folders2, 2 * STATIONS * RUNS + STATIONS)
    check_stats(folders1 + folders2, ninth)
    print(f"phase 2: {spooled} records went to the outboxes during the outage and were sent by later "
          f"runs; with the server down again one run per station, {synced} records sent by "
          f"`hilbench sync`; {2 * STATIONS * RUNS + STATIONS} runs stored once each, none lost, in "
          f"{time.monotonic() - t0:.1f} s")
    print("PASS")


main()
