"""The layout's floors: the core imports no process package and no application, a process
package imports only the core and itself, and no module imports itself round a cycle.

Floors, bottom up: ``commcp_runtime`` (what crosses the wire and what every process
needs), the process packages ``agents``, ``sim_host`` and ``inference_worker`` (each
on its own, beside the others), then ``commcp_apps`` (the command line, the launcher,
the supervisor, the router, the evaluation harness, calibration and dataset commands).
Lazy imports inside functions and ``"module:function"`` strings count as imports.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

from .conftest import ROOT

CORE = "commcp_runtime"
PROCESSES = ("agents", "sim_host", "inference_worker")
APPS = "commcp_apps"
PACKAGES = (CORE, *PROCESSES, APPS)
MODULE_STRING = re.compile(r"^(" + "|".join(PACKAGES) + r")((\.[A-Za-z_]\w*)+(:\w+)?|:\w+)$")


def allowed(package: str) -> set[str]:
    if package == CORE:
        return {CORE}
    if package in PROCESSES:
        return {CORE, package}
    return set(PACKAGES)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imports(path: Path, name: str, strings: bool = True) -> set[str]:
    """Every module ``path`` imports, anywhere in it, plus (``strings``) the module strings it names."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
        elif (
            strings
            and isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and MODULE_STRING.match(node.value)
        ):
            found.add(node.value.partition(":")[0])
    return {m for m in found if m.split(".")[0] in PACKAGES}


def test_each_floor_imports_only_its_own_floor_and_those_below() -> None:
    wrong = []
    for name, path in modules().items():
        package = name.split(".")[0]
        for target in sorted(imports(path, name)):
            if target.split(".")[0] not in allowed(package):
                wrong.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_the_checker_sees_lazy_imports_and_import_strings(tmp_path: Path) -> None:
    mod = tmp_path / "m.py"
    mod.write_text("def f():\n    from agents.process import main\n\nENTRY = 'sim_host.process:main'\n")
    assert {"agents.process", "agents.process.main", "sim_host.process"} <= imports(mod, "commcp_runtime.m")


def _graph() -> dict[str, set[str]]:
    """Who imports whom, by import statements (a plugin table naming its modules by string,
    loaded on demand, is not a cycle)."""
    mods = modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        edges = set()
        for target in imports(path, name, strings=False):
            while target and target not in mods:  # "pkg.mod.Name" -> "pkg.mod"
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles() -> None:
    graph = _graph()
    # a package's __init__ re-exporting its modules is not a cycle of its own
    for name in graph:
        graph[name] = {t for t in graph[name] if not name.startswith(t + ".")}
    assert cycles(graph) == []


@pytest.mark.parametrize("graph,expected", [({"a": {"b"}, "b": {"a"}}, [["a", "b"]]), ({"a": {"b"}, "b": set()}, [])])
def test_the_cycle_finder_finds_cycles(graph: dict[str, set[str]], expected: list[list[str]]) -> None:
    assert cycles(graph) == expected


MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 40


def _sized_files() -> list[Path]:
    return [p for top in (*PACKAGES, "bench") for p in sorted((ROOT / top).rglob("*.py"))]


