#!/usr/bin/env python3
"""The table never moves unattended and one process owns a bench (issue 31), on the hardware path:
the simulated table and sensors as separate processes (`hilbench sim bench`), the runs and the
manual commands as an operator starts them.

1. `turntable status` beside a run spinning the roll axis at 90 deg/s writes nothing: the run's
   watchdog (1000 ms) stays armed, so when the run is then killed (SIGKILL) the controller stops
   the table by itself within ~1 s.
   A run frozen for 3 s (SIGSTOP) is stopped by the watchdog and names that fault, not a lost link.
2. SIGHUP (a closed terminal) mid-spin: the run stops the table, ends ABORTED naming SIGHUP, its
   manifest and database row say so, and the controller is handed back.
3. A second run on the same bench, a manual rate command and a raw Modbus write (mbpoll, as another
   machine would) are refused while a run owns the bench; that run still PASSes.

usage: bench_owner.py HILBENCH PROFILES_DIR OWNER_SPIN_PROFILE WORKDIR"""
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time

import simbench

hilbench, profiles_dir, spin, work = sys.argv[1:5]
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
env = dict(os.environ, HILBENCH_LOCK_DIR=os.path.join(work, "locks"))
check = simbench.Checks()
station = os.path.join(work, "bench.station.yaml")
bench = simbench.start(hilbench, station, env=env)
uri = re.search(r"^turntable:\s*(\S+)", open(station).read(), re.M).group(1)
port = int(re.search(r":(\d+)", uri.split("//", 1)[1]).group(1))


def hb(*args, timeout=120):
    return subprocess.run([hilbench, *args], capture_output=True, text=True, timeout=timeout, env=env)


def status():
    p = hb("turntable", "--connect", uri, "status")
    if p.returncode != 0:
        return None, p.stdout + p.stderr
    roll = next(l for l in p.stdout.splitlines() if l.startswith("roll "))
    return float(roll.split()[2]), p.stdout


