#!/usr/bin/env bash
# Builds the fuzz targets with clang and runs each for SECONDS (default 10; ./hilbench test runs this).
# A longer run: tests/fuzz/run.sh 600
set -euo pipefail
SECONDS_EACH="${1:-10}"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT="${HILBENCH_FUZZ_BUILD:-$HERE/../../build/fuzz}"
cmake -S "$HERE" -B "$OUT" -G Ninja -DCMAKE_CXX_COMPILER=clang++ >/dev/null
cmake --build "$OUT" >/dev/null
for t in fuzz_hmr2300r fuzz_nmea fuzz_ubx; do
  mkdir -p "$OUT/corpus_$t"
  seeds="$HERE/seeds/${t#fuzz_}"  # real streams to start from: a run's capture, gpsd's log
  [ "$t" = fuzz_nmea ] && seeds="$HERE/seeds/nmea"
  "$OUT/$t" -max_total_time="$SECONDS_EACH" -max_len=4096 -rss_limit_mb=1024 -artifact_prefix="$OUT/" "$OUT/corpus_$t" "$seeds" 2>"$OUT/$t.log" ||
    { tail -40 "$OUT/$t.log"; echo "FAIL: $t"; exit 1; }
  echo "$t: $(grep -Eo 'Done [0-9]+ runs' "$OUT/$t.log" | tail -1) in ${SECONDS_EACH} s, no crash"
done
