#!/bin/bash
# PID 1 of the throwaway user-mode Linux kernel booted by scripts/vcan-run.sh (never run it on a
# host). The host's root is this kernel's root (hostfs), so the project and its .venv are at the
# same paths. It mounts the kernel's own /proc, /sys, /dev/shm, loads the CAN modules of the UML
# package, creates vcan0 and vcan1, runs the command that vcan-run.sh left in $VCAN_RUN_DIR (with
# the caller's environment and working directory), writes its exit status there and powers off.
# VCAN_RUN_DIR and VCAN_UML_MODULES come from the kernel command line.
set -u
PATH=/usr/sbin:/usr/bin:/sbin:/bin
run_dir=$VCAN_RUN_DIR
status=70  # EX_SOFTWARE: the set-up below failed before the command ran

finish() {
  echo "$status" >"$run_dir/rc.tmp" && mv "$run_dir/rc.tmp" "$run_dir/rc"
  sync
  # power off at once (PID 1 must never return): the magic SysRq key, reboot(2) with
  # LINUX_REBOOT_CMD_POWER_OFF if that fails
  echo o >/proc/sysrq-trigger
  sleep 2
  python3 -c 'import ctypes; ctypes.CDLL(None).reboot(0x4321FEDC)' 2>/dev/null
  sleep 10
}
trap finish EXIT

setup() {
  mount -t proc proc /proc || return 1
  mount -t sysfs sysfs /sys || return 1
  mkdir -p /dev/shm /dev/pts && mount -t tmpfs -o mode=1777 tmpfs /dev/shm &&
    mount -t devpts devpts /dev/pts || return 1
  ip link set lo up || return 1
  local m
  for m in drivers/net/can/dev/can-dev drivers/net/can/vcan net/can/can net/can/can-raw \
           net/can/can-bcm; do
    insmod "$VCAN_UML_MODULES/kernel/$m.ko" || return 1
  done
  for m in vcan0 vcan1; do
    ip link add dev "$m" type vcan && ip link set up "$m" || return 1
  done
}

# Output goes to the serial line ttyS0, which vcan-run.sh connects to its stdout; the kernel's
# own messages stay on the console (a log file). Bytes pass unchanged (no CR before LF).
if [ -c /dev/ttyS0 ]; then
  exec >/dev/ttyS0 2>&1
  stty -onlcr 2>/dev/null
fi
if ! setup; then
  echo "vcan-run: setting up vcan inside the UML kernel failed" >&2
  exit
fi
# shellcheck disable=SC1091  # written by vcan-run.sh: `export -p` of the caller
source "$run_dir/env"
cd "$(cat "$run_dir/cwd")" || exit
# through a pipe, as on a CI host: the console is a tty, the command's output should not think so
eval "$(cat "$run_dir/cmd")" </dev/null 2>&1 | cat
status=${PIPESTATUS[0]}
exit
