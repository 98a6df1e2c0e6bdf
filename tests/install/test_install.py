#!/usr/bin/python3
"""hilbench installed, without its source tree (issue 34):
- `cmake --install` (component runtime) into a temporary prefix, the prefix then moved elsewhere;
  with the source and build trees hidden (a mount namespace with an empty tmpfs over each), from
  another folder: the acceptance profile in simulated mode PASSes with its plots, the station view
  serves its page, the man page lists every command and the bash completion completes them;
- the .deb (cpack): Depends only runtime packages from Debian, the files where the FHS puts them, the
  service running as the hilbench user, postinst making that user in dialout; its contents unpacked
  (dpkg-deb -x) run the same profile with the trees hidden.
The prefix and the run folders live in a temporary folder outside both trees (removed on success).
usage: test_install.py SOURCE_DIR BUILD_DIR"""
import glob
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import urllib.request

src, build = (os.path.abspath(p) for p in sys.argv[1:3])
work = tempfile.mkdtemp(prefix="hilbench-install-")
problems = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        problems.append(what)


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def hidden(cmd, cwd):
    """cmd in a mount namespace where the source and build trees are empty folders."""
    # The build tree first: inside the source tree it is hidden with it.
    mounts = " && ".join(f"mount -t tmpfs none '{d}'" for d in (build, src))
    return ["unshare", "-m", "sh", "-c", mounts + ' && cd "$0" && exec "$@"', cwd] + cmd


probe = run(hidden(["ls", "-A", src], "/"))
if probe.returncode != 0:
    sys.exit(f"FAIL: cannot hide the source tree (unshare -m and mount, as root): {probe.stderr}")
check(probe.stdout.strip() == "", f"inside the namespace the source tree {src} is empty")


def sim_run(prefix, name):
    """The acceptance profile, simulated, from a folder of its own, the trees hidden."""
    there = os.path.join(work, name)
    os.makedirs(there)
    exe = os.path.join(prefix, "bin", "hilbench")
    profile = os.path.join(prefix, "share", "hilbench", "profiles", "acceptance.yaml")
    p = run(hidden([exe, "run", "--sim", profile, "--out", os.path.join(there, "run"), "--db",
                    os.path.join(there, "r.db"), "--quiet"], there), timeout=600)
    verdict = next((l for l in p.stdout.splitlines() if l.startswith("verdict:")), "")
    plots = glob.glob(os.path.join(there, "run", "*.png"))
    # The plots need an X server: ./hilbench test gives the suite one.
    want_plots = 10 if os.environ.get("DISPLAY") else 0
    check(p.returncode == 0 and verdict.startswith("verdict: PASS") and len(plots) >= want_plots,
          f"{name}: the acceptance profile from {there}: rc {p.returncode}, {verdict or p.stderr[-300:]}, "
          f"{len(plots)} plots")
    man = json.load(open(os.path.join(there, "run", "manifest.json"))) if os.path.exists(
        os.path.join(there, "run", "manifest.json")) else {}
    check(man.get("profile", {}).get("file", "").startswith(prefix) and
          man.get("sim_config", "").startswith(prefix),
          f"{name}: the profile and the sim config came from the prefix: "
          f"{man.get('profile', {}).get('file')}, {man.get('sim_config')}")


# ---- cmake --install into a prefix, then moved
root = os.path.join(work, "destdir")
p = run(["cmake", "--install", build, "--prefix", "/opt/hilbench", "--component", "runtime"],
        env=dict(os.environ, DESTDIR=root))
check(p.returncode == 0, f"cmake --install: rc {p.returncode} {p.stderr[-200:]}")
prefix = os.path.join(work, "moved", "hilbench")
os.makedirs(os.path.dirname(prefix))
shutil.move(os.path.join(root, "opt", "hilbench"), prefix)
check(not glob.glob(os.path.join(root, "etc")), "the runtime component writes nothing to /etc")
sim_run(prefix, "installed")

