#!/usr/bin/env bash
# Runs the SocketCAN tests on a real Linux kernel.
#
#   tests/canvm/canvm.sh WORK_DIR GUEST_SCRIPT [FILE...]
#
# Where this kernel has CAN (a lab PC: socket(AF_CAN) works and vcan0 can be made), GUEST_SCRIPT runs
# here directly. Otherwise (this CI machine's kernel has no CAN at all) it boots Debian's own kernel
# under QEMU with an initramfs of static busybox, the CAN modules, can-utils, GUEST_SCRIPT and FILEs
# (programs get the shared libraries ldd names), runs GUEST_SCRIPT there and judges the result from
# the console. Nothing is installed: the kernel package is fetched with apt-get download into
# WORK_DIR and unpacked there. See ../shared/docs/can-vm.md for how this recipe was found.
#
# Exit status: GUEST_SCRIPT's, or 77 (ctest's skip) when QEMU cannot run at all, with the reason.
set -euo pipefail

work=$(realpath -m "$1")
guest_script=$(realpath "$2")
shift 2
files=()
for f in "$@"; do files+=("$(realpath "$f")"); done
mkdir -p "$work"

have_native_can() {
  [ "${HILBENCH_CANVM_FORCE:-}" = 1 ] && return 1
  python3 - <<'PY' 2>/dev/null
import socket, sys
try:
    socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
except OSError:
    sys.exit(1)
PY
}

if have_native_can; then
  if ! ip link show vcan0 >/dev/null 2>&1; then
    if ! { ip link add dev vcan0 type vcan && ip link set up vcan0; } 2>/dev/null; then
      echo "canvm: this kernel has CAN but vcan0 is missing and cannot be made (modprobe vcan as root?)" >&2
      exit 1
    fi
  fi
  echo "canvm: this kernel has CAN: running on the host's vcan0"
  # The same layout as in the guest: every FILE side by side in one folder.
  stage="$work/native"
  rm -rf "$stage" && mkdir -p "$stage"
  for f in "${files[@]}"; do ln -s "$f" "$stage/$(basename "$f")"; done
  cd "$stage"
  HILBENCH_GUEST_BIN="$stage" exec sh "$guest_script"
fi

qemu=$(command -v qemu-system-x86_64 || true)
if [ -z "$qemu" ]; then
  echo "canvm: SKIP: qemu-system-x86_64 is not installed (package qemu-system-x86), and this kernel has no CAN" >&2
  exit 77
fi
busybox=/bin/busybox
if ! file -L "$busybox" 2>/dev/null | grep -q 'statically linked'; then
  echo "canvm: static busybox missing (package busybox-static)" >&2
  exit 1
fi

