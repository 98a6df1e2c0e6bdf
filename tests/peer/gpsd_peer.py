#!/usr/bin/env python3
"""An outside client against the simulated BN-250 (issue 35): Debian's gpsd 3.22, read-write as users
run it, and ubxtool, both from gpsd-clients, against `hilbench sim bench`; then hilbench's own driver
on the receiver as gpsd left it.

gpsd must identify a u-blox with the protocol version from MON-VER, reach a 3D fix with non-zero
eph/epv (the receiver's hAcc/vAcc) at the host's UTC, and report SKY with the satellites it used;
`ubxtool -p MON-VER` and `-p CFG-PRT` must read the receiver's answers right. gpsd switches the
receiver to UBX with most NMEA off; a hardware-path run of hilbench afterwards must find it and
pass (its driver sets the output it needs and gives the receiver back).

usage: gpsd_peer.py HILBENCH PROFILE WORKDIR
"""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time

import simbench
from datetime import datetime, timezone


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fail(msg):
    print("FAIL: " + msg)
    sys.exit(1)


def main():
    hilbench, profile, work = sys.argv[1:4]
    for tool in ("gpsd", "ubxtool"):
        if not shutil.which(tool):
            print("SKIP: %s is not installed (Debian's gpsd and gpsd-clients)" % tool)
            sys.exit(77)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    station = os.path.join(work, "station.yaml")
    bench = simbench.start(hilbench, station)
    gpsd = None
    try:
        text = open(station).read()
        m = re.search(r"gnss: \{port: (\S+)\}", text)
        if not m:
            fail("no receiver in the station file:\n" + text)
        device = m.group(1)
        port = free_port()
        gpsd_log = open(os.path.join(work, "gpsd.log"), "w")
        # -N foreground, -n poll at once, read-write (no -b): gpsd configures the receiver itself.
        gpsd = subprocess.Popen(["gpsd", "-N", "-n", "-S", str(port), "-F",
                                 os.path.join(work, "gpsd.sock"), "-D", "2", device],
                                stdout=gpsd_log, stderr=subprocess.STDOUT)
        sock = None
        for _ in range(100):
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=1)
                break
            except OSError:
                time.sleep(0.1)
        if sock is None:
            fail("gpsd does not listen on port %d" % port)
        sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        sock.settimeout(1)
        seen = {"device": None, "tpv": None, "sky": None}
        buf = b""
        end = time.monotonic() + 40
        while time.monotonic() < end and not all(seen.values()):
            try:
                chunk = sock.recv(65536)
            except socket.timeout:
                continue
            if not chunk:
                break
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                try:
                    rep = json.loads(line)
                except ValueError:
                    continue
                cls = rep.get("class")
                if cls == "DEVICE" and rep.get("driver") == "u-blox":
                    seen["device"] = rep
                elif (cls == "TPV" and rep.get("mode") == 3 and rep.get("eph", 0) > 0 and
                      rep.get("epv", 0) > 0 and "time" in rep):
                    seen["tpv"] = rep
                elif cls == "SKY" and rep.get("uSat", 0) >= 4:
                    seen["sky"] = rep
        sock.close()
        for what, rep in seen.items():
            if rep is None:
                fail("gpsd gave no %s in 40 s (see %s/gpsd.log)" % (what, work))
        dev, tpv, sky = seen["device"], seen["tpv"], seen["sky"]
        print("gpsd: %s, %s; %s" % (dev["driver"], dev.get("subtype", ""), dev.get("subtype1", "")))
        if "PROTVER=18.00" not in dev.get("subtype1", "") + dev.get("subtype", ""):
            fail("gpsd did not read PROTVER from MON-VER: %s" % dev)
        print("gpsd: TPV mode 3 at %s, eph %.2f m, epv %.2f m; SKY %d used of %d" %
              (tpv["time"], tpv["eph"], tpv["epv"], sky["uSat"], sky.get("nSat", 0)))
        fix_time = datetime.strptime(tpv["time"][:19], "%Y-%m-%dT%H:%M:%S").replace(
            tzinfo=timezone.utc)
        skew = abs((datetime.now(timezone.utc) - fix_time).total_seconds())
        if skew > 60:
            fail("the receiver's UTC %s is %.0f s from the host's" % (tpv["time"], skew))
        server = "127.0.0.1:%d" % port
        ver = subprocess.run(["ubxtool", "-p", "MON-VER", server], capture_output=True, text=True,
                             timeout=30).stdout
        if "PROTVER=18.00" not in ver or "ROM CORE 3.01" not in ver:
            fail("ubxtool -p MON-VER read:\n" + ver)
        prt = subprocess.run(["ubxtool", "-p", "CFG-PRT", server], capture_output=True, text=True,
                             timeout=30).stdout
        rates = re.findall(r"baudRate (\d+)", prt)
        if str(dev.get("bps")) not in rates:
            fail("ubxtool -p CFG-PRT gave baudRate %s, gpsd runs at %s:\n%s" %
                 (rates, dev.get("bps"), prt))
        print("ubxtool: MON-VER PROTVER=18.00, CFG-PRT baudRate %s" % rates[0])
    finally:
        if gpsd:
            gpsd.send_signal(signal.SIGTERM)
            gpsd.wait(timeout=10)
    try:
        # hilbench's own driver on the receiver as gpsd left it (UBX, most NMEA off).
        run = subprocess.run([hilbench, "run", profile, "--station-config", station, "--yes",
                              "--out", os.path.join(work, "run"), "--db", "", "--quiet"],
                             capture_output=True, text=True, timeout=600)
        print(run.stdout.strip())
        if run.returncode != 0:
            fail("a run after gpsd ended %d:\n%s%s" % (run.returncode, run.stdout, run.stderr))
    finally:
        simbench.stop(bench, timeout=20)
    print("PASS")


if __name__ == "__main__":
    main()
