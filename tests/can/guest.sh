# Runs in the CAN guest (or on a host with vcan0): the CAN tests, the can-utils peer, the benchmark.
# HILBENCH_GUEST_BIN: where the programs are.
bin=${HILBENCH_GUEST_BIN:-.}
export HILBENCH_FIXTURES=$bin/fixtures HILBENCH_MAGNETIC=$bin/magnetic
rc=0
echo "== test_can"
"$bin/test_can" --gtest_color=no --gtest_brief=1 || rc=1
echo "== can-utils peer"
sh "$bin/peer.sh" "$bin/hilbench_cansim" || rc=1
echo "== CLI: hilbench sim turntable --listen can://, hilbench turntable --connect can://"
sh "$bin/cli.sh" "$bin/hilbench" || rc=1
echo "== bench_can"
"$bin/bench_can" --benchmark_min_time=0.3 --benchmark_counters_tabular=true --benchmark_color=false 2>&1 || rc=1
exit $rc
