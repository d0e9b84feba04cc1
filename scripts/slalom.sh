#!/usr/bin/env bash
# The main job: set up .venv and run the paper's slalom on the bench with the GCMPC
# (plant FMU built if missing, in-process virtual CAN bus). Extra arguments go to `gcmpc-bench run`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
.venv/bin/gcmpc-bench run slalom "$@"
