#!/usr/bin/env python3
"""`hilbench doctor` against `hilbench sim bench` (separate processes, the hardware path; issue 34):
a ready bench passes (exit 0, text and JSON) and is left as it was (nothing moved, no control kept,
no watchdog armed); each fault is named with what to do and exits 1: a port that is not there, a
place whose unit does not answer, a unit with another serial, the bench held by a run, a station
table file that promises more than the controller allows, records waiting in the outbox.
usage: doctor_peer.py HILBENCH PROFILE WORKDIR"""
import json
import os
import re
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import simbench  # noqa: E402

hilbench, profile, work = sys.argv[1:4]
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
check = simbench.Checks()
env = dict(os.environ, HILBENCH_OUTBOX=os.path.join(work, "outbox"),
           HILBENCH_LOCK_DIR=os.path.join(work, "locks"), XDG_DATA_HOME=os.path.join(work, "xdg"))
station = os.path.join(work, "station.yaml")
db = os.path.join(work, "records.db")


def doctor(station_file, *args):
    t0 = time.monotonic()
    p = subprocess.run([hilbench, "doctor", "--station-config", station_file, "--db", db, "--runs",
                        os.path.join(work, "runs"), "--gnss-wait", "20", *args],
                       capture_output=True, text=True, env=env, timeout=120)
    return p, time.monotonic() - t0


def status():
    p = subprocess.run([hilbench, "turntable", "status", "--connect", uri], capture_output=True,
                       text=True, env=env, timeout=30)
    return p.stdout


def variant(name, text):
    path = os.path.join(work, name + ".yaml")
    with open(path, "w") as f:
        f.write(text)
    return path


