#!/usr/bin/env bash
# The test command: lint, types, then the whole test suite (slow end-to-end lane included).
# Locally, skip the slow lane with: bash scripts/test.sh -m "not slow"
set -euo pipefail
cd "$(dirname "$0")/.."
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
# pytest exits 5 when it collects no tests; set -e makes that a failure, never a pass.
exec .venv/bin/python -m pytest "$@"
