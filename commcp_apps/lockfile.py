"""The lock file: every package of the install at an exact version, with hashes.

``requirements.lock`` at the repository root is written by ``scripts/lock.sh`` (pip-compile
over ``pyproject.toml``'s dependencies, its ``worker`` and ``dev`` extras and the build
backend, then the packages of ``[tool.commcp.lock] no-deps``; an extra named in
``[tool.commcp.lock] separate``, such as ``vllm``, is no input of it) and installed, exactly, by
``scripts/install.sh``. Its header carries a digest of the inputs it was made from, so a
test can tell a dependency added to ``pyproject.toml`` without relocking; ``install.sh``
leaves the lock's own digest in the virtual environment (:data:`MARKER`), so every record's
provenance names the environment that made it. Standard library only: ``lock.sh`` runs it
before any package is installed.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
import tomllib
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
PYPROJECT = ROOT / "pyproject.toml"
MARKER = "commcp-lock.sha256"  # in the virtual environment's prefix, written by install.sh
INPUTS_TAG = "# commcp-inputs-sha256: "
NO_DEPS_TAG = "# commcp-no-deps:"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def canonical(name: str) -> str:
    """A distribution name as PEP 503 compares it."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_inputs(pyproject: Path = PYPROJECT) -> dict[str, Any]:
    """What the lock is made from: every requirement ``pyproject.toml`` states."""
    data = tomllib.loads(pyproject.read_text())
    project = data.get("project", {})
    locking = data.get("tool", {}).get("commcp", {}).get("lock", {})
    separate = set(locking.get("separate", []))  # extras with a lock of their own
    extras = {k: sorted(v) for k, v in sorted(project.get("optional-dependencies", {}).items()) if k not in separate}
    return {
        "requires-python": project.get("requires-python", ""),
        "build-system": sorted(data.get("build-system", {}).get("requires", [])),
        "dependencies": sorted(project.get("dependencies", [])),
        "optional-dependencies": extras,
        "no-deps": sorted(locking.get("no-deps", [])),
    }


def inputs_sha256(pyproject: Path = PYPROJECT) -> str:
    blob = json.dumps(lock_inputs(pyproject), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


@dataclass(frozen=True)
class Lock:
    """A parsed lock file: its pins by canonical name, and the inputs digest it names."""

    pins: dict[str, str]
    inputs_sha256: str
    sha256: str

    @classmethod
    def read(cls, path: Path = LOCK) -> Lock:
        text = path.read_text()
        pins: dict[str, str] = {}
        stamp = ""
        for line in text.splitlines():
            if line.startswith(INPUTS_TAG):
                stamp = line[len(INPUTS_TAG) :].strip()
            elif m := _PIN.match(line):
                pins[canonical(m.group(1))] = m.group(2)
        return cls(pins=pins, inputs_sha256=stamp, sha256=hashlib.sha256(text.encode()).hexdigest())


def stamp(path: Path = LOCK, pyproject: Path = PYPROJECT) -> None:
    """Write the inputs digest into the lock's header (replacing an older one)."""
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith(INPUTS_TAG)]
    head = 0
    while head < len(lines) and lines[head].startswith("#"):
        head += 1
    lines.insert(head, f"{INPUTS_TAG}{inputs_sha256(pyproject)}")
    path.write_text("\n".join(lines) + "\n")


def _wheel_of(filename: str) -> tuple[str, str]:
    """A wheel's (canonical name, version) from its file name."""
    parts = filename.split("-")
    return (canonical(parts[0]), parts[1]) if filename.endswith(".whl") and len(parts) >= 5 else ("", "")


