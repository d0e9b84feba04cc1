#!/usr/bin/env bash
# Create (once) the project's virtual environment in .venv and install the project with its test
# extras; on Linux also what the SocketCAN tests need (scripts/vcan-run.sh): the Debian packages
# user-mode-linux (a kernel with vcan that runs as a process), can-utils (candump, cansend) and
# kmod (insmod), each installed with apt-get only when missing, and the UML shim built from
# scripts/vcan/uml_xstate.c. Idempotent: a second call only re-checks.
# GCMPC_NO_APT=1 skips the apt-get step (the vcan tests then need vcan0 on the host).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
py="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip >/dev/null
.venv/bin/python -m pip install --quiet -e ".[test,dask]"

# --- SocketCAN test tools (Debian / Ubuntu) ---
vcan_packages=(user-mode-linux can-utils kmod)
if [ "$(uname -s)" = Linux ] && [ "${GCMPC_NO_APT:-0}" != 1 ] && command -v dpkg-query >/dev/null; then
  missing=()
  for p in "${vcan_packages[@]}"; do
    if ! dpkg-query -W -f '${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
      missing+=("$p")
    fi
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    if [ "$(id -u)" = 0 ]; then sudo=(); elif command -v sudo >/dev/null; then sudo=(sudo); else
      echo "setup: cannot install ${missing[*]} (not root, no sudo); the vcan tests need them" >&2
      sudo=(false)
    fi
    if [ "${sudo[0]:-}" != false ]; then
      echo "setup: apt-get install ${missing[*]}"
      apt_log="$(mktemp)"
      if ! { "${sudo[@]}" apt-get update -qq &&
             "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
               --no-install-recommends "${missing[@]}"; } >"$apt_log" 2>&1; then
        cat "$apt_log" >&2
        rm -f "$apt_log"
        echo "setup: apt-get install ${missing[*]} failed" >&2
        exit 1
      fi
      rm -f "$apt_log"
    fi
  fi
fi
if [ "$(uname -s)" = Linux ] && [ "$(uname -m)" = x86_64 ] && command -v cc >/dev/null; then
  shim=build/vcan/uml_xstate.so
  if [ ! -f "$shim" ] || [ "$shim" -ot scripts/vcan/uml_xstate.c ]; then
    mkdir -p build/vcan
    cc -O2 -Wall -Wextra -shared -fPIC -o "$shim" scripts/vcan/uml_xstate.c -ldl
  fi
fi