bench = simbench.start(hilbench, station, env=env)
try:
    text = open(station).read()
    uri = next(l.split(": ", 1)[1].strip() for l in text.splitlines() if l.startswith("turntable:"))
    before = status()
    p, took = doctor(station)
    check(p.returncode == 0 and "doctor: the station is ready" in p.stdout,
          f"a ready bench: rc {p.returncode} in {took:.1f} s:\n{p.stdout.strip()}")
    j, _ = doctor(station, "--format", "json")
    checks = json.loads(j.stdout)["checks"] if j.returncode == 0 else []
    names = [c["check"].split()[0] for c in checks]
    check(j.returncode == 0 and all(c["status"] != "fail" for c in checks) and
          {"port", "magnetometer", "receiver", "turntable", "database", "outbox", "disk",
           "display"} <= set(names),
          f"--format json: {len(checks)} checks, every kind there ({sorted(set(names))})")
    after = status()
    # The first line's controller time moves on; the rest (mode, watchdog, every axis) may not.
    check("LOCAL, watchdog off" in after and before.splitlines()[1:] == after.splitlines()[1:],
          f"the table as it was after the doctor (local, watchdog off, nothing moved):\n{after.strip()}")

    # A port that is not there.
    dead = variant("dead", re.sub(r"- \{port: /dev/pts/\d+\}", "- {port: /dev/ttyUSB97}", text, count=1))
    p, _ = doctor(dead)
    check(p.returncode == 1 and "FAIL  port /dev/ttyUSB97: not there" in p.stdout,
          "a port that is not there: " + next((l for l in p.stdout.splitlines() if "ttyUSB97" in l), p.stdout[-300:]))

    # A place whose unit does not answer: a pseudo-terminal with nothing behind it.
    master, slave = os.openpty()
    silent = variant("silent", text.replace("magnetometers:\n", "magnetometers:\n  - {port: %s}\n"
                                            % os.ttyname(slave), 1))
    p, _ = doctor(silent)
    line = next((l for l in p.stdout.splitlines() if l.startswith("FAIL  magnetometer " + os.ttyname(slave))), "")
    check(p.returncode == 1 and line, f"a place whose unit does not answer: {line or p.stdout[-400:]}")

    # Another unit than expected.
    p, _ = doctor(station, "--unit", "2300R-99999")
    line = next((l for l in p.stdout.splitlines() if "unit 2300R-99999" in l), "")
    check(p.returncode == 1 and line.startswith("FAIL") and "reports serial 2300R-00417" in line,
          f"a unit with another serial: {line}")
    p, _ = doctor(station, "--unit", "2300R-00417")
    check(p.returncode == 0, "the right serial passes")

    # A table file that promises more than the controller allows.
    table = next(l.split(": ", 1)[1].split("#")[0].strip() for l in text.splitlines()
                 if l.startswith("table_config:"))
    loose_table = os.path.join(work, "loose_table.yaml")
    with open(loose_table, "w") as f:
        f.write(open(table).read().replace("pitch: {min_deg: -90, max_deg: 90", "pitch: {min_deg: -100, max_deg: 100")
                .replace("max_rate_dps: 300", "max_rate_dps: 350"))
    loose = variant("loose", text.replace(table, loose_table))
    p, _ = doctor(loose)
    line = next((l for l in p.stdout.splitlines() if "turntable limits" in l), "")
    check(p.returncode == 1 and line.startswith("FAIL") and "pitch: window [-100.000, 100.000]" in line
          and "roll: rate 350.000" in line, f"a table file looser than the controller: {line}")

    # Records waiting in the outbox for this database.
    os.makedirs(env["HILBENCH_OUTBOX"], exist_ok=True)
    for i in range(3):
        with open(os.path.join(env["HILBENCH_OUTBOX"], f"waiting-{i}.json"), "w") as f:
            json.dump({"target": os.path.abspath(db), "record": {}}, f)
    p, _ = doctor(station)
    line = next((l for l in p.stdout.splitlines() if l.startswith("FAIL  outbox")), "")
    check(p.returncode == 1 and "3 record(s) of this database" in line and "hilbench sync" in p.stdout,
          f"records waiting in the outbox: {line}")
    shutil.rmtree(env["HILBENCH_OUTBOX"])

    # The bench held by a run: named, and nothing of it opened.
    run = subprocess.Popen([hilbench, "run", profile, "--station-config", station, "--yes", "--out",
                            os.path.join(work, "held_run"), "--db", db, "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    end = time.monotonic() + 60
    while time.monotonic() < end and not os.path.exists(os.path.join(work, "held_run", "manifest.json")):
        time.sleep(0.05)
    p, _ = doctor(station)
    line = next((l for l in p.stdout.splitlines() if l.startswith("FAIL  lock the turntable")), "")
    check(p.returncode == 1 and "in use by PID %d" % run.pid in line,
          f"the bench held by a run: {line or p.stdout[-300:]}")
    out, _ = run.communicate(timeout=300)
    # Undisturbed: it ends with a verdict of its own, not ABORTED or ERROR. (PASS is not asserted: on
    # a host loaded past its cores the simulated bench's sensor threads, on the host's clock like a
    # real bench, may fall behind and the short profile's mag_samples_lost <= 0 then fails.)
    verdict = next((l for l in out.splitlines() if l.startswith("verdict:")), out.strip()[-200:])
    check(run.returncode in (0, 1) and verdict.split()[1] in ("PASS", "MARGINAL", "FAIL"),
          "the run the doctor found ends with a verdict of its own: " + verdict)
finally:
    simbench.stop(bench)

# --sim: the doctor starts a simulated bench of its own and checks it (its smoke test); a fresh
# database that is not made yet is no fault.
p = subprocess.run([hilbench, "doctor", "--sim", "--db", os.path.join(work, "fresh", "new.db"),
                    "--runs", os.path.join(work, "runs")], capture_output=True, text=True, env=env,
                   timeout=120)
check(p.returncode == 0 and "not made yet" in p.stdout and "magnetometer /dev/pts/" in p.stdout,
      f"doctor --sim: rc {p.returncode}, {p.stdout.strip().splitlines()[-1] if p.stdout else p.stderr}")
check(subprocess.run([hilbench, "doctor"], capture_output=True, env=env).returncode == 2,
      "doctor with neither --station-config nor --sim: a usage error (2)")
check.end()
