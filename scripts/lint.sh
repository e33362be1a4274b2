#!/usr/bin/env bash
# Lint and type checks (ruff + mypy strict, configured in pyproject.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/ruff check .
.venv/bin/mypy
