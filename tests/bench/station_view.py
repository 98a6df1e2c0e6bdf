#!/usr/bin/python3
"""The station view's cost: the station's CPU with 0 and with 4 viewers, and the page's latency.

Starts `hilbench station --sim --time-scale 1` (the acceptance profile at its real rates: 154 Hz
magnetometer, 25 Hz table polls), starts a run through the API, and counts the station process's
CPU time (utime + stime, /proc/PID/stat) over the same window of the run (for WINDOW_S
wall seconds, 8 s after the start), first with no page open, then with 4 pages (4 tabs of one headless Chromium, each
with its own event stream). The difference is what watching costs, but the run's own CPU
varies by more from run to run; the threads that serve the pages are also counted apart (by
their names). Latency: each page's
`hilbenchView.latencies` (a live event's age when it arrives: from the receipt by the station of the
oldest sample in it to the page's handler, both on this machine's clock).

  /usr/bin/python3 tests/bench/station_view.py build/bin/hilbench [WINDOW_S [REPEATS]]
"""
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "station"))
from test_station_view import browser, request  # noqa: E402

HZ = os.sysconf("SC_CLK_TCK")


def cpu_s(pid):
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / HZ


def viewer_cpu_s(pid):
    """CPU of the threads that serve the pages: the event streams ("station viewer") and the
    50 ms flush ("station ticker"); the rest of the process is the run and its simulated world."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = open(f"/proc/{pid}/task/{tid}/stat").read()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        if name.startswith("station "):
            f = stat.rsplit(")", 1)[1].split()
            total += int(f[11]) + int(f[12])
    return total / HZ


def case(hilbench, viewers, window_s):
    tmp = tempfile.mkdtemp(prefix="station-bench-")
    st = subprocess.Popen([hilbench, "station", "--sim", "--listen", "127.0.0.1:0", "--runs",
                           tmp + "/runs", "--db", "", "--time-scale", "1"],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = st.stdout.readline().split(" ", 1)[1].strip()
    token = st.stdout.readline().split(" ", 1)[1].strip()
    d = None
    try:
        if viewers:
            d = browser(tmp + "/chrome")
            d.get(url)
            for _ in range(viewers - 1):
                d.execute_script("window.open(arguments[0])", url)
        time.sleep(2)
        request(url + "api/start", "POST", json.dumps({"unit": "BENCH", "profile": "acceptance"}).encode(),
                {"X-Hilbench-Token": token, "Content-Type": "application/json"})
        time.sleep(8)  # connect, home and the first steps: the window is inside the steps
        c0, v0, w0 = cpu_s(st.pid), viewer_cpu_s(st.pid), time.monotonic()
        time.sleep(window_s)
        c1, v1, w1 = cpu_s(st.pid), viewer_cpu_s(st.pid), time.monotonic()
        lat = []
        if d:
            for h in d.window_handles:
                d.switch_to.window(h)
                lat += d.execute_script("return window.hilbenchView.latencies")
        request(url + "api/stop", "POST", b"{}", {"X-Hilbench-Token": token})
        return (c1 - c0) / (w1 - w0), (v1 - v0) / (w1 - w0), lat
    finally:
        if d:
            d.quit()
        st.send_signal(signal.SIGINT)
        st.wait(timeout=60)


def main():
    hilbench = sys.argv[1]
    window_s = float(sys.argv[2]) if len(sys.argv) > 2 else 30
    reps = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    print(f"station CPU over {window_s:.0f} s of the acceptance profile at 1x real time, "
          f"{reps} runs a case, alternating")
    cpu = {0: [], 4: []}
    serving = []
    lat = []
    for _ in range(reps):
        for viewers in (0, 4):
            c, v, l = case(hilbench, viewers, window_s)
            cpu[viewers].append(100 * c)
            if viewers:
                serving.append(100 * v)
            lat += l
            print(f"  {viewers} viewers: {100 * c:.2f} % of one core, of it serving the pages "
                  f"{100 * v:.3f} %", flush=True)
    m0, m4 = statistics.median(cpu[0]), statistics.median(cpu[4])
    print(f"median: 0 viewers {m0:.2f} % ({min(cpu[0]):.2f}-{max(cpu[0]):.2f}), 4 viewers {m4:.2f} % "
          f"({min(cpu[4]):.2f}-{max(cpu[4]):.2f}): {m4 - m0:+.2f} points of one core")
    print(f"the threads serving 4 pages: median {statistics.median(serving):.3f} % of one core "
          f"({min(serving):.3f}-{max(serving):.3f})")
    if lat:
        lat.sort()
        print(f"latency, oldest sample of an event received -> page, 4 pages: n={len(lat)} mean {statistics.mean(lat):.1f} ms, "
              f"median {lat[len(lat) // 2]:.1f} ms, p95 {lat[int(0.95 * (len(lat) - 1))]:.1f} ms, "
              f"max {lat[-1]:.1f} ms")


if __name__ == "__main__":
    main()
