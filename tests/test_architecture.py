"""Layers of DESIGN §2: the runtime core and the nodes never import the pipeline.

* ``rompc_core`` (the runtime core) imports neither rclpy nor ``offline``;
* the ament packages (``msgs_util``, ``fom_sim``, ``uav_rompc``) never import ``offline``,
  not even inside a function;
* importing every node module in a fresh interpreter loads no ``offline`` module;
* no import cycle between packages: the units are the ament packages, ``offline``'s
  subpackages and ``offline``'s top-level modules.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "ros_ws/src/rompc_core/rompc_core"
NODE_PACKAGES = ("msgs_util", "fom_sim", "uav_rompc")
PACKAGE_DIRS = {"rompc_core": CORE} | {
    name: ROOT / "ros_ws/src" / name / name for name in NODE_PACKAGES
}


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every absolute module an ``import`` statement of ``path`` names, with its line."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out += [(node.lineno, node.module)]
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return out


def _top(module: str) -> str:
    return module.split(".", 1)[0]


def test_the_core_imports_neither_rclpy_nor_the_pipeline():
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {mod}"
        for p in sorted(CORE.rglob("*.py"))
        for line, mod in _imports(p)
        if _top(mod) in ("offline", "rclpy", "msgs_util", "fom_sim", "uav_rompc")
    ]
    assert not bad, "\n".join(bad)


def test_no_node_package_imports_the_pipeline():
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {mod}"
        for name in NODE_PACKAGES
        for p in sorted(PACKAGE_DIRS[name].rglob("*.py"))
        for line, mod in _imports(p)
        if _top(mod) == "offline"
    ]
    assert not bad, "\n".join(bad)


def test_importing_every_node_module_loads_no_pipeline_module():
    code = (
        "import importlib, json, pkgutil, sys\n"
        f"for pkg in {('rompc_core',) + NODE_PACKAGES!r}:\n"
        "    p = importlib.import_module(pkg)\n"
        "    for m in pkgutil.walk_packages(p.__path__, pkg + '.'):\n"
        "        importlib.import_module(m.name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        cwd="/",
    )
    assert run.returncode == 0, run.stderr
    loaded = json.loads(run.stdout.strip().splitlines()[-1])
    assert "uav_rompc.mpc_node" in loaded and "fom_sim.plant_node" in loaded
    assert [m for m in loaded if _top(m) == "offline"] == []


def _unit(module: str) -> str | None:
    """The package-level unit a module belongs to, or None outside the project."""
    parts = module.split(".")
    if parts[0] in PACKAGE_DIRS:
        return parts[0]
    if parts[0] != "offline" or len(parts) == 1:
        return None
    if (ROOT / "offline" / parts[1]).is_dir():
        return f"offline.{parts[1]}"
    if (ROOT / "offline" / f"{parts[1]}.py").is_file():
        return f"offline.{parts[1]}"
    return None


def _module_name(path: Path) -> str:
    for folder in PACKAGE_DIRS.values():
        if folder in path.parents:
            rel = path.relative_to(folder.parent)
            break
    else:
        rel = path.relative_to(ROOT)
    return ".".join(rel.with_suffix("").parts).removesuffix(".__init__")


def package_graph() -> dict[str, set[str]]:
    files = list((ROOT / "offline").rglob("*.py"))
    for folder in PACKAGE_DIRS.values():
        files += list(folder.rglob("*.py"))
    graph: dict[str, set[str]] = {}
    for path in files:
        src = _unit(_module_name(path))
        if src is None:
            continue
        graph.setdefault(src, set())
        for _, mod in _imports(path):
            dst = _unit(mod)
            if dst is not None and dst != src:
                graph[src].add(dst)
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm; the components with more than one unit."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_packages():
    graph = package_graph()
    assert {"rompc_core", "uav_rompc", "offline.synthesis", "offline.cfd"} <= set(graph)
    cycles = strongly_connected(graph)
    assert not cycles, "import cycles between packages: " + "; ".join(
        " <-> ".join(c) for c in cycles
    )
