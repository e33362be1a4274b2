#!/usr/bin/env bash
# The test command: lint (ruff), format (ruff format --check), types (mypy, strict), then the
# whole test suite (slow end-to-end lane included). Arguments go to pytest; locally, skip the
# slow lane with: bash scripts/test.sh -m "not slow"
set -euo pipefail
cd "$(dirname "$0")/.."
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
echo "[test] lock" && .venv/bin/python -m commcp_apps.lockfile check
# The project's bytecode, written once (under 1 s): the suite starts hundreds of Python
# processes, and where PYTHONDONTWRITEBYTECODE is set (as on this project's CI machine) none
# of them writes what it compiles, so each compiled the modules it imports again (an agent's
# imports: 0.88 s without the project's bytecode, 0.71 s with it; a short 2-robot `commcp up`,
# 7.7 against 7.4 s of user CPU).
echo "[test] bytecode" && .venv/bin/python -m compileall -q -j 0 commcp_runtime agents inference_worker sim_host commcp_apps tests bench scripts >/dev/null
echo "[test] ruff check" && .venv/bin/ruff check .
echo "[test] ruff format --check" && .venv/bin/ruff format --check .
# mypy on two worker processes (its -n, experimental in mypy 2.x, same findings): a clean
# clone's first check 56 s against 80 s in one process.
echo "[test] mypy (strict)" && .venv/bin/mypy -n 2
# pytest exits 5 when it collects no tests; set -e makes that a failure, never a pass.
# Two pytest-xdist workers share the tests (most tests wait on the processes they start, so
# two keep both cores busy); a worker that is free takes tests from the other's queue
# (worksteal). `bash scripts/test.sh -n 0` runs them in this process, one after the other.
exec .venv/bin/python -m pytest -n 2 --dist worksteal "$@"