def start_run(profile, name, db):
    out = os.path.join(work, name)
    p = subprocess.Popen([hilbench, "run", profile, "--station-config", station, "--yes", "--out", out,
                          "--db", db, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    return p, out


def wait_spinning(p, what):
    end = time.monotonic() + 240
    while time.monotonic() < end and p.poll() is None:
        rate, text = status()
        if rate is not None and abs(rate - 90) < 1:
            return text
        time.sleep(0.2)
    check(False, f"{what}: the roll axis reached 90 deg/s ({p.poll()})")
    return ""


def wait_rest(seconds):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        rate, text = status()
        if rate == 0:
            return time.monotonic() - t0, text
        time.sleep(0.05)
    return None, status()[1]


try:
    # 1. status beside a spinning run, then the run killed.
    a, a_dir = start_run(spin, "killed", "")
    text = wait_spinning(a, "run A")
    check("watchdog 1000 ms" in text and "controlled by a client" in text,
          "status beside a run shows its watchdog armed and the controller owned: "
          + text.splitlines()[0] if text else "status")
    for _ in range(5):  # a few more reads: none may change a register
        status()
    text = status()[1]
    check("watchdog 1000 ms" in text, "after six status calls the run's watchdog is still 1000 ms")
    a.send_signal(signal.SIGKILL)
    a.wait()
    took, text = wait_rest(5)
    check(took is not None and took < 2.5,
          f"killed mid-spin: the controller stopped the roll axis by its watchdog in {took} s")
    check("watchdog" in text, "the watchdog fault is latched: " + " | ".join(text.splitlines()[:3]))
    r = hb("turntable", "--connect", uri, "reset")
    check(r.returncode == 0, "reset after the watchdog fault: " + r.stderr.strip())

    # 1b. A run frozen for 3 s (SIGSTOP, as a starved or swapped process): the controller's
    # watchdog stops the table; the run, thawed, names that fault as the cause, not a lost link.
    f, f_dir = start_run(spin, "frozen", "")
    wait_spinning(f, "run F")
    f.send_signal(signal.SIGSTOP)
    time.sleep(3)
    f.send_signal(signal.SIGCONT)
    try:
        f.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        f.kill()
        f.communicate()
    man = json.load(open(os.path.join(f_dir, "manifest.json")))
    check(man.get("outcome") == "ABORTED" and "watchdog" in man.get("reason", "")
          and "link lost" not in man.get("reason", ""),
          f"frozen 3 s: the cause is the watchdog fault: {man.get('outcome')}: {man.get('reason')}")
    r = hb("turntable", "--connect", uri, "reset")
    check(r.returncode == 0, "reset after the frozen run: " + r.stderr.strip())

    # 2. SIGHUP mid-spin.
    db = os.path.join(work, "records.db")
    h, h_dir = start_run(spin, "hungup", db)
    wait_spinning(h, "run H")
    h.send_signal(signal.SIGHUP)
    try:
        out, err = h.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        h.kill()
        out, err = h.communicate()
    check(h.returncode == 2, f"SIGHUP: exit 2 (ABORTED), got {h.returncode}: {err.strip()[-300:]}")
    took, text = wait_rest(1)
    check(took is not None, "SIGHUP: the table at rest when the run has ended")
    man = json.load(open(os.path.join(h_dir, "manifest.json")))
    check(man.get("outcome") == "ABORTED" and "SIGHUP" in man.get("reason", ""),
          f"SIGHUP: manifest {man.get('outcome')}: {man.get('reason')}")
    rows = sqlite3.connect(db).execute("SELECT outcome, reason FROM runs").fetchall()
    check(len(rows) == 1 and rows[0][0] == "ABORTED" and "SIGHUP" in rows[0][1],
          f"SIGHUP: the database row {rows}")
    check("LOCAL" in text and "watchdog off" in text and "controlled by" not in text,
          "SIGHUP: the controller handed back (local, watchdog off): " + text.splitlines()[0])

    # 3. One owner: a second run, a manual command and a raw write refused; the first PASSes.
    g, g_dir = start_run(os.path.join(profiles_dir, "short.yaml"), "owner", "")
    end = time.monotonic() + 120
    while time.monotonic() < end and g.poll() is None and "controlled by" not in (status()[1] or ""):
        time.sleep(0.1)
    b = subprocess.run([hilbench, "run", os.path.join(profiles_dir, "short.yaml"), "--station-config",
                        station, "--yes", "--out", os.path.join(work, "second"), "--db", ""],
                       capture_output=True, text=True, timeout=60, env=env)
    check(b.returncode == 2 and f"in use by PID {g.pid}" in b.stderr and "nothing was opened" in b.stderr,
          "a second run is refused naming the holder: " + b.stderr.strip()[:300])
    check(not os.path.exists(os.path.join(work, "second")), "the refused run made no folder")
    m = hb("turntable", "--connect", uri, "rate", "--axis", "yaw", "--rate", "10", "--for", "1")
    check(m.returncode != 0 and f"in use by PID {g.pid}" in m.stderr,
          "a manual rate command is refused naming the holder: " + m.stderr.strip()[:200])
    raw = subprocess.run(["mbpoll", "-m", "tcp", "-p", str(port), "-0", "-1", "-t", "4", "-r", "1",
                          "127.0.0.1", "0"], capture_output=True, text=True, timeout=30)
    check(raw.returncode != 0 and "busy" in (raw.stdout + raw.stderr).lower(),
          "another client's write of the watchdog register: exception 06 (busy): "
          + (raw.stdout + raw.stderr).strip().splitlines()[-1])
    out, err = g.communicate(timeout=600)
    res = json.load(open(os.path.join(g_dir, "results.json")))
    check(g.returncode == 0 and res.get("verdict") == "PASS",
          f"the owning run ended as it would have: {res.get('verdict')} {res.get('reason')}")
finally:
    simbench.stop(bench)
check.end()
