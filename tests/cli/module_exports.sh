#!/bin/bash
# The executable and its two modules meet at one entry point each: the executable exports none of
# hilbench's own functions, and each module's only function of ours is its entry point (it links
# its own copy of what it uses, every symbol resolved when it is built). Template instances of the
# C++ library (weak, vague linkage) are left aside: every shared object exports those.
# usage: module_exports.sh HILBENCH PLOTS_MODULE STATION_MODULE
set -euo pipefail
exe=$1 plots=$2 view=$3
ours() { nm -DC --defined-only "$1" | awk '$2 ~ /^[TDBR]$/' | grep 'hilbench' || true; }
status=0
got=$(ours "$exe")
if [ -n "$got" ]; then
  echo "the executable exports hilbench symbols:"; echo "$got"; status=1
fi
check() {  # module, expected entry points (sorted, one per line)
  local got
  got=$(ours "$1" | awk '{print $3}' | sort)
  if [ "$got" != "$2" ]; then
    printf '%s exports\n%s\nnot\n%s\n' "$1" "$got" "$2"; status=1
  fi
}
check "$plots" "$(printf 'hilbench_render_control_chart\nhilbench_render_plots')"
check "$view" "hilbench_station_serve"
[ $status = 0 ] && echo "one entry point a module, none from the executable"
exit $status
