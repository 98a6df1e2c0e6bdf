include(GoogleTest)

# Each module's tests: an executable linking that module alone (with what its CMake target declares)
# and GoogleTest, so a test, or a module, that reaches into a layer it does not declare fails to
# build. Test data and fixtures come in as compile definitions, not through the application's paths.
function(hilbench_module_tests name)
  cmake_parse_arguments(T "" "" "SOURCES;LINK" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LINK} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE HILBENCH_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
    HILBENCH_FIXTURES_DIR="${HILBENCH_FIXTURES_DIR}" HILBENCH_MAGNETIC_DIR="${HILBENCH_MAGNETIC_DIR}")
  gtest_discover_tests(${name} PROPERTIES LABELS unit DISCOVERY_TIMEOUT 30)
endfunction()
hilbench_module_tests(core_tests SOURCES unit/test_clock.cpp unit/test_io.cpp LINK hilbench_core)
hilbench_module_tests(app_tests SOURCES unit/test_csv.cpp LINK hilbench_app)
hilbench_module_tests(analysis_tests SOURCES unit/test_analysis.cpp LINK hilbench_analysis)
hilbench_module_tests(sensors_tests SOURCES unit/test_sensors.cpp LINK hilbench_sensors nlohmann_json::nlohmann_json)
# libmodbus itself: the tests also speak to the simulated controller as an outside client does.
hilbench_module_tests(turntable_tests SOURCES unit/test_turntable.cpp LINK hilbench_turntable PkgConfig::MODBUS)
hilbench_module_tests(bench_tests SOURCES unit/test_profile.cpp unit/test_verdict.cpp unit/test_runfiles.cpp
  unit/test_vocabulary.cpp unit/test_layout.cpp
  LINK hilbench_bench)