def add_no_deps(wheels: Path, path: Path = LOCK, pyproject: Path = PYPROJECT) -> None:
    """Append ``[tool.commcp.lock] no-deps`` to the lock (replacing an older section), each
    pinned with the sha256 of its wheel in ``wheels`` (``pip download --no-deps`` put it there)."""
    text = path.read_text()
    text = text[: text.index(NO_DEPS_TAG)] if NO_DEPS_TAG in text else text
    section = [f"{NO_DEPS_TAG} installed as they are, without the dependencies they declare"]
    for spec in lock_inputs(pyproject)["no-deps"]:
        m = _PIN.match(spec)
        if m is None:
            raise SystemExit(f"[lock] no-deps entries must be pinned with ==: {spec!r}")
        name, version = m.groups()
        files = sorted(f for f in wheels.iterdir() if _wheel_of(f.name) == (canonical(name), version))
        if not files:
            raise SystemExit(f"[lock] no wheel of {spec} in {wheels}")
        hashes = " \\\n".join(f"    --hash=sha256:{hashlib.sha256(f.read_bytes()).hexdigest()}" for f in files)
        section.append(f"{name}=={version} \\\n{hashes}")
    path.write_text(text.rstrip("\n") + "\n" + "\n".join(section) + "\n")


def environment_drift(lock: Lock) -> list[str]:
    """Where the running interpreter's installed packages differ from ``lock``'s pins
    (``name: installed != locked``, or ``name: missing``); empty when they agree."""
    installed = {canonical(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}
    out = []
    for name, version in sorted(lock.pins.items()):
        got = installed.get(name)
        if got is None:
            out.append(f"{name}: missing")
        elif got != version:
            out.append(f"{name}: {got} != {version}")
    return out


def lock_problems(lock: Lock, pyproject: Path = PYPROJECT) -> list[str]:
    """Where ``lock`` no longer answers ``pyproject``: its inputs digest is stale, or a stated
    requirement is not pinned, or is pinned at a version its specifier refuses."""
    from packaging.requirements import Requirement

    problems = []
    if lock.inputs_sha256 != inputs_sha256(pyproject):
        problems.append(f"{pyproject.name}'s dependencies changed since the lock was made: run scripts/lock.sh")
    inputs = lock_inputs(pyproject)
    stated = [*inputs["build-system"], *inputs["dependencies"], *inputs["no-deps"]]
    stated += [r for extra in inputs["optional-dependencies"].values() for r in extra]
    for text in stated:
        req = Requirement(text)
        pinned = lock.pins.get(canonical(req.name))
        if pinned is None:
            problems.append(f"{req.name} ({text}) is not in the lock: run scripts/lock.sh")
        elif not req.specifier.contains(pinned, prereleases=True):
            problems.append(f"{req.name} is locked at {pinned}, which {text!r} refuses: run scripts/lock.sh")
    return problems


def stale_packages(lock: Lock) -> list[str]:
    """Installed distributions the lock does not have (pip and the project itself aside)."""
    keep = set(lock.pins) | {"pip", "commcp-runtime"}
    names = {canonical(d.metadata["Name"]) for d in metadata.distributions() if d.metadata["Name"]}
    return sorted(names - keep)


def environment_lock() -> str:
    """The sha256 of the lock this environment was installed from, as ``install.sh`` left it
    in the virtual environment; ``""`` where it was installed some other way."""
    try:
        return (Path(sys.prefix) / MARKER).read_text().strip()
    except OSError:
        return ""


def main(argv: list[str]) -> int:
    """``python -m commcp_apps.lockfile stamp|no-deps DIR|stale|check``: stamp the lock's header
    with the inputs digest, append the no-deps section from the wheels in DIR, list installed
    packages the lock lacks, or check that the lock matches ``pyproject.toml`` and this environment."""
    if argv == ["stamp"]:
        stamp()
        return 0
    if len(argv) == 2 and argv[0] == "no-deps":
        add_no_deps(Path(argv[1]))
        return 0
    if argv == ["stale"]:
        print(" ".join(stale_packages(Lock.read())))
        return 0
    if argv == ["check"]:
        lock = Lock.read()
        problems = lock_problems(lock) + [f"installed {d}" for d in environment_drift(lock)]
        for p in problems:
            print(f"[lock] {p}", file=sys.stderr)
        if not problems:
            print(f"[lock] the environment matches requirements.lock ({lock.sha256[:16]}, {len(lock.pins)} packages)")
        return 1 if problems else 0
    print("usage: python -m commcp_apps.lockfile stamp|no-deps DIR|stale|check", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
