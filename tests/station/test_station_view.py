#!/usr/bin/python3
"""The station view in a real browser (Debian's chromium through chromium-driver and selenium;
Debian's python3 for its python3-selenium).

Starts `hilbench station --sim` on a free port and drives its page as an operator would: a serial
typed like a barcode scanner (characters, then Enter), live progress and samples, the verdict
banner and its report; a second browser that may only watch; a request without the token refused;
a serial holding markup shown as text; a run stopped with the Stop button ending ABORTED with its
files and database row; then the hardware path against `hilbench sim bench`: the motion dialog,
Cancel moving nothing and Move moving. Screenshots go to --out. Prints the page's event latency (not asserted:
tests never fail on timing).
"""
import argparse
import json
import os
import signal
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys

OUTCOMES = {"PASS", "MARGINAL", "FAIL", "ERROR", "ABORTED"}


def fail(msg):
    print("FAIL: " + msg, flush=True)
    sys.exit(1)


def wait_for(what, fn, timeout_s):
    """Polls fn until it returns something true; the deadline is generous (a loaded machine)."""
    t_end = time.monotonic() + timeout_s
    while True:
        try:
            v = fn()
            if v:
                return v
        except Exception:  # an element not there yet
            pass
        if time.monotonic() > t_end:
            fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.1)


def browser(user_dir):
    o = webdriver.ChromeOptions()
    o.binary_location = "/usr/bin/chromium"
    # Headless as root needs --no-sandbox; the network flags keep Chromium off the closed internet.
    for a in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--disable-quic", "--no-first-run", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--window-size=1280,1900",
              f"--user-data-dir={user_dir}"]:
        o.add_argument(a)
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # the console, for get_log
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=o)


def text(d, css_id):
    return d.find_element(By.ID, css_id).text