add_executable(integration_tests integration/test_run.cpp integration/test_faults.cpp)
find_package(PNG REQUIRED)
target_link_libraries(integration_tests PRIVATE hilbench_bench hilbench_station PkgConfig::HTTPLIB SQLite::SQLite3 PNG::PNG GTest::gtest GTest::gtest_main)
target_include_directories(integration_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
# Some tests drive the command line itself.
target_compile_definitions(integration_tests PRIVATE HILBENCH_CLI="$<TARGET_FILE:hilbench>")
add_dependencies(integration_tests hilbench)
gtest_discover_tests(integration_tests PROPERTIES LABELS integration DISCOVERY_TIMEOUT 30
  ENVIRONMENT XDG_DATA_HOME=${CMAKE_BINARY_DIR}/test-data)

# The CLI itself: the demo's path, end to end, and a malformed profile refused before anything moves.
add_test(NAME cli_field_json COMMAND hilbench field --lat 80 --lon 0 --alt 0 --date 2025-01-01)
set_tests_properties(cli_field_json PROPERTIES PASS_REGULAR_EXPRESSION "\"north_nT\": 6521\\.[56]")
add_test(NAME cli_bad_profile_refused COMMAND hilbench run ${CMAKE_SOURCE_DIR}/tests/data/bad_profile.yaml --sim --out ${CMAKE_BINARY_DIR}/bad_run)
set_tests_properties(cli_bad_profile_refused PROPERTIES PASS_REGULAR_EXPRESSION "bad_profile.yaml:5: move: unknown key 'pitch'")

# An independent Modbus peer (mbpoll) against the simulated controller, from REGISTERS.md alone.
add_test(NAME peer_mbpoll COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/peer/mbpoll_peer.sh $<TARGET_FILE:hilbench>)
set_tests_properties(peer_mbpoll PROPERTIES LABELS peer TIMEOUT 60)

# Outside clients against the simulated receiver (issue 35): Debian's gpsd and ubxtool against
# `hilbench sim bench` on the host's clock, then a hardware-path run on the receiver as gpsd left it.
add_test(NAME peer_gpsd COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/peer/gpsd_peer.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles/short.yaml ${CMAKE_BINARY_DIR}/peer_gpsd)
set_tests_properties(peer_gpsd PROPERTIES LABELS peer TIMEOUT 300 SKIP_RETURN_CODE 77)

# Every shipped profile on the hardware path against `sim bench` (issue 30), and a bench whose line
# garbles frames failing mag_samples_lost. Wall-clock runs, in three parts on benches of their own
# so that they run beside each other (~3 min each): the shift (every shipped profile but
# calibration, one after another on one bench, as units follow each other), calibration alone, the
# garbling line.
foreach(part shift calibration dropping)
  add_test(NAME hardware_profiles_${part} COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/peer/hardware_profiles.py
           $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles ${CMAKE_CURRENT_SOURCE_DIR}/data/sim_dropping.yaml
           ${CMAKE_BINARY_DIR}/hardware_profiles_${part} ${part})
  set_tests_properties(hardware_profiles_${part} PROPERTIES LABELS "peer;hardware" TIMEOUT 900)
endforeach()

# The table never moves unattended; one process owns a bench (issue 31): kill, SIGHUP, status and
# a second run against `sim bench`, separate processes.
# hilbench doctor against sim bench: a ready bench, and each fault named (tests/peer/doctor_peer.py).
add_test(NAME doctor_peer COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/peer/doctor_peer.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles/short.yaml ${CMAKE_BINARY_DIR}/doctor_peer)
set_tests_properties(doctor_peer PROPERTIES LABELS "peer" TIMEOUT 600)

add_test(NAME bench_owner COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/peer/bench_owner.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles ${CMAKE_CURRENT_SOURCE_DIR}/data/owner_spin.yaml
         ${CMAKE_BINARY_DIR}/bench_owner)
set_tests_properties(bench_owner PROPERTIES LABELS "peer;hardware" TIMEOUT 900)

# junit.xml read by a consumer (python3-junitparser) and validated against the Jenkins schema.
add_test(NAME records_junit COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/records/test_junit.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/data
         ${CMAKE_BINARY_DIR}/records_junit)
set_tests_properties(records_junit PROPERTIES LABELS records TIMEOUT 300)

# Benchmarks: figures, never pass/fail on timing. ctest runs each briefly so they keep working.
add_executable(bench_turntable bench/bench_turntable.cpp)
target_link_libraries(bench_turntable PRIVATE hilbench_turntable PkgConfig::MODBUS benchmark::benchmark benchmark::benchmark_main)
add_test(NAME bench_turntable_smoke COMMAND bench_turntable --benchmark_min_time=0.05)
set_tests_properties(bench_turntable_smoke PROPERTIES LABELS benchmark)

add_executable(bench_calibration bench/bench_calibration.cpp)
target_link_libraries(bench_calibration PRIVATE hilbench_analysis hilbench_app benchmark::benchmark)
add_test(NAME bench_calibration_smoke COMMAND bench_calibration --benchmark_min_time=0.01)
set_tests_properties(bench_calibration_smoke PROPERTIES LABELS benchmark)

# hilbench calibrate: the JSON contract of issue 6, and a CSV with text in it refused with its line.
add_test(NAME cli_calibrate_ellipsoid COMMAND hilbench calibrate --input ${CMAKE_CURRENT_SOURCE_DIR}/data/mag_sphere.csv
         --method ellipsoid --output ${CMAKE_BINARY_DIR}/cal_ellipsoid.json --force)
add_test(NAME cli_calibrate_json_contract COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_calibration_json.py
         ${CMAKE_BINARY_DIR}/cal_ellipsoid.json)
set_tests_properties(cli_calibrate_json_contract PROPERTIES DEPENDS cli_calibrate_ellipsoid)
# calibrate uses the field it is given (every method's radius gate, the offset gate in known units)
# and exits 1 when a gate fails, 2 on a usage error (issue 30).
add_test(NAME cli_calibrate_gates COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/calibrate_gates.py
         $<TARGET_FILE:hilbench> ${CMAKE_CURRENT_SOURCE_DIR}/data/mag_sphere.csv ${CMAKE_BINARY_DIR}/cli_calibrate_gates)
add_test(NAME cli_filter_timing COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/filter_timing.py
         $<TARGET_FILE:hilbench> ${CMAKE_BINARY_DIR}/cli_filter_timing)
add_test(NAME cli_calibrate_bad_csv COMMAND hilbench calibrate --input ${CMAKE_CURRENT_SOURCE_DIR}/data/mag_bad.csv
         --method paper --output ${CMAKE_BINARY_DIR}/cal_bad.json --force)
set_tests_properties(cli_calibrate_bad_csv PROPERTIES PASS_REGULAR_EXPRESSION "mag_bad.csv:6: column 'my': not a number: 'abc'")

add_executable(bench_decoders bench/bench_decoders.cpp)
target_link_libraries(bench_decoders PRIVATE hilbench_sensors hilbench_app benchmark::benchmark)
add_test(NAME bench_decoders_smoke COMMAND bench_decoders --benchmark_min_time=0.01)
set_tests_properties(bench_decoders_smoke PROPERTIES LABELS benchmark)

add_executable(bench_filter bench/bench_filter.cpp)
target_link_libraries(bench_filter PRIVATE hilbench_analysis benchmark::benchmark benchmark::benchmark_main)
add_test(NAME bench_filter_smoke COMMAND bench_filter --benchmark_min_time=0.01)
set_tests_properties(bench_filter_smoke PROPERTIES LABELS benchmark)

# hilbench decode on gpsd's real capture. Its '#' header lines are no NMEA; one of them reads
# "$GLGSV  for GLONASS sats, and $GPGSV for GNSS sats": one torn and one bad sentence, and no more.
# 24 fixes: the 23 whole epochs and the one the capture starts in the middle of (GSV and GLL only).
add_test(NAME cli_decode_bn250_capture COMMAND hilbench decode --sensor bn250 --input ${HILBENCH_FIXTURES_DIR}/gnss/neo-m8n.log
         --output ${CMAKE_BINARY_DIR}/neo-m8n.csv --force)
set_tests_properties(cli_decode_bn250_capture PROPERTIES PASS_REGULAR_EXPRESSION "293 sentences with a good checksum \\(GGA 23, GLL 23, GSA 44, GSV 157, RMC 23, VTG 23\\), 1 bad checksums \\(not used\\).* 24 fixes")

# The CLI run end to end with its report (ctest runs under xvfb-run: VTK needs an X server).
add_test(NAME cli_run_clean COMMAND ${CMAKE_COMMAND} -E rm -rf ${CMAKE_BINARY_DIR}/cli_run)
set_tests_properties(cli_run_clean PROPERTIES FIXTURES_SETUP cli_run)
add_test(NAME cli_run_report COMMAND hilbench run ${HILBENCH_FIXTURES_DIR}/profiles/short.yaml --sim --quiet
         --out ${CMAKE_BINARY_DIR}/cli_run --db "")
set_tests_properties(cli_run_report PROPERTIES FIXTURES_REQUIRED cli_run RUN_SERIAL TRUE
                     PASS_REGULAR_EXPRESSION "verdict: PASS.*report: .*cli_run/report.html \\(17 plots\\)")

# A command that draws nothing loads no VTK library (the plots are a module loaded on demand), one
# that talks to no PostgreSQL server no libpq (opened for a postgresql:// URI only), and one that
# serves no page neither cpp-httplib nor OpenSSL's TLS (the station view is a module too): the
# dynamic loader's own list of what it opened, for `field`.
add_test(NAME cli_field_loads_no_vtk COMMAND ${CMAKE_COMMAND} -E env LD_DEBUG=files
         $<TARGET_FILE:hilbench> field --lat 40 --lon 116 --date 2026-06-01)
set_tests_properties(cli_field_loads_no_vtk PROPERTIES PASS_REGULAR_EXPRESSION "total_nT"
                     FAIL_REGULAR_EXPRESSION "libvtk|libpq|libcpp-httplib|libssl")
# `station` loads its module (whole in itself: a symbol it lacked would fail the load, naming it):
# its own error for a folder without profiles proves it ran.
add_test(NAME cli_station_loads_its_module COMMAND ${CMAKE_COMMAND} -E env LD_DEBUG=files
         $<TARGET_FILE:hilbench> station --sim --listen 127.0.0.1:0 --db ""
         --profiles ${CMAKE_CURRENT_SOURCE_DIR}/unit --runs ${CMAKE_BINARY_DIR}/test-data/station-runs)
set_tests_properties(cli_station_loads_its_module PROPERTIES
                     PASS_REGULAR_EXPRESSION "libhilbench_station_view.so.*station: no profile to offer"
                     FAIL_REGULAR_EXPRESSION "cannot load|undefined symbol")

# The modules meet the executable at their entry points alone (docs/station-view.md).
add_test(NAME cli_modules_export_their_entry_points COMMAND bash
         ${CMAKE_CURRENT_SOURCE_DIR}/cli/module_exports.sh $<TARGET_FILE:hilbench>
         $<TARGET_FILE:hilbench_plots> $<TARGET_FILE:hilbench_station_view>)
set_tests_properties(cli_modules_export_their_entry_points PROPERTIES
                     PASS_REGULAR_EXPRESSION "one entry point a module, none from the executable")

# Not under the sanitizers (their own SEGV report replaces this one): no label they run.
add_test(NAME cli_crash_report COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/crash_report.sh
         $<TARGET_FILE:hilbench> ${CMAKE_BINARY_DIR}/cli_crash_report)
set_tests_properties(cli_crash_report PROPERTIES TIMEOUT 60)
add_test(NAME cli_duplicate_serial COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/duplicate_serial.sh
         $<TARGET_FILE:hilbench> ${CMAKE_BINARY_DIR}/cli_duplicate_serial)
set_tests_properties(cli_duplicate_serial PROPERTIES TIMEOUT 120)

add_executable(bench_run bench/bench_run.cpp)
target_link_libraries(bench_run PRIVATE hilbench_bench benchmark::benchmark benchmark::benchmark_main)
target_include_directories(bench_run PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})

