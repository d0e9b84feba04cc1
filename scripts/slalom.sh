#!/usr/bin/env bash
# The main job: set up .venv and run the paper's slalom on the bench with the GCMPC
# (plant FMU built if missing, in-process virtual CAN bus). Extra arguments go to `gcmpc-bench run`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
# a first run computes the 350 designs of the slalom's schedule on every core
export GCMPC_DESIGN_JOBS="${GCMPC_DESIGN_JOBS:-$(nproc)}"
.venv/bin/gcmpc-bench run slalom "$@"
