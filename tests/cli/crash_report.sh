#!/bin/bash
# A crash says where: a hilbench process that takes SIGSEGV prints the signal and its stack on
# stderr (addresses addr2line names) and still dies of the signal (exit 139, a core where the
# system keeps them). A flake that ended `doctor --sim` with rc -11 and nothing else (CI,
# 2026-12-24) is why.   usage: crash_report.sh HILBENCH WORK_DIR
set -euo pipefail
hb=$1 work=$2
rm -rf "$work" && mkdir -p "$work"
ulimit -c 0  # no core file of this one
"$hb" sim bench --write-station "$work/station.yaml" >"$work/out" 2>"$work/err" &
pid=$!
for _ in $(seq 600); do [ -s "$work/station.yaml" ] && break; sleep 0.05; done
[ -s "$work/station.yaml" ] || { echo "sim bench never wrote its station file"; cat "$work/err"; exit 1; }
kill -SEGV "$pid"
set +e
wait "$pid"
rc=$?
set -e
status=0
[ "$rc" = 139 ] || { echo "exit $rc, not 139 (died of SIGSEGV)"; status=1; }
grep -q '^hilbench: crashed (SIGSEGV); stack:$' "$work/err" || { echo "no crash line on stderr:"; cat "$work/err"; status=1; }
frame=$(grep -o 'hilbench(+0x[0-9a-f]*)' "$work/err" | head -n1 | sed 's/.*(+\(0x[0-9a-f]*\))/\1/')
if [ -z "$frame" ]; then
  echo "no frame of the program in the stack"; status=1
elif command -v addr2line >/dev/null && ! addr2line -f -e "$hb" "$frame" | head -n1 | grep -q '[a-zA-Z]'; then
  echo "addr2line does not name $frame"; status=1
fi
[ "$status" = 0 ] && echo "a crash names its signal and stack, and the process dies of it"
exit $status
