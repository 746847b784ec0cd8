"""The package's layering: imports run one way, and the command line is the top floor."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "bstcodec"
LAYERS = ("io", "model", "coding", "format", "apps")
#: The README's length limit (issue 26).
README_MAX_LINES = 250


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The bstcodec modules a file imports (at any depth: lazy imports count)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("bstcodec")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("bstcodec"):
                found.add(target)
                found |= {f"{target}.{a.name}" for a in node.names}
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}


def test_the_folders_name_the_layers():
    assert all((PACKAGE / layer / "__init__.py").is_file() for layer in LAYERS)
    top = sorted(p.stem for p in PACKAGE.glob("*.py"))
    assert len(top) <= 9, top  # the rest lives in the layers' folders


def test_nothing_imports_the_command_line():
    importers = {m for m, deps in _graph().items() if "bstcodec.apps.cli" in deps}
    assert importers <= {"bstcodec.__main__"}, importers


def test_no_import_circle():
    graph = _graph()
    # packages import their own modules (``from . import x``): a module importing its package's
    # __init__ for a name is not a circle through that package's other modules.
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            if m.startswith(d + ".") or d == "bstcodec":  # a package and its own modules
                continue
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join(path[path.index(d) :] + [d]))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_layers_only_import_downward():
    """io never imports the model, the format or the apps; nothing below apps imports apps.

    (The C3D writer takes the analog channels' stored representations, ``coding.channels.Channel``,
    as the decoder hands them over: the one step from io into coding.)
    """
    below = {"io": {"model", "format", "apps"}, "coding": {"apps"}, "model": {"apps"}, "format": {"apps"}}
    for m, deps in _graph().items():
        layer = m.split(".")[1] if m.count(".") else ""
        for d in deps:
            other = d.split(".")[1] if d.count(".") else ""
            assert other not in below.get(layer, set()), f"{m} imports {d}"


def test_tools_readme_lists_every_tool():
    tools = Path(__file__).resolve().parents[1] / "tools"
    listed = (tools / "README.md").read_text(encoding="utf-8")
    scripts = [p.name for p in tools.glob("*.py") if p.name != "__init__.py"]
    assert scripts and all(f"`{name}`" in listed for name in scripts), scripts
    assert "`fuzz/`" in listed


def test_the_readme_is_short():
    """A user's document (issue 26): at most README_MAX_LINES lines; the history lives in docs/."""
    readme = PACKAGE.parent / "README.md"
    assert len(readme.read_text(encoding="utf-8").splitlines()) <= README_MAX_LINES
