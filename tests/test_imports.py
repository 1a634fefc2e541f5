"""The package layers: a static graph over every import statement (module level and inside functions) has no
cycles, and packages import only the layers below them; every module imports in a fresh interpreter."""

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mango_core", "mangobench", "mango_loco", "mango_manip", "baselines", "eval")
# the ground (storage, paths, seeds, the dataset view), the families and the algorithms beside each other,
# the evaluator over both, the CLI on top; a package imports only packages of lower layers
LAYERS = {"mango_core": 0, "mango_loco": 1, "mango_manip": 1, "baselines": 1, "eval": 2, "mangobench": 3}
TOOLS = ("benchmarks", "scripts", "tests", "conftest")  # they import the packages; no package imports them


def modules() -> dict:
    found = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return found


def import_graph(mods: dict) -> dict:
    """module -> the project modules it imports; ``from pkg import name`` counts as importing ``pkg.name``
    where that is a module, else ``pkg``."""
    graph = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in import_nodes(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def import_nodes(tree):
    """Every import statement of a module, less those under ``if __name__ == "__main__":``: a script's entry
    point (``eval/run_goals.py`` calls the CLI there) runs only as a program, never when the module is imported."""
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif not (isinstance(node, ast.If) and _is_main_guard(node.test)):
            todo.extend(ast.iter_child_nodes(node))


def _is_main_guard(test) -> bool:
    return (isinstance(test, ast.Compare) and isinstance(test.left, ast.Name) and test.left.id == "__name__"
            and any(isinstance(c, ast.Constant) and c.value == "__main__" for c in test.comparators))


def package_arrows(graph: dict) -> dict:
    """(importing package, imported package) -> the module edges behind it, between distinct packages."""
    arrows = {}
    for module, deps in graph.items():
        for dep in deps:
            a, b = module.split(".")[0], dep.split(".")[0]
            if a != b:
                arrows.setdefault((a, b), []).append(f"{module} -> {dep}")
    return arrows


def arrows_not_downward(arrows: dict) -> dict:
    return {(a, b): edges for (a, b), edges in arrows.items() if LAYERS[b] >= LAYERS[a]}


def cycles(graph: dict) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_detector_finds_a_planted_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    mods = modules()
    graph = import_graph(mods)
    assert "mango_loco.navigation" in graph["mango_loco.oracle"]  # the graph sees real edges
    found = cycles(graph)
    detail = ["  " + " <-> ".join(c) + ": " + "; ".join(f"{m} -> {sorted(graph[m] & set(c))}" for m in c) for c in found]
    assert not found, "import cycles:\n" + "\n".join(detail)


def test_the_direction_check_finds_planted_upward_and_sideways_arrows():
    graph = {"mango_core.io": {"baselines.train"}, "mango_loco.env": {"mango_manip.env"},
             "eval.evaluator": {"mango_core.io"}, "mangobench.cli": {"eval.evaluator"}}
    assert set(arrows_not_downward(package_arrows(graph))) == {("mango_core", "baselines"), ("mango_loco", "mango_manip")}


def test_packages_import_only_the_layers_below_them():
    graph = import_graph(modules())
    arrows = package_arrows(graph)
    assert {("mangobench", "eval"), ("eval", "mango_loco"), ("baselines", "mango_core")} <= set(arrows)  # real edges
    wrong = arrows_not_downward(arrows)
    detail = [f"  {a} -> {b}: {'; '.join(edges[:3])}" for (a, b), edges in sorted(wrong.items())]
    assert not wrong, f"imports against the layers {LAYERS}:\n" + "\n".join(detail)


def test_no_package_imports_the_tools():
    found = []
    for name, path in modules().items():
        for node in import_nodes(ast.parse(path.read_text(), str(path))):
            targets = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            found += [f"{name} imports {t}" for t in targets if not getattr(node, "level", 0) and t.split(".")[0] in TOOLS]
    assert not found, found


def test_every_module_imports_in_a_fresh_interpreter():
    names = sorted(modules())
    code = "import importlib, sys\nfor n in sys.argv[1:]:\n    importlib.import_module(n)\nprint('ok', len(sys.argv) - 1)"
    out = subprocess.run([sys.executable, "-c", code, *names], cwd=ROOT, capture_output=True, text=True,
                         env={"MUJOCO_GL": "egl", **os.environ}, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == f"ok {len(names)}"
