"""The layout of docs/architecture.md: imports point down the picture, never in a circle.

The import graph is read from the sources (every ``import``, lazy ones inside functions
included), so a cycle hidden in a function body counts as one.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Layers, lowest first: a module may import its own layer and the ones below.
LAYERS = [("workbench.core",),
          ("workbench.models", "workbench.controllers", "workbench.roads"),
          ("workbench.closed_loop", "workbench.loop_structure"),
          ("workbench.lti", "workbench.codegen", "workbench.derivations"),
          ("workbench.sim",),
          ("workbench.explore",), ("workbench.paper",), ("workbench.benchmark",),
          ("workbench.report",), ("workbench.cli", "workbench.launcher")]


def _modules() -> dict[str, Path]:
    found = {}
    for top in ("workbench",):
        for path in (ROOT / top).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name and not name.startswith(target + "."):
                    edges.add(target)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                cycles.append([*stack[stack.index(nxt):], nxt])
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def _layer(name: str) -> int | None:
    for i, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    return None


def test_imports_point_down_the_picture():
    upward = [f"{a} -> {b}" for a, edges in _graph().items() for b in edges
              if _layer(a) is not None and _layer(b) is not None and _layer(b) > _layer(a)]
    assert upward == []


def test_the_checks_can_fail():
    # The controls: a cycle is found, and a function-level import is an edge.
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    assert "workbench.lti.linear_loop" in _graph()["workbench.sim.simulation"]  # lazy


def test_every_module_is_tracked_by_git():
    # An ignore pattern once matched workbench/report/ (meant for the top-level report
    # output): the modules there existed on disk but not in a clean checkout.
    import shutil
    import subprocess
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        import pytest
        pytest.skip("not a git checkout")
    tracked = set(subprocess.run(["git", "-C", str(ROOT), "ls-files", "workbench"],
                                 capture_output=True, text=True, check=True).stdout.split())
    on_disk = {p.relative_to(ROOT).as_posix() for p in (ROOT / "workbench").rglob("*.py")}
    assert on_disk - tracked == set()
