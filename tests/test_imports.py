"""The project's modules import one way: no cycle, and no import hidden in a function to
dodge one (function-level imports are kept for optional or heavy extras only)."""
import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The project's modules by import name: the top level's and the harness package's.
MODULES = {name[:-3]: os.path.join(ROOT, name) for name in os.listdir(ROOT) if name.endswith(".py")}
MODULES |= {("harness" if name == "__init__.py" else f"harness.{name[:-3]}"):
            os.path.join(ROOT, "harness", name)
            for name in os.listdir(os.path.join(ROOT, "harness")) if name.endswith(".py")}


def project_imports(name: str, top_level_only: bool) -> set[str]:
    """The project modules that ``name`` imports (anywhere, or at module level only);
    ``from harness import x`` imports ``harness.x``."""
    with open(MODULES[name], encoding="utf-8") as f:
        tree = ast.parse(f.read())
    nodes = tree.body if top_level_only else ast.walk(tree)
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in MODULES
                      else node.module for alias in node.names}
    return found & set(MODULES)


def find_cycle(graph: dict) -> list | None:
    """A cycle of the directed graph, as a list of nodes, or None."""
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt, path + [nxt])
                if cycle:
                    return cycle
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node, [node])
            if cycle:
                return cycle
    return None


def test_the_import_graph_has_no_cycle():
    graph = {name: project_imports(name, top_level_only=False) - {name} for name in MODULES}
    assert {"cgrail", "harness.experiment", "run_paper", "harness.analysis", "harness.plots"} <= set(graph)
    assert "harness.checks" in graph["scene"] and "harness.experiment" in graph["run_paper"]
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_project_modules_are_imported_at_module_level():
    """A project module imported inside a function is a cycle being dodged."""
    for name in MODULES:
        hidden = project_imports(name, False) - project_imports(name, True) - {name}
        assert not hidden, f"{name} imports {sorted(hidden)} inside a function"


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
