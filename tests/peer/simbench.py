"""What the peer tests share: `hilbench sim bench` started as its own process (the devices of the
hardware path) and stopped, and a list of checks that ends the script with its verdict."""
import os
import signal
import subprocess
import sys
import time


def start(hilbench, station, *args, env=None):
    """`hilbench sim bench --write-station STATION ARGS...`, once its station file is written."""
    p = subprocess.Popen([hilbench, "sim", "bench", "--write-station", station, *args],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    end = time.monotonic() + 30
    while time.monotonic() < end and not (os.path.exists(station) and os.path.getsize(station)):
        time.sleep(0.05)
    if not os.path.exists(station):
        p.kill()
        sys.exit("FAIL: sim bench wrote no station file")
    return p


def stop(p, timeout=30):
    """Ctrl-C, as an operator stops it; killed if it does not end."""
    p.send_signal(signal.SIGINT)
    try:
        p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()


class Checks:
    """Each check printed as it is made; end() exits 1 naming the failed ones, else prints PASS."""

    def __init__(self):
        self.failed = []

    def __call__(self, cond, what):
        print(("ok   " if cond else "FAIL ") + what, flush=True)
        if not cond:
            self.failed.append(what)

    def end(self):
        if self.failed:
            print("FAILED:", "; ".join(self.failed))
            sys.exit(1)
        print("PASS")
