"""The package's layering, read from the source (no import is run): the CLI sits on top, and
no two drystack modules import each other, directly or round a loop, at module level or inside
a function."""

import ast
from pathlib import Path

import drystack

SRC = Path(drystack.__file__).parent


def _modules() -> dict[str, Path]:
    mods = {}
    for f in sorted(SRC.rglob("*.py")):
        parts = list(f.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = f
    return mods


def _imports(mods: dict[str, Path]) -> dict[str, dict[str, int]]:
    """Each module's drystack imports (module level and in functions; not those for
    annotations only): module -> line."""

    def owner(name: str) -> str | None:  # the drystack module an imported name lives in
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for m, f in mods.items():
        package = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        edges = {}
        tree = ast.parse(f.read_text(encoding="utf-8"))
        typing_only = {  # imports under ``if TYPE_CHECKING:`` are for annotations, never run
            id(n)
            for block in ast.walk(tree)
            if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
            for stmt in block.body
            for n in ast.walk(stmt)
        }
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package[: len(package) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for n in names:
                t = owner(n) if n.startswith("drystack") else None
                if t and t != m:
                    edges.setdefault(t, node.lineno)
        graph[m] = edges
    return graph


def test_no_subsystem_imports_the_cli():
    graph = _imports(_modules())
    inside = lambda m: m == "drystack.cli" or m.startswith("drystack.cli.")  # noqa: E731
    offenders = [
        f"{m} (line {line})"
        for m, edges in graph.items()
        if not inside(m) and m != "drystack.__main__"
        for t, line in edges.items()
        if inside(t)
    ]
    assert offenders == []


def test_no_import_cycles():
    graph = _imports(_modules())
    # a depth-first search for a back edge; the loop it closes is reported
    state, path, loops = {}, [], []

    def visit(m):
        state[m] = "open"
        path.append(m)
        for t in graph[m]:
            if state.get(t) == "open":
                loops.append(" -> ".join(path[path.index(t) :] + [t]))
            elif t not in state:
                visit(t)
        path.pop()
        state[m] = "done"

    for m in graph:
        if m not in state:
            visit(m)
    assert loops == []


def test_the_check_sees_imports_inside_functions(tmp_path):
    # the checks above would pass on a tree they could not read; this one they must see
    graph = _imports(_modules())
    assert "drystack.bench.commands" in graph["drystack.cli"]  # imported in build_parser
    assert "drystack.console" in graph["drystack.bench.commands"]  # imported in functions