# Fuzz targets (decoders, loaders, the controller; clang libFuzzer + ASan/UBSan, built apart): a
# short run here, a longer one by hand (tests/fuzz/run.sh 600, or tests/fuzz/run.sh 0 10000000).
add_test(NAME fuzz_short COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/run.sh 10)
set_tests_properties(fuzz_short PROPERTIES LABELS fuzz TIMEOUT 600
                     ENVIRONMENT HILBENCH_FUZZ_BUILD=${CMAKE_BINARY_DIR}/fuzz)

# SocketCAN on a real kernel: test_can (and the can-utils peer, and the CAN benchmark) run inside a
# QEMU guest booting Debian's kernel (tests/canvm/canvm.sh), or on this host's vcan0 when it has CAN.
add_executable(test_can can/test_can.cpp)
target_link_libraries(test_can PRIVATE hilbench_bench GTest::gtest GTest::gtest_main)
add_executable(hilbench_cansim can/cansim.cpp)
target_link_libraries(hilbench_cansim PRIVATE hilbench_turntable)
add_executable(bench_can bench/bench_can.cpp)
target_link_libraries(bench_can PRIVATE hilbench_turntable benchmark::benchmark)
add_test(NAME can_kernel_vm
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/canvm/canvm.sh ${CMAKE_BINARY_DIR}/canvm
                 ${CMAKE_CURRENT_SOURCE_DIR}/can/guest.sh
                 $<TARGET_FILE:test_can> $<TARGET_FILE:hilbench_cansim> $<TARGET_FILE:bench_can>
                 ${CMAKE_CURRENT_SOURCE_DIR}/can/peer.sh ${CMAKE_CURRENT_SOURCE_DIR}/can/cli.sh
                 $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR} ${HILBENCH_MAGNETIC_DIR})
