"""The layers hold: the pure core imports nothing of the process runtime's world (Zenoh, Rerun,
clocks, sockets, files), imports only go down, no import cycle, no module takes another's
private names. Each rule is checked on the source (every import, also inside functions),
and on a small tree that breaks it, so that the check itself is seen to fail."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "master", "slave", "channel", "teleop", "benchmarks")
# The pure, deterministic core: no clock, socket, Zenoh, Rerun, file, print or global RNG.
PURE = ("common.model", "common.control", "common.coupling", "common.net", "common.side", "common.sim",
        "common.config", "common.build", "common.checks", "common.layout", "common.quantiles")  # fmt: skip
FORBIDDEN_IMPORTS = ("zenoh", "rerun", "socket", "subprocess", "threading", "multiprocessing", "asyncio", "time",
                     "datetime", "logging", "random", "os", "pathlib", "shutil", "signal", "select", "urllib",
                     "common.runtime", "teleop", "master", "slave", "channel", "benchmarks")  # fmt: skip
FORBIDDEN_CALLS = ("open", "print", "input", "breakpoint")
# np.random's functions that draw from numpy's global generator (seeded generators are arguments)
GLOBAL_RNG = ("seed", "random", "rand", "randn", "normal", "uniform", "integers", "randint", "choice", "shuffle")
# Who may import whom: a package below imports nothing above it.
ALLOWED = {
    "common": ("common",),  # and within common: the pure part never imports common.runtime (PURE)
    "master": ("common", "master"),
    "slave": ("common", "slave"),
    "channel": ("common", "channel"),
    "benchmarks": ("common", "benchmarks"),
    "teleop": ("common", "master", "slave", "channel", "teleop", "benchmarks"),
}


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py of the project's packages under ``root``."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def imports(path: Path, name: str) -> list[tuple[str, list[str], int]]:
    """Every import of a module (also inside functions and TYPE_CHECKING blocks): (module
    imported, names taken from it, line)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                pkg = name.split(".")[: len(name.split(".")) - node.level + (1 if path.name == "__init__.py" else 0)]
                base = ".".join(pkg + ([node.module] if node.module else []))
            out.append((base, [a.name for a in node.names], node.lineno))
    return out


def module_names(tree: ast.AST, name: str, known: dict[str, Path]) -> dict[str, str]:
    """The local names a module binds to the project's modules (``import a.b as c``, ``from a import b``)."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in known:
                    out[a.asname or a.name.split(".")[0]] = a.name
        elif isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                if f"{node.module}.{a.name}" in known:
                    out[a.asname or a.name] = f"{node.module}.{a.name}"
    return out


def within(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def project_target(mod: str, names: list[str], known: dict[str, Path]) -> list[str]:
    """The project modules an import statement reaches: the module, or its submodules it names."""
    hit = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in known]
    return hit or ([mod] if mod in known else [])


def violations(root: Path) -> list[str]:
    """Every broken rule under ``root``, one line each (empty when the layers hold)."""
    known = modules(root)
    out: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in known}
    for name, path in known.items():
        where = path.relative_to(root)
        top = name.split(".")[0]
        pure = within(name, PURE)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for mod, names, line in imports(path, name):
            first = mod.split(".")[0]
            if first in PACKAGES and not within(mod, ALLOWED[top]):
                out.append(f"{where}:{line}: {top} imports {mod} (an upper layer)")
            if pure and within(mod, FORBIDDEN_IMPORTS):
                out.append(f"{where}:{line}: the pure core imports {mod}")
            for n in names:
                if n.startswith("_") and not n.startswith("__") and first in PACKAGES:
                    out.append(f"{where}:{line}: takes the private name {n} of {mod}")
            graph[name].update(t for t in project_target(mod, names, known) if t != name)
        bound = module_names(tree, name, known)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound
                    and node.attr.startswith("_") and not node.attr.startswith("__")):  # fmt: skip
                out.append(f"{where}:{node.lineno}: takes the private name {node.attr} of {bound[node.value.id]}")
            call = isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FORBIDDEN_CALLS
            if pure and call:
                out.append(f"{where}:{node.lineno}: the pure core calls {node.func.id}()")
            if pure and isinstance(node, ast.Attribute) and node.attr in GLOBAL_RNG:
                v = node.value
                if isinstance(v, ast.Attribute) and v.attr == "random" and isinstance(v.value, ast.Name):
                    out.append(f"{where}:{node.lineno}: the pure core draws from numpy's global generator")
    out += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_project_keeps_its_layers() -> None:
    found = violations(ROOT)
    assert not found, "\n".join(found)


def test_importing_the_pure_core_loads_no_zenoh_rerun_or_scipy_stats() -> None:
    """What the pure core pulls in when imported, transitively: none of the runtime's world (its own
    direct imports of sockets, subprocesses or clocks are the AST check's: numpy and scipy import
    those for themselves)."""
    code = ("import sys; " + "; ".join(f"import {m}" for m in PURE) + "; "
            "print(sorted(m for m in ('zenoh', 'rerun', 'common.runtime', 'teleop', 'master', 'slave', 'channel', "
            "'scipy.stats', 'matplotlib') if m in sys.modules))")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
        (tmp_path / pkg / "__init__.py").write_text("")
    for rel, text in files.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        if not (f.parent / "__init__.py").exists():
            (f.parent / "__init__.py").write_text("")
        f.write_text(text)
    return tmp_path


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        ({"common/model/arm.py": "import zenoh\n"}, "the pure core imports zenoh"),
        ({"common/sim/lockstep.py": "def f():\n    import rerun as rr\n"}, "the pure core imports rerun"),
        (
            {"common/net/codec.py": "from common.runtime.clock import RunClock\n"},
            "the pure core imports common.runtime",
        ),
        ({"common/sim/metrics.py": "import time\n"}, "the pure core imports time"),
        ({"common/control/dob.py": "def f():\n    print('x')\n"}, "the pure core calls print()"),
        ({"common/net/delays.py": "def f(p):\n    return open(p)\n"}, "the pure core calls open()"),
        ({"common/net/link.py": "import numpy as np\nx = np.random.normal()\n"}, "numpy's global generator"),
        ({"common/runtime/clock.py": "from teleop import cli\n"}, "common imports teleop (an upper layer)"),
        ({"channel/process.py": "from master.process import main\n"}, "channel imports master.process"),
        ({"teleop/a.py": "from teleop.b import _helper\n", "teleop/b.py": ""}, "private name _helper"),
        ({"teleop/a.py": "from teleop import b\nb._start()\n", "teleop/b.py": ""}, "private name _start of teleop.b"),
        ({"teleop/a.py": "from teleop import b\n", "teleop/b.py": "from teleop import a\n"}, "import cycle"),
    ],
)
def test_each_rule_catches_what_breaks_it(tmp_path: Path, files: dict[str, str], expected: str) -> None:
    found = violations(_tree(tmp_path, files))
    assert any(expected in v for v in found), found
    assert not violations(_tree(tmp_path / "clean", {"common/model/arm.py": "import math\n"}))
