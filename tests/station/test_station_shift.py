#!/usr/bin/python3
"""A shift of units at the station, in a real browser (Debian's chromium through chromium-driver
and selenium), as an operator with a barcode scanner works: no mouse between scans.

1. One unit at a time (`hilbench station --sim`, paced at 2x so that a run lasts long enough to
   scan into): a scan (the serial's keys, then Enter) starts a run; a scan during the run is refused
   with a word and never reaches the serial; at the verdict the field is empty and has the focus,
   so the next scan, typed into whatever has the focus, starts the next unit under its own serial
   (the database rows say so). The page's expected-field sphere is the analysis's reference field.
   The profile chosen is still chosen after a reload. Then ten units
   in a row, as fast as the simulation goes, each recorded under its own serial.
2. Four units on one table (fixtures/sim/four_units.yaml, 2300R-00923 with a hard iron beyond
   the acceptance limit): a tile per unit with its slot and serial; the failing unit's tile reads
   FAIL, the others PASS; every step of the profile listed and done; the measurement table grouped
   per unit with the calibration's gates; the recent runs' report links all open; the failing
   unit's report, served and from the disk, draws its interactive 3D view with no console error,
   no request outside its folder, and turns when dragged.
Screenshots go to --out (station_shift_*.png).
"""
import argparse
import json
import os
import sqlite3
import sys
import tempfile
import urllib.parse

from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_station_view import (OUTCOMES, browser, fail, request, start_station,  # noqa: E402
                               stop_station, text, wait_for)


def scan(d, serial):
    """The scanner's keys into whatever element has the focus (no click first)."""
    ActionChains(d).send_keys(serial + Keys.ENTER).perform()


def focused_id(d):
    return d.execute_script("return document.activeElement && document.activeElement.id")


def status_of(url):
    return json.loads(request(url + "api/status")[1])


def station_in_control(hilbench, log, tmp, name, args, drivers):
    """`hilbench station` with `args` in tmp/name, and a browser in control of it."""
    runs = os.path.join(tmp, name)
    db = os.path.join(runs, "hilbench.db")
    st, url, token = start_station(hilbench, log, args, runs, db)
    d = browser(os.path.join(tmp, "chrome-" + name))
    drivers.append(d)
    d.get(url + "?token=" + token)
    wait_for("control", lambda: text(d, "control-state") == "in control", 30)
    return st, url, d, runs, db


def one_at_a_time(hilbench, out, tmp, log, drivers):
    st, url, d, runs, db = station_in_control(hilbench, log, tmp, "runs", ["--sim", "--time-scale", "2"],
                                              drivers)
    try:
        # The page opens with the serial field focused.
        if focused_id(d) != "unit":
            fail(f"a new page has the focus on {focused_id(d)!r}, not the serial field")
        # The shift's profile chosen once, then a click into the field: the last click of the shift.
        d.find_element(By.ID, "profile").send_keys("short")
        d.find_element(By.ID, "unit").click()
        scan(d, "SN-2001")
        wait_for("the first run", lambda: status_of(url)["state"] == "running", 30)
        wait_for("a step", lambda: text(d, "progress").startswith("step "), 60)
        # A scan during the run: refused with a word, the serial of the run untouched.
        scan(d, "SN-9999")
        note = wait_for("the refusal", lambda: (t := text(d, "control-note")) and t, 10)
        if "a run is on" not in note:
            fail(f"a scan during a run was answered {note!r}")
        value = d.find_element(By.ID, "unit").get_attribute("value")
        if "9999" in value or status_of(url)["unit"] != "SN-2001":
            fail(f"a scan during the run reached the serial: field {value!r}, "
                 f"run unit {status_of(url)['unit']!r}")
        running = d.find_elements(By.CSS_SELECTOR, "#steps li[data-state=running]")
        if len(running) != 1:
            fail(f"{len(running)} steps shown running mid-run")
        d.save_screenshot(os.path.join(out, "station_shift_running.png"))
        first = wait_for("the first verdict", lambda: (v := text(d, "verdict")) in OUTCOMES and v, 300)
        # Ready for the next scan: the field empty and focused.
        wait_for("the serial field emptied and focused",
                 lambda: d.find_element(By.ID, "unit").get_attribute("value") == ""
                 and focused_id(d) == "unit", 10)
        d.save_screenshot(os.path.join(out, "station_shift_verdict.png"))
        # The 3D view's sphere is the expected field from the receiver's first fix: the magnitude
        # the run's analysis used (WMM at the same site and date).
        res = json.load(open(os.path.join(runs, status_of(url)["run"], "results.json")))
        want_g = res["reference_field"]["total_nT"] * 1e-5
        shown = d.execute_script("return gnss && gnss.field_gauss")
        if not shown or abs(shown - want_g) > 1e-6:
            fail(f"the page's expected field is {shown} G, the analysis's {want_g} G")
        pending = d.find_elements(By.CSS_SELECTOR, "#steps li:not([data-state=done])")
        if first in ("PASS", "MARGINAL", "FAIL") and pending:
            fail(f"{len(pending)} steps not done after a whole run")
        scan(d, "SN-2002")
        wait_for("the second run", lambda: status_of(url)["state"] == "running"
                 or status_of(url)["unit"] == "SN-2002", 30)
        wait_for("the second verdict", lambda: status_of(url)["state"] == "done"
                 and status_of(url)["unit"] == "SN-2002", 300)
        wait_for("the field emptied again", lambda: d.find_element(By.ID, "unit").get_attribute("value") == ""
                 and focused_id(d) == "unit", 10)
        con = sqlite3.connect(db)
        units = [r[0] for r in con.execute("SELECT unit FROM runs ORDER BY id")]
        con.close()
        if units != ["SN-2001", "SN-2002"]:
            fail(f"the database holds the units {units}, the scans were SN-2001, SN-2002")
        # The profile chosen is kept by this browser across a reload.
        d.refresh()
        wait_for("control again", lambda: text(d, "control-state") == "in control", 30)
        chosen = d.find_element(By.ID, "profile").get_attribute("value")
        if chosen != "short":
            fail(f"after a reload the profile is {chosen!r}, the last one used was 'short'")
        print(f"one at a time: SN-2001 {first}, a scan during its run refused ({note!r}), "
              f"SN-2002 started by the next scan with no click; rows {units}; profile kept across "
              f"a reload", flush=True)
    finally:
        stop_station(st, log)


