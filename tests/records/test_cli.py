#!/usr/bin/python3
"""The records from the command line (issue 14), on SQLite and on the suite's PostgreSQL server.

- The default database is $XDG_DATA_HOME/hilbench/hilbench.db whatever the working folder, and
  `history` names it; a station file's `database:` entry (relative to the file) comes before it.
- history --format csv|json, the filters; stats --format json|csv, a control chart PNG (VTK, under
  the suite's X server); calibration --format json|c-header|csv (the header compiles with cc, in double/gauss and in
  float/counts calibrating a sample as calibration.json does, and its
  numbers are the run folder's calibration.json).
- Bad input: a measurement that does not exist (the known ones listed), a wrong URI, a file that is
  no database, a missing database, a bad date, an unknown format.

usage: test_cli.py HILBENCH PROFILE FIXTURES PG_SERVER_SH PG_DIR WORK_DIR
"""
import csv
import io
import json
import os
import shutil
import subprocess
import sys

HILBENCH, PROFILE, FIXTURES, PG_SH, PG_DIR, WORK = sys.argv[1:7]
# A database of its own on the suite's server (tests/records/pg_server.sh).
PG_URI = subprocess.run(["bash", PG_SH, "db", PG_DIR, "cli"], check=True, capture_output=True,
                        text=True).stdout.strip()


def fail(msg):
    print("FAIL:", msg)
    sys.exit(1)


def hb(*args, cwd, rc=0, env_extra=None):
    env = dict(os.environ)
    env["XDG_DATA_HOME"] = os.path.join(WORK, "xdg")
    env.update(env_extra or {})
    p = subprocess.run([HILBENCH, *args], cwd=cwd, env=env, capture_output=True, text=True)
    if rc is not None and p.returncode != rc:
        fail(f"hilbench {' '.join(args)}: rc {p.returncode}, expected {rc}\n{p.stdout}\n{p.stderr}")
    return p


def expect_in(text, part, what):
    if part not in text:
        fail(f"{what}: no '{part}' in:\n{text}")


def run(out, unit, station, cwd, *extra, rc=None):
    return hb("run", PROFILE, "--sim", "--quiet", "--unit", unit, "--station", station, "--out", out,
              *extra, cwd=cwd, rc=rc)