# RUN_SERIAL: the emulated guest takes a whole core, and its tests run the table at 10x real time.
set_tests_properties(can_kernel_vm PROPERTIES LABELS can TIMEOUT 900 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE)

# hilbench decode on the golden HMR2300R streams (tests/data/hmr2300r/make_golden.py), format
# detected, output compared with the expected samples.
foreach(fmt binary ascii)
  add_test(NAME cli_decode_hmr2300r_golden_${fmt}
           COMMAND hilbench decode --sensor hmr2300r --input ${CMAKE_CURRENT_SOURCE_DIR}/data/hmr2300r/${fmt}.bin
                   --output ${CMAKE_BINARY_DIR}/golden_${fmt}.csv --force)
  add_test(NAME cli_decode_hmr2300r_golden_${fmt}_compare
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/data/hmr2300r/compare.py
                   ${CMAKE_BINARY_DIR}/golden_${fmt}.csv ${CMAKE_CURRENT_SOURCE_DIR}/data/hmr2300r/${fmt}.csv)
  set_tests_properties(cli_decode_hmr2300r_golden_${fmt}_compare PROPERTIES DEPENDS cli_decode_hmr2300r_golden_${fmt})
endforeach()
# A decode onto a full disk (/dev/full) fails naming the file; it once exited 0 with a short CSV.
foreach(sensor hmr2300r bn250)
  if(sensor STREQUAL "hmr2300r")
    set(_capture ${CMAKE_CURRENT_SOURCE_DIR}/data/hmr2300r/binary.bin)
  else()
    set(_capture ${HILBENCH_FIXTURES_DIR}/gnss/neo-m8n.log)
  endif()
  add_test(NAME cli_decode_${sensor}_full_disk
           COMMAND bash -c "! \"$0\" decode --sensor ${sensor} --input ${_capture} --output /dev/full --force"
                   $<TARGET_FILE:hilbench>)
  set_tests_properties(cli_decode_${sensor}_full_disk PROPERTIES
                       PASS_REGULAR_EXPRESSION "hilbench: /dev/full: write failed \\(No space left on device\\)")