def ten_in_a_row(hilbench, tmp, log, drivers):
    """The issue's own test: ten units scanned one after another with no click between (the
    simulated runs as fast as the host goes), each recorded under its own serial."""
    st, url, d, runs, db = station_in_control(hilbench, log, tmp, "runs10", ["--sim", "--time-scale", "0"],
                                              drivers)
    try:
        d.find_element(By.ID, "profile").send_keys("short")
        d.find_element(By.ID, "unit").click()
        serials = [f"SN-30{k:02d}" for k in range(1, 11)]
        for serial in serials:
            scan(d, serial)
            wait_for(f"{serial}'s verdict", lambda: (s := status_of(url))["state"] == "done"
                     and s["unit"] == serial, 300)
            wait_for(f"the field ready after {serial}",
                     lambda: d.find_element(By.ID, "unit").get_attribute("value") == ""
                     and focused_id(d) == "unit" and text(d, "verdict") in OUTCOMES, 30)
        con = sqlite3.connect(db)
        got = [r[0] for r in con.execute("SELECT unit FROM runs ORDER BY id")]
        con.close()
        if got != serials:
            fail(f"ten scans in a row recorded {got}")
        print(f"ten in a row: {len(got)} runs recorded under their own serials, no click between",
              flush=True)
    finally:
        stop_station(st, log)


