# Runs in the CAN guest (tests/canvm/canvm.sh) for tests/refactor/same_runs.py --can: the short
# profile with the simulated drives on vcan0, by the old program (hilbench_old) and the new one,
# the same seed; then both run folders, tar'd and gzip'd, in base64 between markers on the console
# (the guest's only way out).
bin=${HILBENCH_GUEST_BIN:-.}
export HILBENCH_FIXTURES=$bin/fixtures HILBENCH_MAGNETIC=$bin/magnetic
out=/tmp/same_runs_can
rm -rf "$out" && mkdir -p "$out"
for v in old new; do
  prog=$bin/hilbench
  [ "$v" = old ] && prog=$bin/hilbench_old
  "$prog" run "$bin/fixtures/profiles/short.yaml" --sim --seed 15 --turntable can://vcan0 \
    --quiet --out "$out/can.$v" --db "" >"$out/$v.out" 2>&1
  echo "same-runs: $v exit $?"
  tail -n 3 "$out/$v.out"
done
echo SAME-RUNS-TAR-BEGIN
busybox tar c -C "$out" can.old can.new | busybox gzip | busybox base64
echo SAME-RUNS-TAR-END