endforeach()

# The station stays reachable: slow-loris connections, a per-address cap, Host and token checks.
add_test(NAME station_guard COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/station/test_station_guard.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles ${CMAKE_BINARY_DIR}/station_guard)
set_tests_properties(station_guard PROPERTIES LABELS "integration" TIMEOUT 120)

# Installed without the source tree: cmake --install into a prefix moved elsewhere, and the .deb
# (cpack; its contents unpacked), each running the acceptance profile with the trees hidden.
add_test(NAME install_tree COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/install/test_install.py
         ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties(install_tree PROPERTIES LABELS "integration" TIMEOUT 900)

# The libraries for another project (cmake --install --component dev, find_package(hilbench)) and
# the program's build with BUILD_TESTING=OFF and no GoogleTest to find (tests/install/test_dev.sh).
add_test(NAME install_dev COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install/test_dev.sh ${CMAKE_SOURCE_DIR}
         ${CMAKE_BINARY_DIR} ${CMAKE_BINARY_DIR}/install_dev)
set_tests_properties(install_dev PROPERTIES LABELS "integration" TIMEOUT 300)

# A PostgreSQL server gone silent (tests/records/test_hung_db.py speaks the protocol's start): a run
# and the station view go on without it.
add_test(NAME records_hung_db COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/records/test_hung_db.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles/short.yaml
         ${HILBENCH_FIXTURES_DIR}/profiles ${CMAKE_BINARY_DIR}/records_hung_db)
set_tests_properties(records_hung_db PROPERTIES LABELS "records" TIMEOUT 600)

# The station view in a real browser: Debian's chromium through chromium-driver and selenium
# (./hilbench installs them); screenshots in build/tests/station_view/.
add_test(NAME station_view_browser
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/station/test_station_view.py
          --hilbench $<TARGET_FILE:hilbench> --out ${CMAKE_BINARY_DIR}/tests/station_view)
set_tests_properties(station_view_browser PROPERTIES LABELS browser TIMEOUT 900)
# A shift of units at the station (issue 33): scans in a row with no click, a scan during a run
# refused, the four-unit table's tiles, steps and grouped measurements; screenshots beside the above.
add_test(NAME station_shift_browser
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/station/test_station_shift.py
          --hilbench $<TARGET_FILE:hilbench> --fixtures ${HILBENCH_FIXTURES_DIR}
          --out ${CMAKE_BINARY_DIR}/tests/station_view)
set_tests_properties(station_shift_browser PROPERTIES LABELS browser TIMEOUT 900)

# The production record on SQLite and on a PostgreSQL server of the suite's own (issue 14): the
# server is a ctest fixture (initdb into a folder under /tmp, a Unix socket there, no TCP; as the
# postgres user when root) started before and stopped after the tests that need it.
string(MD5 _pg_tag "${CMAKE_BINARY_DIR}")
string(SUBSTRING "${_pg_tag}" 0 10 _pg_tag)
set(HILBENCH_TEST_PG_DIR /tmp/hilbench-pg-${_pg_tag})
set(HILBENCH_TEST_PG "postgresql:///hilbench?host=${HILBENCH_TEST_PG_DIR}&user=hilbench")
add_test(NAME records_pg_start COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/records/pg_server.sh start ${HILBENCH_TEST_PG_DIR})
add_test(NAME records_pg_stop COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/records/pg_server.sh stop ${HILBENCH_TEST_PG_DIR})
set_tests_properties(records_pg_start PROPERTIES FIXTURES_SETUP records_pg LABELS records TIMEOUT 120)
set_tests_properties(records_pg_stop PROPERTIES FIXTURES_CLEANUP records_pg LABELS records)

add_executable(records_tests records/test_records.cpp)
target_link_libraries(records_tests PRIVATE hilbench_records SQLite::SQLite3 GTest::gtest GTest::gtest_main)
# The sanitizer pass (./hilbench test, build-asan/) runs these too.
gtest_discover_tests(records_tests PROPERTIES LABELS records FIXTURES_REQUIRED records_pg
  ENVIRONMENT "HILBENCH_TEST_PG=${HILBENCH_TEST_PG}" RESOURCE_LOCK records_pg DISCOVERY_TIMEOUT 30)

# Eight stations in parallel into one server, 25 runs each; then again with the server stopped in
# the middle and started again (the outbox drains); the statistics against Python's own.
add_test(NAME records_eight_stations COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/records/test_stations.py
         $<TARGET_FILE:hilbench> ${CMAKE_SOURCE_DIR}/tests/data/records_tiny.yaml ${CMAKE_CURRENT_SOURCE_DIR}/records/pg_server.sh
         ${HILBENCH_TEST_PG_DIR} ${CMAKE_BINARY_DIR}/records_stations)
set_tests_properties(records_eight_stations PROPERTIES LABELS records FIXTURES_REQUIRED records_pg
                     RESOURCE_LOCK records_pg TIMEOUT 900)

add_test(NAME records_cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/records/test_cli.py
         $<TARGET_FILE:hilbench> ${HILBENCH_FIXTURES_DIR}/profiles/short.yaml ${HILBENCH_FIXTURES_DIR}
         ${CMAKE_CURRENT_SOURCE_DIR}/records/pg_server.sh ${HILBENCH_TEST_PG_DIR} ${CMAKE_BINARY_DIR}/records_cli)
set_tests_properties(records_cli PROPERTIES LABELS records FIXTURES_REQUIRED records_pg RESOURCE_LOCK records_pg TIMEOUT 300)

add_executable(bench_records bench/bench_records.cpp)
target_link_libraries(bench_records PRIVATE hilbench_records benchmark::benchmark)
add_test(NAME bench_records_smoke COMMAND bench_records --benchmark_min_time=0.01)
set_tests_properties(bench_records_smoke PROPERTIES LABELS "benchmark;records" FIXTURES_REQUIRED records_pg
                     RESOURCE_LOCK records_pg ENVIRONMENT "HILBENCH_TEST_PG=${HILBENCH_TEST_PG};HILBENCH_BENCH_RUNS=2000")

# The long-run memory benchmark (tests/bench/soak_rss.py) on 72 simulated seconds: the script and
# the run it measures still work together (the figures come from --hours 1 and 8, README).
add_test(NAME soak_rss_smoke COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/bench/soak_rss.py
         --hours 0.02 --compress --hilbench $<TARGET_FILE:hilbench>)
set_tests_properties(soak_rss_smoke PROPERTIES LABELS benchmark
                     PASS_REGULAR_EXPRESSION "peak RSS [0-9]+ MB.*derived CSVs \\(compressed\\) [0-9.]+ MB.*filtered.csv.gz")

# No test writes into the user's own data folder (the default results database and outbox).
get_property(_hilbench_tests DIRECTORY PROPERTY TESTS)
set_property(TEST ${_hilbench_tests} APPEND PROPERTY ENVIRONMENT XDG_DATA_HOME=${CMAKE_BINARY_DIR}/test-data)

# A fresh clone's ctest knows no test's time yet and would start them in the order above: the long
# ones first, so that the short ones fill the other slot beside them (seconds on the 2-core VM).
set_tests_properties(hardware_profiles_shift PROPERTIES COST 200)
set_tests_properties(hardware_profiles_calibration PROPERTIES COST 190)
set_tests_properties(fuzz_short PROPERTIES COST 120)
set_tests_properties(station_shift_browser PROPERTIES COST 90)
set_tests_properties(records_eight_stations PROPERTIES COST 80)
set_tests_properties(bench_owner PROPERTIES COST 60)
set_tests_properties(doctor_peer PROPERTIES COST 60)
set_tests_properties(peer_gpsd PROPERTIES COST 45)
set_tests_properties(hardware_profiles_dropping PROPERTIES COST 40)
set_tests_properties(station_view_browser PROPERTIES COST 40)
