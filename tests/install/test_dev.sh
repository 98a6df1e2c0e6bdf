#!/bin/bash
# The libraries as another project uses them, and the program's build without the test suite:
#  1. cmake --install BUILD --component dev into a fresh prefix; a project of its own
#     (tests/install/consumer) finds it with find_package(hilbench), builds against
#     hilbench::analysis and runs: the ellipsoid fit gives back the hard iron put in.
#  2. cmake -DBUILD_TESTING=OFF with GoogleTest and Google Benchmark made unfindable configures, and
#     the build it writes has the program and its modules but no test executable.
# Usage: test_dev.sh SOURCE_DIR BUILD_DIR WORK_DIR
set -euo pipefail
src=$1 build=$2 work=$3
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --component dev --prefix "$work/prefix" >/dev/null
for f in lib/cmake/hilbench/hilbenchConfig.cmake lib/cmake/hilbench/hilbenchTargets.cmake \
  lib/libhilbench_analysis.a include/hilbench/analysis/calibration.hpp include/hilbench/core/clock.hpp; do
  [ -e "$work/prefix/$f" ] || { echo "dev install: $f missing"; exit 1; }
done
# Nothing of the program's runtime comes with the dev component.
[ ! -e "$work/prefix/bin/hilbench" ] || { echo "dev install: the program came with it"; exit 1; }
cmake -S "$src/tests/install/consumer" -B "$work/consumer" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$work/prefix" >"$work/consumer.log" 2>&1 || { cat "$work/consumer.log"; exit 1; }
cmake --build "$work/consumer" >>"$work/consumer.log" 2>&1 || { cat "$work/consumer.log"; exit 1; }
"$work/consumer/consumer"

cmake -S "$src" -B "$work/notests" -G Ninja -DBUILD_TESTING=OFF -DCMAKE_DISABLE_FIND_PACKAGE_GTest=ON \
  -DCMAKE_DISABLE_FIND_PACKAGE_benchmark=ON >"$work/notests.log" 2>&1 || { cat "$work/notests.log"; exit 1; }
targets=$(ninja -C "$work/notests" -t targets all)
for t in bin/hilbench bin/libhilbench_plots.so bin/libhilbench_station_view.so; do
  grep -q "^$t:" <<<"$targets" || { echo "BUILD_TESTING=OFF: no $t to build"; exit 1; }
done
if grep -qE '^bin/(core_tests|integration_tests|bench_run):' <<<"$targets"; then
  echo "BUILD_TESTING=OFF still builds tests"; exit 1
fi
echo "BUILD_TESTING=OFF: the program and its modules, no test"
