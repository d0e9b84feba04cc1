#!/usr/bin/env bash
# The project's test command: set up .venv, build the plant FMUs (a no-op when up to date), lint,
# and run the whole test suite. Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/setup.sh
.venv/bin/python -m fmu_build --all
.venv/bin/ruff check .
.venv/bin/python -m pytest "$@"
