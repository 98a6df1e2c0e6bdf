# can-utils as an independent peer of the simulated CiA 402 drives: SDOs typed by hand with
# cansend, the replies read back with candump, checked byte by byte against CiA 301/402.
#   peer.sh PATH/TO/hilbench_cansim
sim=$1
fail=0
"$sim" vcan0 >/tmp/cansim.out 2>&1 &
simpid=$!
sleep 0.3
expect() {  # expect NAME REQUEST REPLY-ID REPLY-BYTES
  candump -n 1 -T 2000 -L "vcan0,$3:7FF" >/tmp/candump.out 2>&1 &
  dump=$!
  sleep 0.1
  cansend vcan0 "$2"
  wait $dump
  got=$(awk '{print $3}' /tmp/candump.out)
  if [ "$got" = "$3#$4" ]; then
    echo "peer: ok   $1: cansend $2 -> candump $got"
  else
    echo "peer: FAIL $1: cansend $2 -> candump '$got', expected $3#$4"
    fail=1
  fi
}
# Upload 0x1000:00 device type: 0x00020192 (CiA 402 drive, servo), expedited 4 bytes (0x43).
expect "device type" 601#4000100000000000 581 4300100092010200
# Upload 0x607D:02 software position limit max of node 2 (pitch): 90000 mdeg = 0x00015F90.
expect "pitch max limit" 602#407D600200000000 582 437D6002905F0100
# Download 0x6081:00 profile velocity = 20000 inc/s (0x4E20), 4 bytes (0x23): confirmed with 0x60.
expect "write profile velocity" 601#23816000204E0000 581 6081600000000000
# A read-only object written: abort 0x06010002.
expect "write read-only" 601#2B41600000000000 581 8041600002000106
# An object that does not exist: abort 0x06020000.
expect "missing object" 603#4000300000000000 583 8000300000000206
kill $simpid 2>/dev/null
exit $fail
