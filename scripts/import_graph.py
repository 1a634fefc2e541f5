"""The project's imports drawn between its top-level packages, and its functions over a length.

    python scripts/import_graph.py              # arrows "a -> b (n names)", back-arrows marked, and a summary
    python scripts/import_graph.py --long 60    # also every function longer than 60 lines

An arrow a -> b counts the names package a imports from package b, at module level or inside functions,
but not under ``if __name__ == "__main__":`` (a script's entry point, never run on import); tests/test_imports.py
asserts the layers these arrows must follow.
A back-arrow is one of a pair a -> b and b -> a: the two packages depend on each other, so neither is
below the other.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = {".venv", "runs", "tests", "build", "gpu_bundle", "assets", "docs", "sweeps"}


def packages(root: Path = ROOT) -> set[str]:
    """Top-level folders holding Python files (the scripts' folders count: eval/, benchmarks/, scripts/)."""
    return {p.name for p in root.iterdir() if p.is_dir() and p.name not in SKIP and not p.name.startswith(".")
            and any(p.rglob("*.py"))}


def source_files(root: Path = ROOT):
    for pkg in sorted(packages(root)):
        yield from sorted((root / pkg).rglob("*.py"))


def imported_names(path: Path, root: Path = ROOT):
    """(package imported from, name) for every absolute or relative import of the file."""
    tree = ast.parse(path.read_text(), str(path))
    parts = path.relative_to(root).with_suffix("").parts
    for node in _imports_outside_main_guards(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[:len(parts) - node.level]
                module = ".".join([*base, *(node.module.split(".") if node.module else [])])
            else:
                module = node.module or ""
            for alias in node.names:
                yield module.split(".")[0], f"{module}.{alias.name}"


def _imports_outside_main_guards(tree):
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif not (isinstance(node, ast.If) and "__main__" in ast.unparse(node.test)):
            todo.extend(ast.iter_child_nodes(node))


def arrows(root: Path = ROOT) -> Counter:
    """(from package, to package) -> how many names cross, between distinct project packages."""
    pkgs = packages(root)
    counts = Counter()
    for path in source_files(root):
        src = path.relative_to(root).parts[0]
        for dst, _ in imported_names(path, root):
            if dst in pkgs and dst != src:
                counts[src, dst] += 1
    return counts


def back_arrows(counts: Counter) -> list[tuple[str, str]]:
    return sorted((a, b) for a, b in counts if (b, a) in counts)


def long_functions(limit: int, root: Path = ROOT) -> list[tuple[str, int]]:
    out = []
    for path in source_files(root):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append((f"{path.relative_to(root)}:{node.name}", n))
    return sorted(out, key=lambda item: -item[1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--long", type=int, metavar="LINES", help="also list functions longer than LINES")
    args = parser.parse_args(argv)
    counts = arrows()
    back = set(back_arrows(counts))
    for (a, b), n in sorted(counts.items()):
        print(f"{a} -> {b} ({n} names){'   <- back-arrow' if (a, b) in back else ''}")
    print(f"{len(counts)} arrows, {len(back)} of them in mutual pairs")
    if args.long:
        found = long_functions(args.long)
        for name, n in found:
            print(f"{name} {n} lines")
        print(f"{len(found)} functions over {args.long} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