# The station view serves its installed page.
with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
st = subprocess.Popen(hidden([os.path.join(prefix, "bin", "hilbench"), "station", "--sim",
                              "--listen", f"127.0.0.1:{port}", "--db", "", "--runs",
                              os.path.join(work, "station_runs")], work),
                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
page = ""
for line in st.stdout:
    if line.startswith("listening:"):
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        break
st.terminate()
st.wait(timeout=30)
check("<html" in page.lower(), f"the installed station view serves its page ({len(page)} bytes)")

# The man page and the completion, against the program's own list of commands.
helptext = run([os.path.join(prefix, "bin", "hilbench"), "--help"]).stdout
commands = re.findall(r"^  (\w+)\s", helptext.split("Subcommands:")[-1], re.M)
man = open(os.path.join(prefix, "share", "man", "man1", "hilbench.1")).read()
missing = [c for c in commands if f'.SS "hilbench {c}"' not in man]
check(len(commands) >= 10 and not missing and "/share/hilbench/profiles" in man and
      src not in man and "/root/" not in man,
      f"the man page has a section per command ({len(commands)}; missing {missing}), installed paths, "
      "no builder's home")
rendered = run(["man", "-l", os.path.join(prefix, "share", "man", "man1", "hilbench.1")],
               env=dict(os.environ, MANWIDTH="100", MAN_KEEP_FORMATTING="0"))
check(rendered.returncode == 0 or shutil.which("man") is None,
      f"man renders it: {rendered.stderr.strip()[:120] or 'ok'}")
comp = os.path.join(prefix, "share", "bash-completion", "completions", "hilbench")


def complete(*words):
    line = " ".join(f"'{w}'" for w in words)
    p = run(["bash", "-c", f"source '{comp}'; COMP_WORDS=(hilbench {line}); "
             f"COMP_CWORD={len(words)}; _hilbench; echo \"${{COMPREPLY[*]}}\""])
    return p.stdout.split()


check(complete("ru") == ["run"], f"completion: hilbench ru -> {complete('ru')}")
check(complete("sim", "b") == ["bench"], f"completion: hilbench sim b -> {complete('sim', 'b')}")
check("--out" in complete("run", "--o"), f"completion: hilbench run --o -> {complete('run', '--o')}")

# ---- the .deb
pkg = os.path.join(work, "pkg")
p = run(["cpack", "-G", "DEB", "-B", pkg, "--config", os.path.join(build, "CPackConfig.cmake")])
debs = glob.glob(os.path.join(pkg, "*.deb"))
check(p.returncode == 0 and len(debs) == 1, f"cpack made a .deb: {debs} {p.stderr[-200:]}")
if debs:
    deb = debs[0]
    depends = [d.strip().split()[0] for d in
               run(["dpkg-deb", "-f", deb, "Depends"]).stdout.split(",") if d.strip()]
    test_tools = ("qemu", "chromium", "postgresql", "mbpoll", "gpsd", "clang", "python3",
                  "googletest", "libgtest", "libbenchmark", "busybox", "can-utils")
    bad = [d for d in depends if d.endswith("-dev") or d.startswith(test_tools)]
    check(not bad and {"libmodbus5", "libgeographiclib23", "libpq5", "xvfb"} <= set(depends) and
          any(d.startswith("libvtk9") for d in depends),
          f"Depends: runtime packages only ({len(depends)}: {', '.join(depends)}; wrong: {bad})")
    files = set(l.split()[-1].lstrip(".") for l in run(["dpkg-deb", "-c", deb]).stdout.splitlines())
    want = ["/usr/bin/hilbench", "/usr/lib/hilbench/libhilbench_plots.so",
            "/usr/lib/hilbench/libhilbench_station_view.so",
            "/usr/share/hilbench/profiles/acceptance.yaml", "/usr/share/hilbench/magnetic/wmm2025.wmm",
            "/usr/share/hilbench/web/index.html", "/usr/share/man/man1/hilbench.1",
            "/usr/share/bash-completion/completions/hilbench", "/usr/share/doc/hilbench/README.md",
            "/etc/hilbench/station.yaml", "/etc/hilbench/table.yaml", "/etc/default/hilbench-station",
            "/usr/lib/systemd/system/hilbench-station.service"]
    absent = [f for f in want if f not in files]
    check(not absent and not any(f.startswith(("/usr/local", "/opt", "/root", src)) for f in files),
          f"the package's files in their FHS places ({len(files)} entries; missing {absent})")
    control = os.path.join(work, "control")
    run(["dpkg-deb", "-e", deb, control])
    postinst = open(os.path.join(control, "postinst")).read()
    conffiles = open(os.path.join(control, "conffiles")).read().split()
    check("adduser --system" in postinst and "hilbench dialout" in postinst and
          "/etc/hilbench/station.yaml" in conffiles,
          "postinst makes the hilbench system user in dialout; /etc/hilbench is conffiles")
    unpacked = os.path.join(work, "unpacked")
    run(["dpkg-deb", "-x", deb, unpacked])
    unit = open(os.path.join(unpacked, "usr/lib/systemd/system/hilbench-station.service")).read()
    check(re.search(r"^User=hilbench$", unit, re.M) and "SupplementaryGroups=dialout" in unit and
          "/etc/hilbench/station.yaml" in unit and "User=root" not in unit,
          "the service runs `hilbench station` for /etc/hilbench/station.yaml as hilbench, not root")
    station = open(os.path.join(unpacked, "etc/hilbench/station.yaml")).read()
    check("table_config: table.yaml" in station, "the station file names the table file beside it")
    v = run(hidden(["systemd-analyze", "verify",
                    os.path.join(unpacked, "usr/lib/systemd/system/hilbench-station.service")], work))
    if shutil.which("systemd-analyze"):
        # The unit's own syntax (its ExecStart names /usr/bin, absent here: that one line is no
        # fault of the unit's).
        said = [l for l in v.stderr.splitlines() if "hilbench-station.service" in l and
                "/usr/bin/xvfb-run" not in l and "Command" not in l]
        check(not said, f"systemd-analyze verify finds nothing in the unit: {said[:2]}")
    sim_run(os.path.join(unpacked, "usr"), "from_the_deb")

if problems:
    print(f"{len(problems)} problem(s); the files: {work}")
    sys.exit(1)
shutil.rmtree(work, ignore_errors=True)
print("all checks passed")
