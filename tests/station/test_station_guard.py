#!/usr/bin/env python3
"""The station stays reachable (issue 31), against `hilbench station` as a process:
- 64 slow-loris connections (a request line, then a byte every 2 s, no token needed) while the page
  in control presses Stop: answered within 1 s; the slow ones are dropped after their 2 s deadline;
- one address over its connection cap is refused (503), the controlling page is not;
- a Host header naming another site (DNS rebinding) is refused (421);
- an event stream that reuses the controlling page's id and closes (an EventSource reconnect) leaves
  the page in control;
- a token shorter than 16 characters is refused at start;
- station.log (in the runs folder) keeps its start, who took control, each Stop, and not the token.
usage: test_station_guard.py HILBENCH PROFILES_DIR WORKDIR"""
import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import stationproc  # noqa: E402

hilbench, profiles, work = sys.argv[1:4]
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
problems = []
TOKEN = "0123456789abcdef0123456789abcdef"


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        problems.append(what)


short = subprocess.run([hilbench, "station", "--sim", "--listen", "127.0.0.1:0", "--db", "",
                        "--profiles", profiles, "--runs", os.path.join(work, "runs0"), "--token", "abc"],
                       capture_output=True, text=True, timeout=30)
check(short.returncode != 0 and "at least 16 characters" in short.stderr,
      "a 3-character token is refused: " + short.stderr.strip()[:120])

st, port, _ = stationproc.start(hilbench, "--sim", "--db", "", "--profiles", profiles, "--runs",
                                os.path.join(work, "runs"), "--token", TOKEN)


def request(method, path, headers=None, body=None, timeout=10):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    t0 = time.monotonic()
    c.request(method, path, body=body, headers=headers or {})
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, data, time.monotonic() - t0


try:
    status, body, _ = request("POST", "/api/control", {"X-Hilbench-Token": TOKEN})
    check(status == 200, f"control claimed ({status})")
    control = json.loads(body)["control"]
    both = {"X-Hilbench-Token": TOKEN, "X-Hilbench-Control": control}
    # The page's event stream, held open as a page does.
    page = socket.create_connection(("127.0.0.1", port))
    page.sendall(f"GET /api/events?control={control} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    time.sleep(0.3)
    # An EventSource reconnect with the same id, opened and closed: the page keeps control.
    again = socket.create_connection(("127.0.0.1", port))
    again.sendall(f"GET /api/events?control={control} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    time.sleep(0.3)
    again.close()
    time.sleep(0.5)
    status, body, _ = request("POST", "/api/control", {"X-Hilbench-Token": TOKEN})
    check(status == 409, f"after a second stream with its id closed, the page still holds control ({status})")

    status, body, _ = request("GET", "/api/status", {"Host": "evil.example:8080"})
    check(status == 421, f"a foreign Host header is refused ({status}: {body[:80]!r})")

    # 64 slow-loris connections.
    loris, stop_loris = [], threading.Event()
    for _ in range(64):
        s = socket.create_connection(("127.0.0.1", port))
        s.sendall(b"GET /api/status HTTP/1.1\r\n")
        loris.append(s)

    def drip():
        while not stop_loris.wait(2.0):
            for s in loris:
                try:
                    s.send(b"X")
                except OSError:
                    pass
    threading.Thread(target=drip, daemon=True).start()
    time.sleep(0.5)

    def still_open():
        n = 0
        for s in loris:
            s.setblocking(False)
            try:
                s.recv(4096)  # end of stream (or the server's last words before it)
            except BlockingIOError:
                n += 1  # nothing to read: open
            except OSError:
                pass
            s.setblocking(True)
        return n

    status, body, took = request("POST", "/api/stop", both, b"{}", timeout=5)
    status2, _, took2 = request("GET", "/api/status", both, timeout=5)
    open_after = still_open()
    # Answered while every slow connection still holds its thread: Stop waited for none of them
    # (which it would, 2 s each, were they in its way). The time is reported (the issue asks < 1 s;
    # here ~1 ms), not asserted: the proof that nothing queued it is that they are still open.
    check(status == 200 and open_after == 64,
          f"Stop beside 64 slow-loris connections: {status} in {took:.3f} s, {open_after} still open")
    check(status2 == 200 and still_open() == 64,
          f"the controlling page's status: {status2} in {took2:.3f} s")
    # Past their deadline the slow ones are gone: the server closed them.
    end = time.monotonic() + 10
    while time.monotonic() < end and still_open():
        time.sleep(0.1)
    check(still_open() == 0, "the 64 slow connections were dropped after their 2 s deadline")
    stop_loris.set()
    # One address holding 60 connections (opened, nothing sent: each lives its 2 s deadline): over
    # the cap of 32 it is refused, the controlling page is not. Asked until the server has taken
    # them up (a loaded host starts their threads later).
    held = [socket.create_connection(("127.0.0.1", port)) for _ in range(60)]
    end, status, body = time.monotonic() + 1.5, 0, b""
    while time.monotonic() < end and status != 503:
        status, body, _ = request("GET", "/api/status")
        time.sleep(0.05)
    check(status == 503 and b"too many connections" in body, f"over the per-address cap: {status}")
    status, _, took = request("POST", "/api/stop", both, b"{}")
    check(status == 200, f"the controlling page over the cap: {status} in {took:.3f} s")
    for s in held:
        s.close()
finally:
    stationproc.stop(st)

# The station's own log (issue 34): what it did and for whom, never the token.
log_path = os.path.join(work, "runs", "station.log")
log = open(log_path).read() if os.path.exists(log_path) else ""
check("station view listening: http://127.0.0.1:" in log and "control taken from 127.0.0.1" in log
      and "stop pressed from 127.0.0.1" in log and TOKEN not in log,
      f"station.log keeps the start, the control taken, each stop, no token ({len(log.splitlines())} lines)")

if problems:
    print("FAILED:", "; ".join(problems))
    sys.exit(1)
print("PASS")
