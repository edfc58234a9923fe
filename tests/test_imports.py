"""Who may import whom: no import cycles in the package; pymavlink only in link/, mavsdk only in link/px4.py, zenoh
only in status/.

Walks every module's import statements (top-level and inside functions alike) with the standard ast module."""

import ast
from pathlib import Path

import daa_service

PACKAGE = Path(daa_service.__file__).parent


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every module this file imports (absolute names), including names imported from a package."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {m for m in _imports(p) if m in files and m != name} for name, p in files.items()}


def test_no_module_outside_link_imports_pymavlink_and_none_outside_status_imports_zenoh():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        roots = {m.split(".")[0] for m in _imports(path)}
        if not rel.startswith("link/"):
            assert "pymavlink" not in roots, rel
        if rel != "link/px4.py":
            assert "mavsdk" not in roots, rel
        if not rel.startswith("status/"):
            assert "zenoh" not in roots, rel


def test_the_package_has_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " → ".join(path[path.index(n):] + [n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_walk_sees_imports_inside_functions():
    """The walker is not blind: cli.py imports the service only inside a function."""
    assert "daa_service.service" in _imports(PACKAGE / "cli.py")
    assert "daa_service.config" in _graph()["daa_service.settings"]
