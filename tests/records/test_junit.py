#!/usr/bin/env python3
"""junit.xml as a CI system reads it (issue 30): through Debian's python3-junitparser, the library
test-report tools build on, and against the Jenkins JUnit schema (tests/data/junit/jenkins-junit.xsd)
with xmllint. A run that is not PASS or MARGINAL must show a failure or an error; a gate-only FAIL
shows its gate; an unfinished run an error; every test case has a time.

usage: test_junit.py HILBENCH FIXTURES TESTS_DATA WORKDIR
"""
import json
import os
import shutil
import subprocess
import sys

from junitparser import Error, Failure, JUnitXml, Skipped

hilbench, fixtures, data, work = sys.argv[1:5]
schema = os.path.join(data, "junit", "jenkins-junit.xsd")
short = os.path.join(fixtures, "profiles", "short.yaml")
shutil.rmtree(work, ignore_errors=True)
os.makedirs(work)
problems = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        problems.append(what)


def run(name, *args):
    out = os.path.join(work, name)
    p = subprocess.run([hilbench, "run", short, "--out", out, "--db", "", "--quiet", *args],
                       capture_output=True, text=True, timeout=300)
    xml = os.path.join(out, "junit.xml")
    v = subprocess.run(["xmllint", "--noout", "--schema", schema, xml], capture_output=True,
                       text=True)
    check(v.returncode == 0, "%s: junit.xml valid against the Jenkins schema %s" % (name, v.stderr.strip()))
    suites = list(JUnitXml.fromfile(xml))
    results = json.load(open(os.path.join(out, "results.json")))
    return p.returncode, suites, results


def outcomes(suite):
    """{testcase name: 'failure' | 'error' | 'skipped' | 'passed'}"""
    got = {}
    for case in suite:
        kinds = [type(r) for r in case.result]
        got[case.name] = ("failure" if Failure in kinds else "error" if Error in kinds else
                          "skipped" if Skipped in kinds else "passed")
        check(case.time is not None, "%s: test case %s has a time" % (suite.name, case.name))
    return got


# A passing run: nothing failed, a test case per limit and per gate.
rc, suites, res = run("pass", "--sim")
check(rc == 0 and res["verdict"] == "PASS", "pass: the run PASSes")
o = outcomes(suites[0])
check(all(v == "passed" for v in o.values()), "pass: every test case passed")
limited = [m["name"] for m in res["measurements"] if m["outcome"] != "UNCHECKED"]
check(all(n in o for n in limited), "pass: a test case per limit-checked measurement")
check(all("gate." + g["name"] in o for g in res["calibration"]["gates"]),
      "pass: a test case per calibration gate")
check(suites[0].failures == 0 and suites[0].errors == 0, "pass: failures 0, errors 0")

# A run that fails only a calibration gate (1.4 G of hard iron: offset_in_range).
rc, suites, res = run("gate", "--sim", "--sim-config", os.path.join(data, "sim_big_offset.yaml"))
check(res["verdict"] == "FAIL" and rc == 1, "gate: the run FAILs (exit 1)")
check(all(m["outcome"] != "FAIL" for m in res["measurements"]), "gate: no measurement failed")
o = outcomes(suites[0])
check(o.get("gate.offset_in_range") == "failure", "gate: gate.offset_in_range is a failure")
check(suites[0].failures >= 1, "gate: the suite counts the failure (%s)" % suites[0].failures)

# A run that cannot start: the table is not there (ERROR).
rc, suites, res = run("error", "--turntable", "modbus-tcp://127.0.0.1:1", "--hmr2300r", "/dev/null",
                      "--bn250", "/dev/null", "--table-config",
                      os.path.join(fixtures, "tables", "example.yaml"), "--yes")
check(rc == 2, "error: the run ends ERROR (exit 2)")
o = outcomes(suites[0])
check(o.get("run") == "error", "error: the run test case is an error")
check(suites[0].errors >= 1, "error: the suite counts the error")

# Four units, one of them failing: its suite fails, the others pass.
rc, suites, res = run("four", "--sim", "--sim-config", os.path.join(fixtures, "sim", "four_units.yaml"))
by_unit = {s.name.rsplit(".", 1)[-1]: s for s in suites}
check(len(by_unit) == 4, "four: a suite per unit")
for serial, s in by_unit.items():
    failed = s.failures + s.errors > 0
    check(failed == (serial == "2300R-00923"), "four: %s %s" % (serial, "fails" if failed else "passes"))

if problems:
    print("%d problem(s)" % len(problems))
    sys.exit(1)
print("PASS")