def four_units(hilbench, fixtures, out, tmp, log, drivers):
    st, url, d, runs, db = station_in_control(
        hilbench, log, tmp, "runs4",
        ["--sim", "--time-scale", "0", "--sim-config", os.path.join(fixtures, "sim", "four_units.yaml")], drivers)
    try:
        profiles = json.loads(request(url + "api/profiles")[1])
        acceptance = next(p for p in profiles if p["id"] == "acceptance")
        d.find_element(By.ID, "profile").send_keys("acceptance")
        d.find_element(By.ID, "unit").click()
        scan(d, "FIX-07")
        wait_for("the run's verdict", lambda: text(d, "verdict") in OUTCOMES, 600)
        tiles = wait_for("four tiles with their verdicts", lambda: (
            t := d.find_elements(By.CSS_SELECTOR, "#units .unit")) and len(t) == 4 and all(
            x.find_element(By.CSS_SELECTOR, ".verdict").text in OUTCOMES for x in t) and t, 30)
        got = {t.get_attribute("data-serial"): t.find_element(By.CSS_SELECTOR, ".verdict").text for t in tiles}
        want = {"2300R-00417": "PASS", "2300R-00418": "PASS", "2300R-00419": "PASS", "2300R-00923": "FAIL"}
        if got != want:
            fail(f"the tiles read {got}, expected {want}")
        slots = [t.find_element(By.CSS_SELECTOR, ".slot").text for t in tiles]
        if not all(s.startswith(f"slot {k + 1}") for k, s in enumerate(slots)):
            fail(f"the tiles' slots read {slots}")
        reason = tiles[3].find_element(By.CSS_SELECTOR, ".reason").text
        if "hard_iron_gauss" not in reason:
            fail(f"the failing unit's tile gives the reason {reason!r}")
        steps = d.find_elements(By.CSS_SELECTOR, "#steps li")
        states = {s.get_attribute("data-state") for s in steps}
        if len(steps) != len(acceptance["steps"]) or states != {"done"}:
            fail(f"{len(steps)} steps listed (the profile has {len(acceptance['steps'])}), states {states}")
        heads = [h.text for h in d.find_elements(By.CSS_SELECTOR, "#measurements tr.unit-head")]
        gates = d.find_elements(By.CSS_SELECTOR, "#measurements tr.gate")
        if len(heads) != 4 or len(gates) < 4 * 5:
            fail(f"measurement table: {len(heads)} unit groups, {len(gates)} gate rows")
        # Within each unit's group, what a limit judged comes before what is only reported.
        rows = d.find_elements(By.CSS_SELECTOR, "#measurements tbody tr")
        seen_unchecked = False
        for r in rows:
            cls = r.get_attribute("class") or ""
            if "unit-head" in cls:
                seen_unchecked = False
                continue
            outcome = r.find_elements(By.TAG_NAME, "td")[-1].text
            if outcome == "UNCHECKED":
                seen_unchecked = True
            elif "gate" not in cls and seen_unchecked:
                fail(f"a limit-checked row ({outcome}) after an unchecked one")
        d.execute_script("window.scrollTo(0, 0)")
        d.save_screenshot(os.path.join(out, "station_shift_four_units.png"))
        links = wait_for("the recent runs' report links", lambda: (
            a := [x.get_attribute("href") for x in d.find_elements(By.CSS_SELECTOR, "#runs tbody a")])
            and len(a) == 4 and a, 60)
        for link in links:
            code, page = request(link)
            if code != 200 or b"<html" not in page[:400].lower():
                fail(f"the recent runs' link {link} answered {code}")
        serials = {urllib.parse.urlparse(x).path.split("/")[-2] for x in links}
        if serials != set(want):
            fail(f"the report links are for {serials}")
        print(f"four units: tiles {got}; {len(steps)} steps done; {len(heads)} unit groups with "
              f"{len(gates)} gate rows; {len(links)} report links open", flush=True)
        # The failing unit's report: its interactive 3D view, served by the station and opened from
        # the disk, draws with no console error and asks for nothing outside its folder.
        failing = next(x for x in links if "2300R-00923" in x)
        run_id = urllib.parse.urlparse(failing).path.split("/")[2]
        on_disk = os.path.join(runs, run_id, "units", "2300R-00923", "report.html")
        for where in [failing, "file://" + on_disk]:
            d.get_log("browser")  # what came before
            d.get(where)
            drawn = wait_for("the 3D view drawn", lambda: d.execute_script(
                "return window.hilbench3d && window.hilbench3d.drawn"), 30)
            folder = where.rsplit("/", 1)[0] + "/"
            asked = d.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
            outside = [u for u in asked if not u.startswith(folder)]
            errors = [e for e in d.get_log("browser") if e["level"] == "SEVERE"]
            if outside or errors:
                fail(f"{where}: requests outside its folder {outside}, console errors {errors}")
            # Turned with the mouse: a drag changes the view's angle.
            before = d.execute_script("return window.hilbench3d.yaw")
            view = d.find_element(By.ID, "view3d")
            d.execute_script("arguments[0].scrollIntoView()", view)
            ActionChains(d).move_to_element(view).click_and_hold().move_by_offset(80, 0).release().perform()
            if d.execute_script("return window.hilbench3d.yaw") == before:
                fail(f"{where}: a drag did not turn the 3D view")
            for want in ["Calibration, as a datasheet states it", "offset (nT)", "scale factor",
                         "non-orthogonality", "Heading error"]:
                if want not in d.page_source:
                    fail(f"{where}: the report has no '{want}'")
            print(f"report {where.split('://')[0]}: 3D view of {drawn} points, {len(asked)} requests "
                  f"all in its folder, no console error", flush=True)
        d.save_screenshot(os.path.join(out, "station_shift_report3d.png"))
    finally:
        stop_station(st, log)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hilbench", required=True)
    ap.add_argument("--fixtures", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="station-shift-")
    log = open(os.path.join(args.out, "station_shift.log"), "w")
    drivers = []
    try:
        one_at_a_time(args.hilbench, args.out, tmp, log, drivers)
        ten_in_a_row(args.hilbench, tmp, log, drivers)
        four_units(args.hilbench, args.fixtures, args.out, tmp, log, drivers)
    finally:
        for d in drivers:
            d.quit()
        log.close()
    print("PASS", flush=True)


if __name__ == "__main__":
    main()
