#!/usr/bin/env python3
"""A PostgreSQL server that hangs holds nothing up (issue 31), against `hilbench` as a process and a
server that speaks the protocol's start and then goes silent, as a frozen host or a network gone
quiet does (libpq's own calls would wait on it forever):
- a run whose database accepts the connection and never answers a statement ends with its verdict,
  its record in the outbox, the warning naming the hang; one whose server never finishes the
  connection's start likewise (libpq's connect_timeout);
- the station view with such a database answers /api/runs and /api/status at once (40 pages at a
  time) while its refresher waits on the server.
The times are printed, not asserted: what proves it is that the run ended and the pages answered.
usage: test_hung_db.py HILBENCH PROFILE PROFILES_DIR WORKDIR"""
import glob
import http.client
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "station"))
import stationproc  # noqa: E402

hilbench, profile, profiles, work = sys.argv[1:5]
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
problems = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        problems.append(what)


def recv_exact(c, n):
    b = b""
    while len(b) < n:
        got = c.recv(n - len(b))
        if not got:
            raise ConnectionError("closed")
        b += got
    return b


class SilentServer:
    """Listens on 127.0.0.1. answer_startup: completes the protocol's start (SSL refused,
    AuthenticationOk, ReadyForQuery) and then reads every query without an answer; otherwise it
    accepts and never says a word."""

    def __init__(self, answer_startup):
        self.answer_startup = answer_startup
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(64)
        self.port = self.sock.getsockname()[1]
        self.held = []
        self.queries = 0
        threading.Thread(target=self.serve, daemon=True).start()

    def serve(self):
        while True:
            c, _ = self.sock.accept()
            self.held.append(c)  # never closed: the client must give up by itself
            threading.Thread(target=self.talk, args=(c,), daemon=True).start()

    def talk(self, c):
        if not self.answer_startup:
            return
        try:
            while True:  # SSLRequest / GSSENCRequest: "N", then the StartupMessage
                n = struct.unpack("!I", recv_exact(c, 4))[0]
                body = recv_exact(c, n - 4)
                code = struct.unpack("!I", body[:4])[0]
                if code in (80877103, 80877104):
                    c.sendall(b"N")
                    continue
                break
            c.sendall(b"R" + struct.pack("!II", 8, 0))  # AuthenticationOk
            for k, v in (("server_version", "15.0"), ("client_encoding", "UTF8")):
                p = k.encode() + b"\0" + v.encode() + b"\0"
                c.sendall(b"S" + struct.pack("!I", 4 + len(p)) + p)
            c.sendall(b"K" + struct.pack("!III", 12, 4242, 1))  # BackendKeyData
            c.sendall(b"Z" + struct.pack("!I", 5) + b"I")  # ReadyForQuery
            while True:  # queries: read, never answered
                recv_exact(c, 1)
                n = struct.unpack("!I", recv_exact(c, 4))[0]
                recv_exact(c, n - 4)
                self.queries += 1
        except (ConnectionError, OSError):
            pass


def uri(server):
    return f"postgresql://hilbench@127.0.0.1:{server.port}/hilbench?connect_timeout=2"


env = dict(os.environ)
env.pop("HILBENCH_OUTBOX", None)


def run_against(server, name, said):
    outbox = os.path.join(work, name, "outbox")
    e = dict(env, HILBENCH_OUTBOX=outbox, XDG_DATA_HOME=os.path.join(work, name, "xdg"))
    t0 = time.monotonic()
    try:
        p = subprocess.run([hilbench, "run", "--sim", profile, "--seed", "7", "--quiet",
                            "--out", os.path.join(work, name, "run"), "--db", uri(server)],
                           capture_output=True, text=True, env=e, timeout=300)
    except subprocess.TimeoutExpired:
        check(False, f"{name}: the run ended (it hung past 300 s)")
        return
    took = time.monotonic() - t0
    warn = [l for l in p.stderr.splitlines() if "not in the results database" in l]
    check(p.returncode in (0, 1) and warn and said in warn[0],
          f"{name}: the run ended in {took:.1f} s with its verdict (rc {p.returncode}), the "
          f"warning: {(warn or [p.stderr.strip()[-300:]])[0][:260]}")
    kept = glob.glob(os.path.join(outbox, "*.json"))
    man = json.load(open(os.path.join(work, name, "run", "manifest.json")))
    check(len(kept) == 1 and json.load(open(kept[0]))["record"]["run_uuid"] == man["run_uuid"],
          f"{name}: the record waits in the outbox ({len(kept)} file)")


after_start = SilentServer(answer_startup=True)
run_against(after_start, "silent_after_start", "no reply in 2 s")
check(after_start.queries >= 1, f"the silent server got the client's first statement ({after_start.queries})")
run_against(SilentServer(answer_startup=False), "silent_at_start", "timeout expired")

# The station view beside a hung database.
st, port, said = stationproc.start(hilbench, "--sim", "--db", uri(after_start), "--profiles",
                                   profiles, "--runs", os.path.join(work, "station_runs"), env=env)
try:
    # Its refresher asks the hung server first (the station's first list of runs).
    end = time.monotonic() + 60
    while time.monotonic() < end and after_start.queries < 3:
        time.sleep(0.05)
    results = []

    def page(path):
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        t0 = time.monotonic()
        c.request("GET", path)
        r = c.getresponse()
        body = r.read()
        results.append((path, r.status, time.monotonic() - t0, body))
        c.close()

    threads = [threading.Thread(target=page, args=("/api/runs" if i % 2 else "/api/status",))
               for i in range(40)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ok = [r for r in results if r[1] == 200]
    slowest = max(r[2] for r in results)
    runs = [json.loads(r[3]) for r in results if r[0] == "/api/runs" and r[1] == 200]
    check(len(ok) == 40 and all(r == [] for r in runs),
          f"40 pages beside a hung database: {len(ok)} answered 200, the slowest in {slowest:.3f} s "
          f"(the runs list empty: nothing from the database yet)")
    end = time.monotonic() + 30
    while time.monotonic() < end and not any("no reply in 2 s" in l for l in said):
        time.sleep(0.1)
    check(any("no reply in 2 s" in l for l in said),
          "the station says why it lists no runs: " +
          next((l.strip() for l in said if "recent runs" in l), "nothing")[:200])
finally:
    check(stationproc.stop(st), "the station stops at SIGTERM beside a hung database")

if problems:
    print(f"{len(problems)} problem(s)")
    sys.exit(1)
print("all checks passed")