def request(url, method="GET", body=None, headers=None):
    req = urllib.request.Request(url, method=method, data=body, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def start_station(hilbench, log, mode_args, runs, db):
    """Starts `hilbench station` on a free port; returns the process, its address and token."""
    st = subprocess.Popen([hilbench, "station", "--listen", "127.0.0.1:0", "--runs", runs, "--db", db]
                          + mode_args, stdout=subprocess.PIPE, stderr=log, text=True)
    url = token = None
    while url is None or token is None:
        line = st.stdout.readline()
        if not line:
            fail("the station exited before it listened (see station.log)")
        log.write(line)
        if line.startswith("listening: "):
            url = line.split(" ", 1)[1].strip()
        elif line.startswith("token: "):
            token = line.split(" ", 1)[1].strip()
    return st, url, token


def controlling_page(url, token, user_dir, drivers, profile, serial):
    """A browser given the token, in control, starting `profile` for `serial` as a scanner would
    (the serial's keys, then Enter)."""
    d = browser(user_dir)
    drivers.append(d)
    d.get(url + "?token=" + token)
    wait_for("control", lambda: text(d, "control-state") == "in control", 30)
    d.find_element(By.ID, "profile").send_keys(profile)
    d.find_element(By.ID, "unit").send_keys(serial + Keys.ENTER)
    return d


def stop_station(st, log):
    st.send_signal(signal.SIGINT)
    try:
        rc = st.wait(timeout=60)
    except subprocess.TimeoutExpired:
        st.kill()
        fail("the station did not stop on SIGINT within 60 s")
    log.write(st.stdout.read())
    if rc != 0:
        fail(f"the station exited {rc} on SIGINT")


def hardware_confirmation(hilbench, out, tmp, log):
    """The hardware path against `hilbench sim bench` (the simulated bench on the host's clock,
    as hardware): motion waits for the page's dialog; Cancel moves nothing, Move moves."""
    station_file = os.path.join(tmp, "sim-bench.yaml")
    bench = subprocess.Popen([hilbench, "sim", "bench", "--write-station", station_file],
                             stdout=subprocess.PIPE, stderr=log, text=True)
    drivers = []
    st = None
    try:
        if "station file" not in bench.stdout.readline() + bench.stdout.readline():
            fail("hilbench sim bench did not start")
        runs = os.path.join(tmp, "hw-runs")
        st, url, token = start_station(hilbench, log, ["--station-config", station_file], runs, "")
        # The unit's own serial (sim bench's unit reports it): a typed one that differs is refused.
        d = controlling_page(url, token, os.path.join(tmp, "chrome-hw"), drivers, "short",
                             "2300R-00417")
        wait_for("the motion dialog",
                 lambda: d.find_element(By.ID, "confirm").get_attribute("open") is not None, 60)
        question = text(d, "confirm-text")
        if "modbus-tcp://127.0.0.1" not in question or "'short'" not in question:
            fail(f"the motion dialog asks {question!r}")
        d.save_screenshot(os.path.join(out, "station_confirm.png"))
        d.find_element(By.ID, "confirm-no").click()
        wait_for("ABORTED", lambda: text(d, "verdict") == "ABORTED", 60)
        if "motion not confirmed" not in text(d, "reason"):
            fail(f"Cancel ended with {text(d, 'reason')!r}")
        first = json.loads(request(url + "api/status")[1])["run"]
        # Again, and this time Move: the table homes and steps; Stop ends it. The verdict emptied
        # the serial field for the next scan: the same unit is scanned again.
        if d.find_element(By.ID, "unit").get_attribute("value") != "":
            fail("the serial field was not emptied at the verdict")
        d.find_element(By.ID, "unit").send_keys("2300R-00417" + Keys.ENTER)
        wait_for("the motion dialog again",
                 lambda: d.find_element(By.ID, "confirm").get_attribute("open") is not None, 60)
        d.find_element(By.ID, "confirm-yes").click()
        wait_for("a step on the hardware path", lambda: text(d, "progress").startswith("step "), 60)
        d.find_element(By.ID, "stop").click()
        wait_for("ABORTED", lambda: text(d, "verdict") == "ABORTED", 60)
        second = json.loads(request(url + "api/status")[1])
        if "stopped from the station view" not in second["reason"] or second["run"] == first:
            fail(f"the moved run ended {second}")
        polls = open(os.path.join(runs, first, "table.csv")).read().splitlines()
        moved = open(os.path.join(runs, second["run"], "table.csv")).read().splitlines()
        # Moved: polled rows, as many as the host's pace gave before Stop (8 beside a loaded run).
        if len(polls) > 1 or len(moved) < 2:
            fail(f"table.csv: {len(polls)} lines after Cancel, {len(moved)} after Move")
        print(f"hardware path: Cancel -> ABORTED, table.csv empty; Move -> {len(moved) - 1} table "
              f"rows, Stop -> ABORTED", flush=True)
    finally:
        for dr in drivers:
            dr.quit()
        if st:
            stop_station(st, log)
        bench.send_signal(signal.SIGINT)
        bench.wait(timeout=30)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hilbench", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="station-view-")
    runs = os.path.join(tmp, "runs")
    db = os.path.join(runs, "hilbench.db")
    log = open(os.path.join(args.out, "station.log"), "w")
    st, url, token = start_station(args.hilbench, log, ["--sim", "--time-scale", "2", "--station",
                                                        "view-test"], runs, db)
    drivers = []
    try:
        print(f"station at {url}", flush=True)
        status = lambda: json.loads(request(url + "api/status")[1])
        if status()["state"] != "idle" or status()["verdict"] is not None:
            fail(f"a new station is not idle: {status()}")
        # Each event stream holds a server thread: past 24 a new one is refused, and requests
        # still get through; closed streams free their places.
        streams = [urllib.request.urlopen(url + "api/events", timeout=10) for _ in range(24)]
        code, _ = request(url + "api/events")
        if code != 503 or request(url + "api/status")[0] != 200:
            fail(f"the 25th event stream answered {code}")
        for r in streams:
            r.close()
        wait_for("the streams' places freed",
                 lambda: (r := urllib.request.urlopen(url + "api/events", timeout=10)).status == 200
                 and (r.close() or True), 30)

        # --- the controlling browser: a serial scanned (keys, then Enter), a run to its verdict
        a = controlling_page(url, token, os.path.join(tmp, "chrome-a"), drivers, "short", "HB-0001")
        wait_for("the RUNNING banner", lambda: text(a, "verdict") == "RUNNING", 30)
        wait_for("progress", lambda: text(a, "progress").startswith("step "), 60)
        samples = wait_for("300 live samples",
                           lambda: (n := a.execute_script("return window.hilbenchView.samples")) >= 300 and n,
                           120)
        a.save_screenshot(os.path.join(args.out, "station_running.png"))
        print(f"live: {samples} samples on the page mid-run, progress '{text(a, 'progress')}'",
              flush=True)
        if text(a, "roll") == "–":
            fail("the table's angles are not shown while it runs")

        # --- a second browser, even with the token, only watches; a request without it is refused
        b = browser(os.path.join(tmp, "chrome-b"))
        drivers.append(b)
        b.get(url + "?token=" + token)
        wait_for("read-only", lambda: "read-only" in text(b, "control-state"), 30)
        if b.find_element(By.ID, "start").is_enabled() or b.find_element(By.ID, "stop").is_enabled():
            fail("the second browser may press Start or Stop")
        wait_for("the second browser's live samples",
                 lambda: b.execute_script("return window.hilbenchView.samples") > 0, 60)
        code, body = request(url + "api/stop", "POST", b"{}", {"Content-Type": "application/json"})
        if code != 403:
            fail(f"a stop without the token answered {code}: {body!r}")
        code, _ = request(url + "api/start", "POST",
                          json.dumps({"unit": "X", "profile": "short"}).encode(),
                          {"X-Hilbench-Token": token})
        if code != 409:
            fail(f"a start with the token but without the page's control answered {code}")
        code, _ = request(url + "runs/../../etc/passwd")
        if code == 200:
            fail("a path outside the run folders was served")
        # The watcher goes away (mid-run unless the machine was very slow to start it): the run
        # goes on to its verdict.
        print(f"second browser read-only, leaving while the station is {status()['state']}",
              flush=True)
        b.quit()
        drivers.remove(b)

        verdict = wait_for("the verdict", lambda: (v := text(a, "verdict")) in OUTCOMES and v, 600)
        a.save_screenshot(os.path.join(args.out, "station_verdict.png"))
        s = status()
        if s["state"] != "done" or s["verdict"] != verdict or s["unit"] != "HB-0001":
            fail(f"/api/status {s} does not match the banner's {verdict}")
        rows = a.find_elements(By.CSS_SELECTOR, "#measurements tbody tr")
        if len(rows) < 4:
            fail(f"{len(rows)} measurements on the page, the short profile has more")
        link = wait_for("the report link", lambda: a.find_element(By.ID, "report").get_attribute("href"), 120)
        code, page = request(link)
        if code != 200 or b"<html" not in page[:400].lower():
            fail(f"the report link {link} answered {code}")
        lat = a.execute_script("return window.hilbenchView.latencies")
        print(f"run 1: {verdict} ({s['reason']}), {len(rows)} measurements, report {link}", flush=True)
        if lat:
            lat = sorted(lat)
            print(f"event latency, oldest sample of an event received -> page: n={len(lat)} mean {statistics.mean(lat):.1f} ms, "
                  f"p95 {lat[int(0.95 * (len(lat) - 1))]:.1f} ms, max {lat[-1]:.1f} ms", flush=True)

        # --- markup in a serial is text; Stop really stops: ABORTED, files and row kept
        evil = "<script>pwned=1</script><img src=x onerror=pwned=2>"  # within the 64 of a serial
        unit = a.find_element(By.ID, "unit")
        unit.clear()
        a.find_element(By.ID, "profile").send_keys("acceptance")
        unit.send_keys(evil)
        a.find_element(By.ID, "start").click()
        wait_for("the second run", lambda: text(a, "verdict") == "RUNNING", 30)
        wait_for("step 3", lambda: (p := text(a, "progress")).startswith("step ") and
                 int(p.split()[1].split("/")[0]) >= 3, 300)
        if evil not in text(a, "banner-unit"):
            fail(f"the serial is not shown as text: {text(a, 'banner-unit')!r}")
        a.find_element(By.ID, "stop").click()
        wait_for("ABORTED", lambda: text(a, "verdict") == "ABORTED", 120)
        a.save_screenshot(os.path.join(args.out, "station_aborted.png"))
        if a.execute_script("return window.pwned") is not None:
            fail("markup in the serial ran in the page")
        s = status()
        if s["verdict"] != "ABORTED" or "station view" not in s["reason"]:
            fail(f"the stopped run's status: {s}")
        run_dir = os.path.join(runs, s["run"])
        man = json.load(open(os.path.join(run_dir, "manifest.json")))
        if man.get("outcome") != "ABORTED" or man.get("unit") != evil:
            fail(f"the stopped run's manifest: outcome {man.get('outcome')}, unit {man.get('unit')!r}")
        mags = [os.path.join(dp, f) for dp, _, fs in os.walk(run_dir) for f in fs if f == "mag.csv"]
        if not mags or os.path.getsize(mags[0]) < 1000:
            fail(f"the stopped run kept no samples: {mags}")
        con = sqlite3.connect(db)
        got = con.execute("SELECT outcome, unit FROM runs ORDER BY id").fetchall()
        con.close()
        if got != [(verdict, "HB-0001"), ("ABORTED", evil)]:
            fail(f"database rows: {got}")
        print(f"run 2: stopped at '{text(a, 'progress')}': ABORTED, {os.path.getsize(mags[0])} bytes "
              f"of mag.csv kept, database rows {len(got)}", flush=True)

        # --- the controlling page closes: another page with the token takes control, and sees
        # the last verdict kept
        a.quit()
        drivers.remove(a)
        c = browser(os.path.join(tmp, "chrome-c"))
        drivers.append(c)
        c.get(url + "?token=" + token)
        wait_for("control passing to a new page", lambda: text(c, "control-state") == "in control", 30)
        if text(c, "verdict") != "ABORTED" or evil not in text(c, "banner-unit"):
            fail(f"a new page shows {text(c, 'verdict')!r} for {text(c, 'banner-unit')!r}")
        wait_for("the recent runs", lambda: len(c.find_elements(By.CSS_SELECTOR, "#runs tbody tr")) == 2, 30)
    finally:
        for d in drivers:
            d.quit()
        stop_station(st, log)
    hardware_confirmation(args.hilbench, args.out, tmp, log)
    log.close()
    print("PASS", flush=True)


if __name__ == "__main__":
    main()
