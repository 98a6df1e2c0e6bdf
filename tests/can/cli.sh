# The CLI's CAN paths in the guest: simulated drives served by `hilbench sim turntable --listen
# can://vcan0`, driven by `hilbench turntable --connect can://vcan0` (one process per command, as a
# person would).   cli.sh PATH/TO/hilbench
# The drives at real time: a manual command's watchdog is scaled by the controller's pace, which CAN
# cannot read (the drives carry no time), so at --time-scale 5 a 1 s watchdog was 0.2 s of the
# guest's time, one heartbeat period, and a loaded host tripped it (CI, 2026-12-24).
hb=$1
uri="can://vcan0?nodes=71,72,73"
fail=0
"$hb" sim turntable --listen "$uri" --time-scale 1 >/tmp/cli_sim.out 2>&1 &
sim=$!
# It serves once it says so (loading its libraries takes a while in the emulated guest).
for i in $(seq 100); do grep -q serving /tmp/cli_sim.out 2>/dev/null && break; sleep 0.1; done
check() {  # check NAME PATTERN COMMAND...
  name=$1 pattern=$2
  shift 2
  out=$("$@" 2>&1)
  if echo "$out" | grep -Eq "$pattern"; then
    echo "cli: ok   $name"
  else
    echo "cli: FAIL $name: expected '$pattern' in:"
    echo "$out" | sed 's/^/    /'
    fail=1
  fi
}
check "sim serves" "simulated CiA 402 drives serving can://vcan0\?nodes=71,72,73" cat /tmp/cli_sim.out
check "status" "pitch +0\.000 +0\.000" "$hb" turntable --connect "$uri" status
check "move pitch to 12.5 deg" "pitch +12\.500 +0\.000 +12\.500 +idle +in-pos" "$hb" turntable --connect "$uri" move --axis pitch --target 12.5 --rate 50 --accel 200 --wait
check "refused beyond the limit" "outside the window" "$hb" turntable --connect "$uri" move --axis pitch --target 120
check "no such bus" "no such interface" "$hb" turntable --connect "can://nosuch0" status
kill $sim 2>/dev/null
exit $fail
