"""The layers point one way (docs/architecture.md): read from the source's import statements."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ms_rcgrasp", "workers", "orchestrator")
LAYER = {"ms_rcgrasp": 0, "workers": 1, "orchestrator": 2}
"""a package may import its own layer and those below it"""
FORBIDDEN = {
    "ms_rcgrasp.rl": ("ms_rcgrasp.teleop",),  # learning reads demo sets (ms_rcgrasp.demos), never the teleop stack
    "ms_rcgrasp.demos": ("ms_rcgrasp.teleop", "ms_rcgrasp.rl"),
    "ms_rcgrasp.tasks": ("ms_rcgrasp.rl", "ms_rcgrasp.teleop", "ms_rcgrasp.demos"),
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module_level: bool) -> set[str]:
    """Modules `path` imports, not under `if TYPE_CHECKING:` (annotations only); `module_level`:
    only the statements that run when it is imported (not those inside functions)."""
    tree = ast.parse(path.read_text())
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if module_level and isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if isinstance(child, ast.Import):
                found.update(alias.name for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                found.add(base)
                found.update(f"{base}.{alias.name}" for alias in child.names)
            visit(child)

    visit(tree)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def _graph(module_level: bool = False) -> dict[str, set[str]]:
    files = [p for package in PACKAGES for p in (ROOT / package).rglob("*.py")]
    modules = {_module_name(p): p for p in files}
    return {name: {m for m in _imports(path, module_level) if m in modules and m != name}
            for name, path in modules.items()}


GRAPH = _graph()


def test_the_plugin_never_imports_the_applications_built_on_it():
    upward = {(a, b) for a, targets in GRAPH.items() for b in targets
              if LAYER[b.split(".")[0]] > LAYER[a.split(".")[0]]}
    assert not upward, f"imports that point up a layer: {sorted(upward)}"


@pytest.mark.parametrize("package, banned", sorted(FORBIDDEN.items()))
def test_lower_packages_do_not_reach_into_higher_ones(package, banned):
    wrong = {(a, b) for a, targets in GRAPH.items() if a.startswith(package) for b in targets if b.startswith(banned)}
    assert not wrong, f"{package} imports {sorted(wrong)}"


def test_module_level_imports_have_no_circle():
    """Module-level imports only: a cycle there is an import-order bug waiting to happen."""
    graph = _graph(module_level=True)
    colour: dict[str, int] = {}

    def cycle_from(node: str, stack: list[str]) -> list[str] | None:
        colour[node] = 1
        for nxt in sorted(graph[node]):
            if colour.get(nxt) == 1:
                return [*stack, node, nxt]
            if nxt not in colour and (found := cycle_from(nxt, [*stack, node])):
                return found
        colour[node] = 2
        return None

    for start in sorted(graph):
        if start not in colour and (found := cycle_from(start, [])):
            # a package's __init__ importing its own submodules is how packages work, not a circle
            ring = found[found.index(found[-1]):]
            if not all(a.startswith(b + ".") or b.startswith(a + ".") for a, b in zip(ring, ring[1:])):
                pytest.fail(f"import circle: {' -> '.join(ring)}")


def test_the_core_network_knows_no_helper():
    """The IK law reaches a policy only through `rl/policy_inputs.py` (issue 32): the network itself
    imports neither the helpers nor the IK."""
    helpers = {m for m in GRAPH["ms_rcgrasp.rl.policy"] if m.startswith(("ms_rcgrasp.rl.helpers", "ms_rcgrasp.ik"))}
    assert not helpers, f"rl/policy.py imports {sorted(helpers)}"


MAX_MODULE_LINES = 350
"""issue 32's bound: a module the next engineer reads in one sitting"""


def test_no_module_is_longer_than_one_sitting():
    long = {str(p.relative_to(ROOT)): n for package in PACKAGES for p in (ROOT / package).rglob("*.py")
            if "node_modules" not in p.parts and (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by concept): {long}"
