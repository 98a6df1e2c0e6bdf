"""`hilbench station` as its own process, for the station tests: started on a free port of
127.0.0.1, its port read from its first lines, the rest of its output kept in a list."""
import re
import subprocess
import sys
import threading


def start(hilbench, *args, env=None):
    """Returns (process, port, lines): lines fills with what the station prints afterwards."""
    st = subprocess.Popen([hilbench, "station", "--listen", "127.0.0.1:0", *args],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    port = None
    for line in st.stdout:
        m = re.match(r"listening: http://127\.0\.0\.1:(\d+)/", line)
        if m:
            port = int(m.group(1))
            break
    if not port:
        st.kill()
        sys.exit("FAIL: the station did not start")
    lines = []
    threading.Thread(target=lambda: [lines.append(l) for l in st.stdout], daemon=True).start()
    return st, port, lines


def stop(st, timeout=30):
    """SIGTERM, as systemd stops it; True when it ended by itself, else it is killed."""
    st.terminate()
    try:
        st.wait(timeout=timeout)
        return True
    except subprocess.TimeoutExpired:
        st.kill()
        return False
