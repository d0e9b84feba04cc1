#!/usr/bin/env bash
# Run COMMAND... on a machine where SocketCAN vcan0 exists, and return its exit status.
#
#   bash scripts/vcan-run.sh COMMAND [ARG...]
#
# * vcan0 already up on the host: COMMAND runs directly.
# * the host kernel has AF_CAN but no vcan0, and we are root: vcan0 is created for the run
#   (modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0) and deleted afterwards.
# * the host kernel has no AF_CAN (our machines): COMMAND runs inside a throwaway user-mode Linux
#   kernel (Debian's user-mode-linux, its can / can-raw / vcan modules) whose root is the host's
#   root, so the project, its .venv and every other path are the same; vcan0 and vcan1 are up
#   there. The caller's environment and working directory are passed in; COMMAND's stdout and
#   stderr come out on this script's stdout. The kernel is powered off when COMMAND ends, and is
#   killed with every process it started after VCAN_RUN_TIMEOUT seconds (default 900).
#
# VCAN_RUN_MODE=uml forces the UML kernel (auto: choose as above). Everything it needs is installed
# by scripts/setup.sh (apt: user-mode-linux, can-utils; the LD_PRELOAD shim of
# scripts/vcan/uml_xstate.c, built into build/vcan/).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -eq 0 ]; then
  echo "usage: bash scripts/vcan-run.sh COMMAND [ARG...]" >&2
  exit 2
fi
mode="${VCAN_RUN_MODE:-auto}"
timeout_s="${VCAN_RUN_TIMEOUT:-900}"

host_af_can() {  # the host kernel opens a raw CAN socket
  python3 -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' \
    2>/dev/null
}

if [ "$mode" = auto ] && [ -d /sys/class/net/vcan0 ]; then
  exec "$@"
fi
if [ "$mode" = auto ] && host_af_can && [ "$(id -u)" = 0 ] && modprobe vcan 2>/dev/null; then
  ip link add dev vcan0 type vcan
  trap 'ip link del dev vcan0 2>/dev/null || true' EXIT
  ip link set up vcan0
  status=0
  "$@" || status=$?
  exit "$status"
fi

# --- user-mode Linux ---
uml="$(command -v linux.uml || true)"
modules="$(ls -d /usr/lib/uml/modules/*/ 2>/dev/null | sort -V | tail -n 1)"
shim="$here/build/vcan/uml_xstate.so"
if [ -z "$uml" ] || [ -z "$modules" ] || [ ! -f "$modules/kernel/drivers/net/can/vcan.ko" ]; then
  echo "vcan-run: no vcan0 here and no user-mode-linux with vcan; run scripts/setup.sh" >&2
  exit 2
fi
if [ ! -f "$shim" ] || [ "$shim" -ot "$here/scripts/vcan/uml_xstate.c" ]; then
  mkdir -p "$(dirname "$shim")"
  cc -O2 -Wall -shared -fPIC -o "$shim" "$here/scripts/vcan/uml_xstate.c" -ldl
fi

run_dir="$(mktemp -d "${TMPDIR:-/tmp}/vcan-run.XXXXXX")"
pgid=""     # process group of timeout (setsid)
uml_pid=""  # the kernel's main process: it makes its own process group for its host processes
cleanup() {
  if [ -n "$uml_pid" ] && kill -0 "$uml_pid" 2>/dev/null; then
    kill -TERM "$uml_pid" 2>/dev/null || true  # UML ends its host processes on SIGTERM
    for _ in 1 2 3 4 5 6 7 8 9 10; do
      kill -0 "$uml_pid" 2>/dev/null || break
      sleep 0.5
    done
  fi
  for g in "$pgid" "$uml_pid"; do  # whatever is left of either group, by its id
    if [ -n "$g" ]; then kill -KILL -- "-$g" 2>/dev/null || true; fi
  done
  rm -rf "$run_dir"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

printf '%q ' "$@" >"$run_dir/cmd"
pwd >"$run_dir/cwd"
# the caller's exported variables, less read-only ones and those that belong to this shell
export -p | grep -v -E '^declare -[a-zA-Z]*r' |
  grep -v -E '^declare -x (LD_PRELOAD|PWD|OLDPWD|SHLVL|_)(=|$)' >"$run_dir/env" || true

# The kernel's memory is a sparse host file; mem is its upper bound, not an allocation.
# setsid: the kernel gets its own process group (timeout keeps it), so cleanup reaches it all.
setsid timeout -k 10 "$timeout_s" env LD_PRELOAD="$shim" "$uml" \
  mem="${VCAN_UML_MEM:-4G}" root=/dev/root rootfstype=hostfs rootflags=/ rw loglevel=1 \
  init="$here/scripts/vcan/uml-init.sh" VCAN_RUN_DIR="$run_dir" VCAN_UML_MODULES="${modules%/}" \
  con0=null,fd:4 con=null ssl0=null,fd:3 ssl=null \
  </dev/null 3>&1 4>"$run_dir/uml.out" >>"$run_dir/uml.out" 2>&1 &
pgid=$!
for _ in $(seq 100); do  # timeout's child (env, then exec'd linux.uml) appears at once
  uml_pid="$(pgrep -P "$pgid" | head -n 1 || true)"
  [ -n "$uml_pid" ] && break
  kill -0 "$pgid" 2>/dev/null || break
  sleep 0.1
done
uml_status=0
wait "$pgid" || uml_status=$?
if [ -f "$run_dir/rc" ]; then
  exit "$(cat "$run_dir/rc")"
fi
tail -n 20 "$run_dir/uml.out" >&2
if [ "$uml_status" = 124 ] || [ "$uml_status" = 137 ]; then
  echo "vcan-run: timed out after ${timeout_s} s; the UML kernel was killed" >&2
else
  echo "vcan-run: the UML kernel ended (status $uml_status) before the command finished" >&2
fi
exit 125
