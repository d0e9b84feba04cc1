#!/usr/bin/env bash
# The project's test command: set up .venv (and the SocketCAN test tools), build the plant FMUs
# (a no-op when up to date), lint, run the test suite without the vcan-marked tests, then the
# vcan-marked tests in a kernel with SocketCAN vcan0 (scripts/vcan-run.sh: the host's vcan0, or a
# throwaway user-mode Linux kernel). Extra arguments go to both pytest runs.
# GCMPC_TEST_WORKERS sets the host run's pytest-xdist workers (default: one per core).
# GCMPC_SKIP_VCAN=1 leaves the vcan tests out (they are never skipped silently).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
.venv/bin/python -m fmu_build --all
.venv/bin/ruff check .
# a schedule missing from the design cache is computed on every core (its speed rows in a pool)
export GCMPC_DESIGN_JOBS="${GCMPC_DESIGN_JOBS:-$(nproc)}"
# one pytest worker per core (pytest-xdist), whole test files per worker: two workers that miss
# the same schedule compute it once (a lock file in the design cache; docs/controller.md, 4.)
.venv/bin/python -m pytest -m "not vcan" -n "${GCMPC_TEST_WORKERS:-auto}" --dist loadfile "$@"
if [ "${GCMPC_SKIP_VCAN:-0}" = 1 ]; then
  echo "scripts/test.sh: GCMPC_SKIP_VCAN=1: the vcan-marked tests were NOT run"
  exit 0
fi
# only the files that hold vcan-marked tests: collecting the whole suite is slow in the UML kernel
mapfile -t vcan_files < <(grep -l -E 'pytest\.mark\.vcan' tests/test_*.py)
bash scripts/vcan-run.sh .venv/bin/python -m pytest -m vcan -p no:cacheprovider "$@" \
  "${vcan_files[@]}"