def test_no_module_over_400_lines() -> None:
    long = [
        f"{p.relative_to(ROOT)}: {n}"
        for p in _sized_files()
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, "\n".join(long)


def test_no_function_over_40_lines() -> None:
    long = []
    for path in _sized_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                size = (node.end_lineno or node.lineno) - node.lineno + 1
                if size > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {size} lines")
    assert not long, "\n".join(long)


# --- control flow never reads an error's text -----------------------------------------------

TEXT_METHODS = frozenset({"startswith", "endswith", "find", "index", "count", "__contains__"})
ERROR_TEXT_FIELDS = frozenset({"error", "last_error", "reason"})  # attributes that hold an error's message
TEXT_WRAPPERS = frozenset({"lower", "upper", "strip", "casefold"})


class _ErrorText(ast.NodeVisitor):
    """Finds tests of an error's text: ``"x" in str(exc)``, ``str(exc).startswith(...)``,
    ``reply.error == "..."``, ``re.search(..., str(exc))``, also through an alias
    (``text = str(exc)``). An exception's type, or a field holding a kind, is what to test."""

    def __init__(self, constants: set[str]) -> None:
        self.caught: set[str] = set()
        self.constants = constants  # the module's names bound to a string
        self.found: list[int] = []

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> None:
        if node.name:
            self.caught.add(node.name)
        self.generic_visit(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        if self._is_text(node.value):
            self.caught.update(t.id for t in node.targets if isinstance(t, ast.Name))
        self.generic_visit(node)

    def _is_text(self, node: ast.expr) -> bool:
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in TEXT_WRAPPERS:
            return self._is_text(node.func.value)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "str" and node.args:
            return isinstance(node.args[0], ast.Name) and node.args[0].id in self.caught
        if isinstance(node, ast.Attribute):
            return node.attr in ERROR_TEXT_FIELDS or (node.attr == "args" and self._is_text(node.value))
        return isinstance(node, ast.Name) and (node.id in self.caught or node.id in ERROR_TEXT_FIELDS)

    def _is_constant_text(self, node: ast.expr) -> bool:
        if isinstance(node, ast.Name):
            return node.id in self.constants
        return isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value != ""

    def visit_Compare(self, node: ast.Compare) -> None:
        sides = [node.left, *node.comparators]
        if any(self._is_constant_text(s) for s in sides) and any(self._is_text(s) for s in sides):
            self.found.append(node.lineno)
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        method = isinstance(func, ast.Attribute) and func.attr in TEXT_METHODS and self._is_text(func.value)
        regex = isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and func.value.id == "re"
        if method or (regex and any(self._is_text(a) for a in node.args[1:2])):
            self.found.append(node.lineno)
        self.generic_visit(node)


def _string_constants(tree: ast.Module) -> set[str]:
    """The module-level names bound to a string (``MARK = "overload"``)."""
    return {
        t.id
        for node in tree.body
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
        for t in node.targets
        if isinstance(t, ast.Name)
    }


def error_text_tests(source: str) -> list[int]:
    """The lines of ``source`` whose control flow tests an error's text."""
    tree = ast.parse(source)
    finder = _ErrorText(_string_constants(tree))
    finder.visit(tree)
    return sorted(set(finder.found))


def test_no_control_flow_on_an_errors_text() -> None:
    wrong = [
        f"{path.relative_to(ROOT)}:{line}" for path in modules().values() for line in error_text_tests(path.read_text())
    ]
    assert not wrong, "control flow on an error's text (test its type or kind instead):\n" + "\n".join(wrong)


PLANTED_ERROR_TEXT = {
    "in str": 'try:\n    f()\nexcept E as exc:\n    if "no reply" not in str(exc):\n        raise\n',
    "alias": 'try:\n    f()\nexcept E as exc:\n    text = str(exc)\n    if text.endswith(": Timeout"):\n        g()\n',
    "field": 'if "overload" in reply.error.lower():\n    retry()\n',
    "equal": 'if state.last_error == "timeout":\n    retry()\n',
    "constant": 'MARK = "overload"\nif MARK not in error.lower():\n    count()\n',
    "regex": 'import re\ntry:\n    f()\nexcept E as exc:\n    if re.search("busy", str(exc)):\n        g()\n',
}


@pytest.mark.parametrize("case", sorted(PLANTED_ERROR_TEXT))
def test_the_error_text_check_fails_on_a_planted_case(case: str) -> None:
    assert error_text_tests(PLANTED_ERROR_TEXT[case])


def test_the_error_text_check_passes_a_test_of_type_or_kind() -> None:
    clean = (
        "try:\n    f()\nexcept (BusTimeout, NoResponder) as exc:\n    log.info('%s', exc)\n"
        'if reply.error_kind == "overloaded" or not reply.error:\n    retry()\n'
        'message = f"failed: {reply.error}"\n'
    )
    assert error_text_tests(clean) == []


# --- every payload a schema Message (issue 33) -------------------------------------------
#
# What goes on the bus is a schema ``Message`` (commcp_runtime/schema/), encoded and checked
# by its codec. Bytes made by hand anywhere else in the packages would be a wire format
# outside the schema, with no name, version or bounds: text encoded (``str(...).encode()``,
# an f-string, a join, ``json.dumps(...)``), ``struct.pack``, ``int.to_bytes``. A hash's input
# (``hashlib``, ``zlib``, ``hmac``) never leaves the process; the rest that may stay is below,
# each entry with its reason (an entry that matches nothing any more fails too). A tokenizer's
# ``encode(text)`` (an argument that is not an encoding name) and ``Message.to_bytes()`` (no
# argument) are not hand-made bytes; numpy's ``tobytes()`` feeds GPU buffers and Rerun only.

WIRE_SCHEMA = "commcp_runtime/schema/"
HASH_MODULES = frozenset({"hashlib", "zlib", "hmac"})
HAND_MADE_ALLOWED: dict[tuple[str, str], str] = {
    ("commcp_runtime/bus/pubsub.py", "_stamp"): "the bus' own framing below every payload: the 8-byte send "
    "stamp the Zenoh attachment starts with (a PublicationMeta follows it), as schema/wire.py frames a payload",
    ("commcp_runtime/files.py", "write_atomic"): "a file's text written to disk",
    ("commcp_runtime/files.py", "append_text"): "a file's text written to disk",
}


class HandMade(ast.NodeVisitor):
    """Each call in a module that makes bytes by hand, with its enclosing function's name."""

    def __init__(self) -> None:
        self.scope: list[str] = []
        self.packs: set[str] = set()  # the names ``from struct import ...`` binds
        self.hashed: set[int] = set()  # the ids of the arguments of hash calls
        self.found: list[tuple[str, int, str]] = []  # scope, line, what

    def visit_FunctionDef(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) -> None:
        self.scope.append(node.name)
        self.generic_visit(node)
        self.scope.pop()

    visit_AsyncFunctionDef = visit_ClassDef = visit_FunctionDef

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.module == "struct":
            self.packs.update(a.asname or a.name for a in node.names if a.name in ("pack", "pack_into"))

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and func.value.id in HASH_MODULES:
            self.hashed.update(id(a) for a in node.args)
        what = hand_made(node, self.packs)
        if what and id(node) not in self.hashed:
            self.found.append((".".join(self.scope) or "<module>", node.lineno, what))
        self.generic_visit(node)


def hand_made(node: ast.Call, packs: set[str]) -> str | None:
    """What bytes ``node`` makes by hand (``str.encode``, ``struct.pack``, ``int.to_bytes``), or
    None; ``packs``: the names the module imported ``struct.pack`` / ``pack_into`` as."""
    func = node.func
    if not isinstance(func, ast.Attribute):
        return "struct.pack" if isinstance(func, ast.Name) and func.id in packs else None
    texts = all(isinstance(a, ast.Constant) and isinstance(a.value, str) for a in node.args)
    if func.attr == "encode" and texts and all(k.arg in ("encoding", "errors") for k in node.keywords):
        return "str.encode"
    if func.attr in ("pack", "pack_into") and isinstance(func.value, ast.Name) and func.value.id == "struct":
        return "struct.pack"
    if func.attr == "to_bytes" and (node.args or node.keywords):
        return "int.to_bytes"
    return None


def hand_made_bytes(source: str, path: str = "<planted>") -> list[tuple[str, str, int, str]]:
    """(path, scope, line, what) of each call in ``source`` that makes bytes by hand."""
    finder = HandMade()
    finder.visit(ast.parse(source, path))
    return [(path, scope, line, what) for scope, line, what in finder.found]


def unexplained(found: list[tuple[str, str, int, str]]) -> list[str]:
    return [f"{p}:{line} in {scope}: {what}" for p, scope, line, what in found if (p, scope) not in HAND_MADE_ALLOWED]


def _wire_modules() -> list[tuple[str, str]]:
    return [
        (rel, path.read_text())
        for path in modules().values()
        if not (rel := path.relative_to(ROOT).as_posix()).startswith(WIRE_SCHEMA)
    ]


def test_every_payload_is_made_by_the_schema() -> None:
    found = [hit for rel, source in _wire_modules() for hit in hand_made_bytes(source, rel)]
    wrong = unexplained(found)
    assert not wrong, "bytes made by hand outside commcp_runtime/schema/ (make the payload a schema Message):\n" + (
        "\n".join(wrong)
    )
    stale = sorted(set(HAND_MADE_ALLOWED) - {(p, scope) for p, scope, _, _ in found})
    assert not stale, f"HAND_MADE_ALLOWED entries that match nothing any more (remove them): {stale}"


PLANTED = """
import json
import struct
from struct import pack


def publish_view(bus, key, i):
    bus.publish(key, str(i).encode())


class Link:
    async def span(self, first, last):
        return await self.bus.query_one(self.key, f"{first},{last}".encode("ascii"))


def meta(items, doc, n):
    return ";".join(items).encode(), json.dumps(doc).encode(encoding="utf-8"), pack("<I", n)


def blob(n):
    return struct.pack("<I", n) + n.to_bytes(8, "little")
"""

CLEAN = """
import hashlib
import zlib


def publish(bus, key, msg, tokenizer, text, raw):
    bus.publish(key, msg.to_bytes())
    ids = tokenizer.encode(text)
    digest = hashlib.sha256(json.dumps(text).encode()).hexdigest(), zlib.crc32(f"{text}".encode())
    return ids, digest, raw.payload.to_bytes(), np.zeros(3).tobytes(), pack(ids)  # a pack() of its own
"""


def test_the_payload_checker_flags_bytes_made_by_hand() -> None:
    assert [(scope, what) for _, scope, _, what in hand_made_bytes(PLANTED)] == [
        ("publish_view", "str.encode"),
        ("Link.span", "str.encode"),
        ("meta", "str.encode"),
        ("meta", "str.encode"),
        ("meta", "struct.pack"),
        ("blob", "struct.pack"),
        ("blob", "int.to_bytes"),
    ]
    assert hand_made_bytes(CLEAN) == []
    planted = hand_made_bytes(PLANTED, "agents/sim_link.py") + hand_made_bytes(PLANTED, "commcp_runtime/bus/pubsub.py")
    assert len(unexplained(planted)) == 14  # an allowed module's other functions are not allowed


# --- the formatter formats every line of the packages (issue 33) ----------------------------
#
# ``# fmt: skip`` (a line), ``# fmt: off`` (a block, up to ``# fmt: on``) and YAPF's
# ``# yapf: disable``, which ruff format honours too, keep code out of the formatter: in the
# packages they only ever squeezed a module under the 400-line rule, which a split along a
# seam is for. Only comments count (a string that mentions one is no pragma); bench/ and
# scripts/ may keep theirs.

FORMATTER_OFF = re.compile(r"fmt:\s*(skip|off)|yapf:\s*disable")


def formatter_off(source: str) -> list[int]:
    """The lines of ``source`` with a comment that turns the formatter off; a pragma may
    share its comment with others (``# noqa: E501  # fmt: skip``)."""
    return [
        tok.start[0]
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT and any(FORMATTER_OFF.fullmatch(p.strip()) for p in tok.string.split("#"))
    ]


def test_no_formatter_pragma_in_the_packages() -> None:
    wrong = [
        f"{path.relative_to(ROOT)}:{line}" for path in modules().values() for line in formatter_off(path.read_text())
    ]
    assert not wrong, "the formatter is turned off (let ruff format it; split a long module):\n" + "\n".join(wrong)


PLANTED_FORMATTER_OFF = {
    "skip": "x = f(a,\n      b)  # fmt: skip\n",
    "off": "# fmt: off\nTABLE = [\n    1, 2,\n]\n# fmt: on\n",
    "beside another pragma": "y = g(a, b)  # noqa: E501  # fmt: skip\n",
    "tight": "z = 1  #fmt:off\n",
    "yapf": "# yapf: disable\nw = [1,2]\n",
}


@pytest.mark.parametrize("case", sorted(PLANTED_FORMATTER_OFF))
def test_the_formatter_check_fails_on_a_planted_case(case: str) -> None:
    assert formatter_off(PLANTED_FORMATTER_OFF[case])


def test_the_formatter_check_names_the_lines_and_passes_clean_source() -> None:
    assert formatter_off("a = 1\nb = [2,\n 3]  # fmt: skip\n# fmt: off\n") == [3, 4]
    clean = (
        'HELP = "end the line with # fmt: skip"\n'
        "# fmt: on\n"
        "x = 1  # the fmt: skip comment is not allowed here\n"
        "y = 2  # noqa: E501\n"
    )
    assert formatter_off(clean) == []
