"""The dependency rule (docs/architecture.md section 2), checked on the source: no import cycle
among the modules of benchmark, models, datamodules and perf (imports inside functions count);
models and datamodules never import benchmark; datamodules never imports models; nothing of the
product imports perf."""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("benchmark", "models", "datamodules", "perf")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _parse(path: Path) -> ast.Module:
    try:
        return ast.parse(path.read_text(), str(path))
    except SystemError:  # CPython 3.11.7's "AST constructor recursion depth mismatch", seen once in
        # .ci/run's pytest worker after other tests; the failed call resets the counter, and the next
        # parse of the same file succeeds (test_the_dependency_rule did, right after)
        return ast.parse(path.read_text(), str(path))


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ours that ``name`` imports anywhere in its file."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(_parse(path)):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # `from pkg import sub` imports the submodule; `from mod import name`, the module
            subs = [f"{base}.{a.name}" for a in node.names]
            targets = [t for t in subs if t in known] or [base]
            if any(t not in known for t in subs) and base not in targets:
                targets.append(base)
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {m: _imports(m, p, known) for m, p in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_the_dependency_rule():
    bad = []
    for m, deps in _graph().items():
        top = m.split(".")[0]
        for d in deps:
            dtop = d.split(".")[0]
            if (top in ("models", "datamodules") and dtop == "benchmark") or (top == "datamodules" and dtop == "models") \
                    or (top != "perf" and dtop == "perf"):
                bad.append(f"{m} -> {d}")
    assert bad == []


def test_the_checker_sees_function_level_imports_and_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    deps = _graph()["benchmark.report.figures"]
    assert "datamodules.prepare" in deps, "imported inside a function"


# benchmark's floors, bottom first (benchmark/__init__.py): a module imports only its own floor and
# those below it; store and train are side by side, as are experiments and train.
FLOORS = {"errors": 0, "store": 1, "experiments": 2, "train": 2, "report": 3, "run": 4, "verbs": 5, "cli": 6}


def _floor(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "benchmark"


def test_benchmark_imports_run_one_way_down():
    up = []
    for m, deps in _graph().items():
        if not m.startswith("benchmark.") or _floor(m) not in FLOORS:
            continue
        for d in deps:
            if d.startswith("benchmark.") and _floor(d) != _floor(m) and FLOORS[_floor(d)] >= FLOORS[_floor(m)]:
                up.append(f"{m} -> {d}")
    assert up == []


def test_benchmark_keeps_its_modules_in_folders():
    top = sorted(p.name for p in (REPO / "benchmark").glob("*.py"))
    assert len(top) <= 6, top
    assert {p.name for p in (REPO / "benchmark").iterdir() if p.is_dir() and (p / "__init__.py").is_file()} \
        == {"store", "experiments", "train", "report", "run"}
    for folder in ("store", "experiments", "train", "report", "run"):
        doc = ast.get_docstring(ast.parse((REPO / "benchmark" / folder / "__init__.py").read_text()))
        assert doc and "import" in doc.lower(), f"benchmark/{folder}/__init__.py says what it holds and may import"