def main():
    shutil.rmtree(WORK, ignore_errors=True)
    a, b = os.path.join(WORK, "a"), os.path.join(WORK, "b")
    os.makedirs(a)
    os.makedirs(b)
    default_db = os.path.join(WORK, "xdg", "hilbench", "hilbench.db")
    sim_db = os.path.join(WORK, "xdg", "hilbench", "simulated.db")

    # Simulated runs into the simulated runs' default database, from two working folders: one
    # file, never production's.
    run(os.path.join(a, "r1"), "SN-1", "st-a", a)
    run(os.path.join(b, "r2"), "SN-2", "st-b", b, "--seed", "2")
    if not os.path.exists(sim_db) or os.path.exists(default_db):
        fail(f"simulated runs not in {sim_db} alone")
    table = hb("history", "--mode", "simulated", cwd=WORK).stdout
    expect_in(table, f"database: {sim_db} (sqlite, schema 1)", "history --mode simulated")
    rows = json.loads(hb("history", "--mode", "sim", "--format", "json", cwd=a).stdout)
    if [r["unit"] for r in rows] != ["SN-2", "SN-1"]:
        fail(f"history from the simulated runs' database: {rows}")
    if json.loads(hb("history", "--db", sim_db, "--mode", "hardware", "--format", "json", cwd=a).stdout):
        fail("--mode hardware lists simulated runs")
    if json.loads(hb("history", "--db", sim_db, "--profile", "acceptance", "--format", "json", cwd=a).stdout):
        fail("--profile acceptance lists short's runs")
    expect_in(hb("history", "--outcome", "PASSED", cwd=WORK, rc=2).stderr, "allowed: PASS, MARGINAL",
              "an outcome not in the vocabulary")
    for bad in ("2026-13-01", "2026-02-31"):
        expect_in(hb("history", "--since", bad, cwd=WORK, rc=2).stderr, f"--since '{bad}'", "a date that does not exist")
    man = json.load(open(os.path.join(a, "r1", "manifest.json")))
    res = json.load(open(os.path.join(a, "r1", "results.json")))
    if rows[1]["run_uuid"] != man["run_uuid"] or man["schema_version"] != 1 or res["schema_version"] != 1:
        fail("run_uuid / schema_version in manifest.json and results.json")
    if man["host"]["db"] != sim_db:
        fail(f"manifest host.db {man['host']['db']}")
    default_db = sim_db  # where the simulated runs below look for their records

    # A station file's database, relative to the file.
    st_dir = os.path.join(WORK, "station")
    os.makedirs(st_dir)
    with open(os.path.join(st_dir, "bench.yaml"), "w") as f:
        f.write("station: st-file\nturntable: modbus-tcp://127.0.0.1:1502?unit=1\n"
                f"table_config: {FIXTURES}/tables/example.yaml\n"
                "magnetometers:\n  - {port: /dev/ttyUSB0}\ngnss: {port: /dev/ttyUSB2}\n"
                "database: records/line.db\n")
    # A simulated run on the station's layout still goes to the simulated runs' database: the
    # station's is production's.
    run(os.path.join(a, "r3"), "SN-3", "st-file", a, "--station-config", os.path.join(st_dir, "bench.yaml"))
    line_db = os.path.join(st_dir, "records", "line.db")
    if os.path.exists(line_db):
        fail("a simulated run went into the station file's (production) database")
    rows = json.loads(hb("history", "--db", sim_db, "--unit", "SN-3", "--format", "json", cwd=WORK).stdout)
    if [r["unit"] for r in rows] != ["SN-3"]:
        fail(f"the simulated run on the station's layout: {rows}")
    shown = hb("history", "--station-config", os.path.join(st_dir, "bench.yaml"), cwd=WORK, rc=2).stderr
    expect_in(shown, f"{line_db}: no results database", "history --station-config reads its database")

    for db in (default_db, PG_URI):
        if db == PG_URI:  # the same runs into the server
            for unit, station, out, seed in (("SN-1", "st-a", "p1", "1"), ("SN-2", "st-b", "p2", "2")):
                run(os.path.join(a, out), unit, station, a, "--db", PG_URI, "--seed", seed)
        kind = "postgresql" if db == PG_URI else "sqlite"
        csv_rows = list(csv.DictReader(io.StringIO(hb("history", "--db", db, "--format", "csv", cwd=WORK).stdout)))
        if len(csv_rows) < 2 or {r["unit"] for r in csv_rows} < {"SN-1", "SN-2"}:
            fail(f"{kind}: history --format csv: {csv_rows}")
        only = json.loads(hb("history", "--db", db, "--format", "json", "--station", "st-b", cwd=WORK).stdout)
        if [r["unit"] for r in only] != ["SN-2"]:
            fail(f"{kind}: --station st-b: {only}")
        none = json.loads(hb("history", "--db", db, "--format", "json", "--until", "2000-01-01", cwd=WORK).stdout)
        if none:
            fail(f"{kind}: --until 2000-01-01 gave {none}")
        st = json.loads(hb("stats", "--db", db, "--measurement", "cal_residual_rms_pct", "--format", "json",
                           cwd=WORK).stdout)
        for key in ("measurement", "n", "yield", "mean", "sigma", "min", "max", "cpk", "stations"):
            if key not in st:
                fail(f"{kind}: stats json has no {key}: {st}")
        want_stations = ["st-a", "st-b", "st-file"] if kind == "sqlite" else ["st-a", "st-b"]
        if st["n"] != len(want_stations) or sorted(st["stations"]) != want_stations:
            fail(f"{kind}: stats {st}")
        if st["cpk"] is not None or "< 25: too few values" not in (st["capability_note"] or ""):
            fail(f"{kind}: a Cpk of {st['n']} values: {st}")
        every = json.loads(hb("stats", "--db", db, "--format", "json", cwd=WORK).stdout)
        if not isinstance(every, list) or len(every) < 10:
            fail(f"{kind}: stats of every measurement: {every}")
        stats_csv = list(csv.DictReader(io.StringIO(hb("stats", "--db", db, "--format", "csv", cwd=WORK).stdout)))
        if not any(r["measurement"] == "cal_residual_rms_pct" and r["station"] == "st-a" for r in stats_csv):
            fail(f"{kind}: stats csv {stats_csv[:3]}")
        bad = hb("stats", "--db", db, "--measurement", "cal_residual", cwd=WORK, rc=2).stderr
        expect_in(bad, "no measurement 'cal_residual'", kind)
        expect_in(bad, "known: cal_residual_rms_pct,", kind)

        # The calibration of SN-1 (its run folder's calibration.json passed its gates).
        folder = os.path.join(a, "r1" if kind == "sqlite" else "p1")
        cal_file = json.load(open(os.path.join(folder, "calibration.json")))
        if not cal_file["pass"]:
            fail("SN-1's calibration failed its gates: the profile no longer suits this test")
        cal = json.loads(hb("calibration", "--db", db, "--unit", "SN-1", cwd=WORK).stdout)
        if cal["offset_gauss"] != cal_file["offset"] or cal["matrix"] != cal_file["matrix"]:
            fail(f"{kind}: calibration json {cal} is not calibration.json's")
        if cal["scale_factors"] != cal_file["scale_factors"] or cal["offset_sigma"] != cal_file["offset_sigma"]:
            fail(f"{kind}: calibration json lacks calibration.json's scale factors or offset sigma: {cal}")
        if cal["run_dir"] != folder:
            fail(f"{kind}: calibration from {cal['run_dir']}")
        header = hb("calibration", "--db", db, "--unit", "SN-1", "--format", "c-header", cwd=WORK).stdout
        hfile = os.path.join(WORK, f"cal_{kind}.h")
        cfile = os.path.join(WORK, f"cal_{kind}.c")
        open(hfile, "w").write(header)
        open(cfile, "w").write(f'#include "{hfile}"\n#include <stdio.h>\nint main(void) {{\n'
                               '  printf("%.17g %.17g\\n", HB_CAL_OFFSET_GAUSS[0], HB_CAL_MATRIX[2][2]);\n'
                               '  return 0;\n}\n')
        subprocess.run(["cc", "-std=c99", "-Wall", "-Werror", "-o", cfile + ".bin", cfile], check=True)
        got = subprocess.run([cfile + ".bin"], capture_output=True, text=True, check=True).stdout.split()
        if float(got[0]) != cal_file["offset"][0] or float(got[1]) != cal_file["matrix"][2][2]:
            fail(f"{kind}: the C header's numbers {got}")
        # For firmware: float and the sensor's counts. Compiled strictly (a double literal in a
        # float table warns), then a raw sample in counts through it against calibration.json's
        # numbers in double (float's 24 bits: 1e-6 relative).
        header = hb("calibration", "--db", db, "--unit", "SN-1", "--format", "c-header", "--c-type", "float",
                    "--c-unit", "counts", cwd=WORK).stdout
        for want in ["hilbench calibration of unit SN-1", "method truth", "sphere coverage", "offset 1 sigma",
                     "HMR2300R counts (15,000 counts = 1 gauss); float"]:
            expect_in(header, want, kind + " float/counts header")
        open(hfile, "w").write(header)
        open(cfile, "w").write(f'#include "{hfile}"\n#include <stdio.h>\nint main(void) {{\n'
                               '  const float raw[3] = {2500.0f, -1800.0f, 6400.0f};\n'
                               '  for (int r = 0; r < 3; ++r) {\n    float c = 0.0f;\n'
                               '    for (int k = 0; k < 3; ++k) c += HB_CAL_MATRIX[r][k] * (raw[k] - HB_CAL_OFFSET_COUNTS[k]);\n'
                               '    printf("%.9g\\n", (double)(c / HB_CAL_COUNTS_PER_GAUSS));\n  }\n  return 0;\n}\n')
        subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wfloat-conversion",
                        "-o", cfile + ".bin", cfile], check=True)
        got = [float(v) for v in subprocess.run([cfile + ".bin"], capture_output=True, text=True,
                                                check=True).stdout.split()]
        raw_g = [2500 / 15000, -1800 / 15000, 6400 / 15000]
        want = [sum(cal_file["matrix"][r][k] * (raw_g[k] - cal_file["offset"][k]) for k in range(3)) for r in range(3)]
        if any(abs(g - w) > 1e-5 * 0.6 for g, w in zip(got, want)):
            fail(f"{kind}: the float/counts header calibrates {raw_g} to {got}, calibration.json to {want}")
        bad = hb("calibration", "--db", db, "--unit", "SN-1", "--c-type", "float", cwd=WORK, rc=2).stderr
        expect_in(bad, "apply to --format c-header only", kind)
        row = list(csv.DictReader(io.StringIO(hb("calibration", "--db", db, "--unit", "SN-1", "--format", "csv",
                                                 cwd=WORK).stdout)))[0]
        if float(row["m12"]) != cal_file["matrix"][0][1]:
            fail(f"{kind}: calibration csv {row}")
        missing = hb("calibration", "--db", db, "--unit", "SN-404", cwd=WORK, rc=2).stderr
        expect_in(missing, "no accepted calibration of unit 'SN-404'", kind)

        # A control chart, drawn by VTK.
        png = os.path.join(WORK, f"chart_{kind}.png")
        hb("stats", "--db", db, "--measurement", "cal_residual_rms_pct", "--plot", png, cwd=WORK)
        with open(png, "rb") as f:
            head = f.read(8)
        if head != b"\x89PNG\r\n\x1a\n" or os.path.getsize(png) < 5000:
            fail(f"{kind}: {png} is no chart")

    # A password in the URI (trust authentication ignores it) is used, never kept or shown.
    secret_uri = PG_URI.replace("postgresql:///", "postgresql://hilbench:s3cret-pw@/")
    p = run(os.path.join(a, "pw"), "SN-PW", "st-a", a, "--db", secret_uri, rc=0)
    if "s3cret-pw" in p.stdout + p.stderr:
        fail("the password was printed")
    for root, _, files in os.walk(os.path.join(a, "pw")):
        for name in files:
            if b"s3cret-pw" in open(os.path.join(root, name), "rb").read():
                fail(f"the password is in {os.path.join(root, name)}")
    if "SN-PW" not in hb("history", "--db", PG_URI, "--unit", "SN-PW", cwd=WORK).stdout:
        fail("the run with a password in its URI was not recorded")
    shown = hb("history", "--db", secret_uri, "--limit", "1", cwd=WORK).stdout
    if "s3cret-pw" in shown or "database: postgresql://hilbench@/cli" not in shown:
        fail(f"history shows the URI as:\n{shown}")

    # Bad input.
    expect_in(hb("history", "--db", "postgresql://[::1", cwd=WORK, rc=2).stderr, "not a PostgreSQL URI", "bad URI")
    down = hb("history", "--db", "postgresql://127.0.0.1:1/hilbench", cwd=WORK, rc=2).stderr
    expect_in(down, "postgresql://127.0.0.1:1/hilbench: cannot connect", "unreachable")
    expect_in(down, "pg_isready", "unreachable")
    expect_in(hb("history", "--db", os.path.join(WORK, "none.db"), cwd=WORK, rc=2).stderr,
              "no results database", "missing file")
    if os.path.exists(os.path.join(WORK, "none.db")):
        fail("history created a database")
    junk = os.path.join(WORK, "junk.db")
    open(junk, "wb").write(b"this is not an SQLite file at all\n" * 200)
    before = open(junk, "rb").read()
    expect_in(hb("history", "--db", junk, cwd=WORK, rc=2).stderr, "damaged database", "junk file")
    if open(junk, "rb").read() != before:
        fail("the damaged file was changed")
    expect_in(hb("history", "--since", "last week", cwd=WORK, rc=2).stderr, "--since 'last week'", "bad date")
    expect_in(hb("history", "--format", "xml", cwd=WORK, rc=2).stderr, "--format xml: one of table, csv, json",
              "bad format")
    # A run whose database is a damaged file still ends with its verdict; the record waits.
    p = run(os.path.join(a, "r4"), "SN-4", "st-a", a, "--db", junk, rc=0)
    expect_in(p.stderr, "damaged database", "run into a damaged file")
    expect_in(p.stderr, "until `hilbench sync` sends it", "run into a damaged file")
    expect_in(p.stdout, "verdict: PASS", "run into a damaged file")
    synced = hb("sync", "--db", default_db, "--any-target", cwd=WORK).stdout
    expect_in(synced, "1 stored", "sync --any-target")
    if "SN-4" not in hb("history", "--mode", "sim", "--unit", "SN-4", cwd=WORK).stdout:
        fail("the waiting record did not arrive")
    # A run folder recorded nowhere (--db ""), sent from its files; a second time: already there.
    run(os.path.join(a, "r5"), "SN-5", "st-a", a, "--db", "", rc=0)
    lone = os.path.join(WORK, "lone.db")
    out = hb("sync", "--db", lone, "--run", os.path.join(a, "r5"), cwd=WORK).stdout
    expect_in(out, "r5: stored as run 1", "sync --run")
    expect_in(hb("sync", "--db", lone, "--run", os.path.join(a, "r5"), cwd=WORK).stdout,
              "r5: already in", "sync --run twice")
    rows = json.loads(hb("history", "--db", lone, "--format", "json", cwd=WORK).stdout)
    man5 = json.load(open(os.path.join(a, "r5", "manifest.json")))
    if [(r["unit"], r["run_uuid"], r["outcome"]) for r in rows] != [("SN-5", man5["run_uuid"], man5["outcome"])]:
        fail(f"sync --run stored {rows}")
    cal = json.loads(hb("calibration", "--db", lone, "--unit", "SN-5", cwd=WORK).stdout)
    if cal["offset_gauss"] != json.load(open(os.path.join(a, "r5", "calibration.json")))["offset"]:
        fail("sync --run: the calibration differs from the folder's")
    # A folder changed after its run is refused, naming the file; nothing is stored from it.
    r6 = os.path.join(a, "r6")
    run(r6, "SN-6", "st-a", a, "--db", "", rc=0)
    man6_path, res6_path = os.path.join(r6, "manifest.json"), os.path.join(r6, "results.json")
    man6_text, res6_text = open(man6_path).read(), open(res6_path).read()

    def refused(says, what):
        p = hb("sync", "--db", lone, "--run", r6, cwd=WORK, rc=1)
        expect_in(p.stderr, says, what)
        if any(r["unit"] == "SN-6" for r in json.loads(hb("history", "--db", lone, "--format", "json",
                                                              cwd=WORK).stdout)):
            fail(f"{what}: stored")
        open(man6_path, "w").write(man6_text)
        open(res6_path, "w").write(res6_text)

    res6 = json.loads(res6_text)
    res6["measurements"][0]["outcome"] = "FAIL" if res6["measurements"][0]["outcome"] != "FAIL" else "PASS"
    open(res6_path, "w").write(json.dumps(res6, indent=2) + "\n")
    refused("results.json was changed after the run", "an edited results.json")
    man6 = json.loads(man6_text)
    man6["outcome"] = "FAIL"
    open(man6_path, "w").write(json.dumps(man6, indent=2) + "\n")
    refused("manifest.json was changed after the run", "an edited outcome")
    man6["outcome"] = "BOGUS"
    open(man6_path, "w").write(json.dumps(man6, indent=2) + "\n")
    refused("outcome 'BOGUS' is not an outcome", "outcome BOGUS")
    man6["outcome"], man6["run_uuid"] = json.loads(man6_text)["outcome"], "not-a-uuid"
    open(man6_path, "w").write(json.dumps(man6, indent=2) + "\n")
    refused("run_uuid 'not-a-uuid' is not a UUID", "a malformed run_uuid")
    # Re-indented but the same JSON: the record is what the run wrote, so it goes.
    open(man6_path, "w").write(json.dumps(json.loads(man6_text), indent=4) + "\n")
    expect_in(hb("sync", "--db", lone, "--run", r6, cwd=WORK).stdout, "r6: stored as run 2", "sync --run r6")
    print("PASS")


main()
