#!/usr/bin/env bash
# Builds the fuzz targets with clang (libFuzzer + ASan/UBSan) and runs each for SECONDS (default 10;
# ./hilbench test runs this), or until RUNS executions when a second argument is given.
#   tests/fuzz/run.sh 600             ten minutes each
#   tests/fuzz/run.sh 0 10000000      10^7 executions each (the figures in the README)
#   HILBENCH_FUZZ_TARGETS="fuzz_profile fuzz_station" tests/fuzz/run.sh 0 10000000   only those
# HILBENCH_FUZZ_TIMEOUT (s, default 10) is the per-input hang limit (a niced run beside other work
# needs more); HILBENCH_FUZZ_RSS_MB (default 1024) the memory limit: under ASan a loader's RSS
# creeps up by ~0.35 MB per 1000 executions (allocator and quarantine, no leak reported), so 10^7
# executions need ~4096. HILBENCH_FUZZ_ASAN=OFF (give it its own HILBENCH_FUZZ_BUILD) fuzzes with
# UBSan alone: the loaders then run ~3x faster (6,100 against 2,000 executions a second for
# fuzz_profile) in 40 MB.
set -euo pipefail
SECONDS_EACH="${1:-10}"
RUNS="${2:-}"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT="${HILBENCH_FUZZ_BUILD:-$HERE/../../build/fuzz}"
MAGNETIC="${HILBENCH_MAGNETIC:-$HERE/../../build/share/magnetic}"  # the sim config's site date
cmake -S "$HERE" -B "$OUT" -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DHILBENCH_MAGNETIC_DIR="$MAGNETIC" \
  -DHILBENCH_FUZZ_ASAN="${HILBENCH_FUZZ_ASAN:-ON}" >/dev/null
# A build that fails says why (ninja writes its errors to stdout).
cmake --build "$OUT" >"$OUT/build.log" 2>&1 || { tail -30 "$OUT/build.log"; echo "FAIL: the fuzz build"; exit 1; }
limit=(-max_total_time="$SECONDS_EACH")
[ -n "$RUNS" ] && limit=(-runs="$RUNS")
ALL="fuzz_hmr2300r fuzz_nmea fuzz_ubx fuzz_profile fuzz_sim_config fuzz_station fuzz_modbus_controller"
for t in ${HILBENCH_FUZZ_TARGETS:-$ALL}; do
  mkdir -p "$OUT/corpus_$t"
  seeds="$HERE/seeds/${t#fuzz_}"  # real inputs to start from: a run's capture, gpsd's log, fixtures
  [ "$t" = fuzz_modbus_controller ] && seeds="$HERE/seeds/modbus"
  start=$(date +%s)
  "$OUT/$t" "${limit[@]}" -max_len=4096 -rss_limit_mb="${HILBENCH_FUZZ_RSS_MB:-1024}" -timeout="${HILBENCH_FUZZ_TIMEOUT:-10}" -artifact_prefix="$OUT/" \
    "$OUT/corpus_$t" "$seeds" 2>"$OUT/$t.log" ||
    { tail -40 "$OUT/$t.log"; echo "FAIL: $t"; exit 1; }
  echo "$t: $(grep -Eo 'Done [0-9]+ runs' "$OUT/$t.log" | tail -1) in $(( $(date +%s) - start )) s, no crash"
done