# ---- Debian's kernel, fetched once into WORK_DIR/kernel ----
kdir="$work/kernel"
if [ ! -f "$kdir/vmlinux" ] || [ ! -d "$kdir/modules" ]; then
  mkdir -p "$kdir/dl"
  find_pkg() {
    { apt-cache depends linux-image-amd64 2>/dev/null || true; } |
      awk '/Depends: linux-image-[0-9]/ {print $2; exit}'
  }
  pkg=$(find_pkg)
  if [ -z "$pkg" ]; then  # empty package lists (a fresh container): read them once
    sudo=""
    [ "$(id -u)" = 0 ] || sudo="sudo -n"
    $sudo apt-get update -qq >/dev/null 2>&1 || true
    pkg=$(find_pkg)
  fi
  [ -n "$pkg" ] || { echo "canvm: apt-cache does not know linux-image-amd64 (apt-get update failed?)" >&2; exit 1; }
  echo "canvm: fetching $pkg (once)"
  (cd "$kdir/dl" && rm -f ./*.deb && apt-get download "$pkg" >/dev/null 2>"$kdir/dl/apt.err") || {
    echo "canvm: apt-get download $pkg failed:" >&2
    cat "$kdir/dl/apt.err" >&2
    exit 1
  }
  rm -rf "$kdir/root"
  dpkg -x "$kdir"/dl/*.deb "$kdir/root"
  vmlinuz=$(ls "$kdir"/root/boot/vmlinuz-*)
  # The uncompressed kernel boots faster (QEMU starts it through its PVH entry point): it is the xz
  # stream inside the bzImage.
  python3 - "$vmlinuz" "$kdir/vmlinux" <<'PY'
import lzma, sys
data = open(sys.argv[1], 'rb').read()
at = data.find(b'\xfd7zXZ\x00')
if at < 0:
    sys.exit('no xz stream in ' + sys.argv[1])
d = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
open(sys.argv[2], 'wb').write(d.decompress(data[at:]))
PY
  mkdir -p "$kdir/modules"
  moddir=$(ls -d "$kdir"/root/lib/modules/*)
  for m in can can-dev can-raw can-bcm vcan; do
    f=$(find "$moddir" -name "$m.ko*" | head -n1)
    [ -n "$f" ] || { echo "canvm: module $m not in $pkg" >&2; exit 1; }
    case "$f" in
      *.xz) xz -dc "$f" >"$kdir/modules/$m.ko" ;;
      *) cp "$f" "$kdir/modules/$m.ko" ;;
    esac
  done
  echo "$pkg" >"$kdir/package"
  rm -rf "$kdir/root" "$kdir/dl"
fi

# ---- initramfs ----
root="$work/initramfs"
rm -rf "$root"
mkdir -p "$root"/{bin,sbin,proc,sys,dev,tmp,lib,lib64,modules,guest}
cp "$busybox" "$root/bin/busybox"
for a in sh mount insmod ip poweroff sleep cat echo ls mkdir grep sed awk kill timeout rm wc head tail sync dmesg cut tr sort uniq; do
  ln -sf busybox "$root/bin/$a"
done
cp "$kdir"/modules/*.ko "$root/modules/"
copy_with_libs() {
  local f=$1 dest=$2
  cp "$f" "$dest/"
  ldd "$f" 2>/dev/null | awk '$2 == "=>" {print $3} $1 ~ /^\// {print $1}' | while read -r lib; do
    [ -f "$lib" ] || continue
    mkdir -p "$root$(dirname "$lib")"
    cp -L "$lib" "$root$lib"
  done
}
for tool in candump cansend cangen; do
  p=$(command -v "$tool" || true)
  [ -n "$p" ] && copy_with_libs "$p" "$root/bin"
done
for f in "${files[@]}"; do
  if [ -d "$f" ]; then
    cp -r "$f" "$root/guest/$(basename "$f")"
  elif [ -x "$f" ] && file -L "$f" | grep -q ELF; then
    copy_with_libs "$f" "$root/guest"
  else
    cp "$f" "$root/guest/"
  fi
done
cp "$guest_script" "$root/guest/run.sh"
cat >"$root/init" <<'INIT'
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mkdir -p /dev/pts && mount -t devpts devpts /dev/pts
mount -t tmpfs tmp /tmp
for m in can can-dev can-raw can-bcm vcan; do insmod /modules/$m.ko || echo "canvm-guest: insmod $m failed"; done
ip link set lo up
ip link add dev vcan0 type vcan && ip link set up vcan0
echo HILBENCH-CANVM-BEGIN
cd /guest
export HILBENCH_GUEST_BIN=/guest PATH=/guest:/bin
sh /guest/run.sh
rc=$?
echo
echo "HILBENCH-CANVM-RC=$rc"
sync
poweroff -f
INIT
chmod +x "$root/init"
(cd "$root" && find . | "$busybox" cpio -o -H newc 2>/dev/null | gzip -1 >"$work/initrd.cpio.gz")

# ---- boot ----
log="$work/console.log"
accel=tcg
[ -w /dev/kvm ] && [ "${HILBENCH_CANVM_KVM:-0}" = 1 ] && accel=kvm  # this host's KVM cannot boot a stock kernel
echo "canvm: booting $(cat "$kdir/package") under QEMU ($accel), console in $log"
start=$(date +%s.%N)
set +e
timeout "${HILBENCH_CANVM_TIMEOUT:-900}" "$qemu" -accel "$accel" -cpu max -m 1024 -smp 2 -nographic -no-reboot \
  -kernel "$kdir/vmlinux" -initrd "$work/initrd.cpio.gz" \
  -append 'console=ttyS0 quiet panic=-1 loglevel=3' </dev/null >"$log" 2>&1
qrc=$?
set -e
end=$(date +%s.%N)
tr -d '\r' <"$log" | sed -n '/HILBENCH-CANVM-BEGIN/,/^HILBENCH-CANVM-RC=/p' | sed '1d;$d' || true
rc=$(tr -d '\r' <"$log" | sed -n 's/^.*HILBENCH-CANVM-RC=\([0-9]*\).*/\1/p' | tail -n1)
awk -v a="$start" -v b="$end" 'BEGIN { printf "canvm: guest up and down in %.1f s\n", b - a }'
if [ -z "$rc" ]; then
  if grep -qi 'could not\|failed to\|qemu-system' "$log" && ! grep -q 'Linux version\|Run /init' "$log"; then
    echo "canvm: SKIP: QEMU could not start a guest here (exit $qrc):" >&2
    head -n 5 "$log" >&2
    exit 77
  fi
  echo "canvm: the guest gave no result (QEMU exit $qrc); console tail:" >&2
  tail -n 30 "$log" >&2
  exit 1
fi
exit "$rc"
