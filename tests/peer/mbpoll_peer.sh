#!/usr/bin/env bash
# Independent peer: mbpoll (not hilbench's client) drives the simulated controller using only the
# addresses and scalings of turntable/REGISTERS.md. Usage: mbpoll_peer.sh HILBENCH_BINARY
set -euo pipefail
HB="$1"
OUT="$(mktemp)"
"$HB" sim turntable --listen modbus-tcp://127.0.0.1:0 --time-scale 20 >"$OUT" 2>&1 &
SIM=$!
trap 'kill $SIM 2>/dev/null || true; rm -f "$OUT"' EXIT
for _ in $(seq 100); do grep -q serving "$OUT" && break; sleep 0.05; done
PORT="$(sed -n 's/.*127\.0\.0\.1:\([0-9]*\).*/\1/p' "$OUT")"
[ -n "$PORT" ] || { echo "simulator did not start:"; cat "$OUT"; exit 1; }
mb() { mbpoll -m tcp -p "$PORT" -0 -1 -o 2 "$@" 127.0.0.1; }
# mbw OPTIONS... -- VALUES...: mbpoll takes the values to write after the host.
mbw() {
  local opts=()
  while [ "$1" != "--" ]; do opts+=("$1"); shift; done
  shift
  mbpoll -m tcp -p "$PORT" -0 -1 -o 2 "${opts[@]}" 127.0.0.1 "$@"
}
fail() { echo "FAIL: $*"; exit 1; }

# Identity: input 0x0000 = 0x4842, 0x0001 = 1.
ident="$(mb -t 3 -r 0 -c 2)"
grep -q '\[0\]:[[:space:]]*18498' <<<"$ident" || fail "magic: $ident"
grep -q '\[1\]:[[:space:]]*1$' <<<"$ident" || fail "version: $ident"

# Remote on (holding 0x0002), then pitch (axis 1) move to 20.000 deg at 50 deg/s, 100 deg/s^2:
# i32 mdeg high word first at holding 0x0210, then the command register 0x021F = 1 (move).
mbw -t 4 -r 2 -- 1 >/dev/null
mbw -t 4:int -B -r 528 -- 20000 50000 100000 >/dev/null
mbw -t 4 -r 543 -- 1 >/dev/null
for _ in $(seq 100); do
  pos="$(mb -t 3:int -B -r 276 -c 1 | sed -n 's/^\[276\]:[[:space:]]*//p')"
  [ "$pos" = "20000" ] && break
  sleep 0.02
done
[ "$pos" = "20000" ] || fail "pitch position after the move: '$pos' mdeg, expected 20000"
status="$(mb -t 3 -r 272 -c 1 | sed -n 's/^\[272\]:[[:space:]]*//p')"
(( status & 4 )) || fail "in-position bit not set: status $status"

# Beyond the +/-90 deg window: refused with exception 03 and nothing moves.
mbw -t 4:int -B -r 528 -- 120000 50000 100000 >/dev/null
if refused="$(mbw -t 4 -r 543 -- 1 2>&1)"; then fail "a 120 deg pitch move was accepted"; fi
grep -q 'Illegal data value' <<<"$refused" || fail "refusal not exception 03: $refused"
pos="$(mb -t 3:int -B -r 276 -c 1 | sed -n 's/^\[276\]:[[:space:]]*//p')"
[ "$pos" = "20000" ] || fail "the table moved after a refused command: $pos"
# hilbench's manual command against the same controller: a move, waited for, and the state printed.
out="$("$HB" turntable --connect "modbus-tcp://127.0.0.1:$PORT" move --axis yaw --target -30 --wait)"
grep -Eq '^yaw +-30\.000 +0\.000 +-30\.000 +idle +in-pos' <<<"$out" || fail "hilbench turntable move: $out"
grep -Eq '^pitch +20\.000' <<<"$out" || fail "hilbench turntable status: $out"
if "$HB" turntable --connect "modbus-tcp://127.0.0.1:$PORT" move --axis pitch --target 95 2>"$OUT.err"; then
  fail "hilbench turntable sent a move beyond the window"
fi
grep -q 'pitch: target 95.000 deg is outside the window \[-90.000, 90.000\] deg' "$OUT.err" || fail "$(cat "$OUT.err")"
rm -f "$OUT.err"
echo "mbpoll peer: identity, move, in-position and refusal as REGISTERS.md says; hilbench turntable too"
