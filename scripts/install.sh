#!/usr/bin/env bash
# One-command install: system libraries (apt-get, when root) and the Python packages into .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "[install] system packages (apt-get)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    # libusb-1.0-0: open3d's import; libgomp1: open3d / torch OpenMP; libgl1 + libegl1: open3d's rendering module import;
    # libegl-mesa0 + libgl1-mesa-dri: Mesa's EGL and llvmpipe, the OpenGL of the sim's raster renderer (no GPU, no display)
    apt-get install -y -qq --no-install-recommends libusb-1.0-0 libgomp1 libgl1 libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
else
    echo "[install] not root or no apt-get: skipping system packages; open3d needs libusb-1.0-0, libgomp1,"
    echo "[install] libgl1 and libegl1, the sim's raster renderer libegl-mesa0 and libgl1-mesa-dri"
    echo "[install] (ask an administrator: apt-get install libusb-1.0-0 libgomp1 libgl1 libegl1 libegl-mesa0 libgl1-mesa-dri)"
fi
if [ ! -x .venv/bin/python ]; then
    echo "[install] creating .venv with $($PY --version)"
    "$PY" -m venv .venv
fi
VPY=.venv/bin/python
# pip warns once per package about configured local index folders that lack it (a machine's
# pip.conf may list several); those lines say nothing about this install, so they are dropped.
quiet_pip() { "$VPY" -m pip "$@" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2); }
# Exactly the lock: every package at its locked version, checked against its locked hashes,
# nothing resolved here (--no-deps: the lock already lists every dependency). torch is the
# CPU build (2.13.0+cpu); where the package index has no such wheel, TORCH_INDEX_URL names one
# that has, e.g. https://download.pytorch.org/whl/cpu. The lock is made by scripts/lock.sh.
EXTRA=()
if [ -n "${TORCH_INDEX_URL:-}" ]; then EXTRA=(--extra-index-url "$TORCH_INDEX_URL"); fi
echo "[install] requirements.lock ($(grep -c '^[a-z0-9].*==' requirements.lock) packages, hashes checked)"
quiet_pip install -q --require-hashes --no-deps "${EXTRA[@]}" -r requirements.lock
# Packages an earlier install left that the lock no longer has.
STALE=$($VPY -m commcp_apps.lockfile stale)
if [ -n "$STALE" ]; then
    echo "[install] removing packages the lock does not have: $STALE"
    # shellcheck disable=SC2086
    quiet_pip uninstall -q -y $STALE
fi
# The project itself, editable, built by the locked setuptools (no isolated build env to resolve).
quiet_pip install -q --no-deps --no-build-isolation -e .
$VPY -m commcp_apps.lockfile check
sha256sum requirements.lock | cut -d" " -f1 > .venv/commcp-lock.sha256
echo "[install] done: $($VPY -c 'import commcp_runtime, zenoh, open3d, rerun, torch; from importlib.metadata import version as v; print(*(f"{p} {v(p)}" for p in ("eclipse-zenoh", "open3d", "rerun-sdk", "torch")), sep=", ")')"
