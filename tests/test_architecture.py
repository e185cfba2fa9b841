"""The code's shape: no import cycles anywhere (lazy imports inside functions included), and the controller's
modules layered as ``docs/design.md`` §4 draws them."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("schemas", "services", "sim", "tools")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module → the project modules it imports (at the top or inside a function)."""
    files = {_module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in files else base for alias in node.names]
            graph[name] |= {t for t in targets if t in files and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_graph_sees_lazy_imports() -> None:
    graph = import_graph()
    assert "services.controller.law" in graph["services.controller.paper_laws"]
    assert "services.controller.config" in graph["tools.launcher"]  # imported inside a function


def test_there_is_no_import_cycle() -> None:
    assert cycles(import_graph()) == []


def test_a_cycle_is_found_when_there_is_one() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_laws_do_not_know_the_controllers_built_on_them() -> None:
    graph = import_graph()
    law = graph["services.controller.law"]
    assert not any(name.startswith(("services.controller.robust", "services.controller.paper_laws")) for name in law)


def test_the_simulator_and_the_cli_do_without_the_controller_service() -> None:
    graph = import_graph()
    for module in ("sim.plant", "sim.motors", "sim.fleet", "tools.args"):
        assert not any(name.startswith("services.controller") for name in graph[module]), (module, graph[module])


def test_the_key_table_in_the_docs_lists_every_key_with_its_message() -> None:
    from schemas.keys import KEY_TABLE

    text = (ROOT / "docs/keys.md").read_text()
    for spec in KEY_TABLE:
        vehicle = "_" if spec.scope == "fleet" else "<v>"
        pattern = f"| `fleet/{vehicle}/{spec.suffix.replace('{service}', '<service>')}` |"
        row = next((line for line in text.splitlines() if line.startswith(pattern)), None)
        assert row is not None, f"docs/keys.md has no row for {spec.name}"
        assert spec.model is None or f"`{spec.model.__name__}`" in row, row


def test_the_docs_and_readme_link_only_inside_the_repository() -> None:
    import re

    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)", path.read_text()):
            if target.startswith(("http://", "https://")):
                continue
            assert (path.parent / target).resolve().is_relative_to(ROOT), (path, target)
            assert (path.parent / target).exists(), (path, target)
    for path in [p for package in ("schemas", "services", "sim", "tools") for p in (ROOT / package).rglob("*.py")]:
        assert "shared/" not in path.read_text() and "DESIGN §" not in path.read_text(), path
