"""The project's modules import one way: no cycle, and no import hidden in a function to
dodge one (function-level imports are kept for optional or heavy extras only)."""
import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The project's modules by import name: the top level's and the harness package's.
MODULES = {name[:-3]: os.path.join(ROOT, name) for name in os.listdir(ROOT) if name.endswith(".py")}
for package in ("harness", "compiled"):
    MODULES |= {(package if name == "__init__.py" else f"{package}.{name[:-3]}"):
                os.path.join(ROOT, package, name)
                for name in os.listdir(os.path.join(ROOT, package)) if name.endswith(".py")}


def project_imports(name: str, top_level_only: bool) -> set[str]:
    """The project modules that ``name`` imports (anywhere, or at module level only);
    ``from harness import x`` imports ``harness.x``; importing ``compiled.x`` imports the
    package ``compiled`` too."""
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
    found |= {module.split(".")[0] for module in found        # a package's __init__ runs first
              if module.split(".")[0] != name.split(".")[0]}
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
    assert "checks" in graph["scene"] and "harness.experiment" in graph["run_paper"]
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph))}"


def test_project_modules_are_imported_at_module_level():
    """A project module imported inside a function is a cycle being dodged."""
    for name in MODULES:
        hidden = project_imports(name, False) - project_imports(name, True) - {name}
        assert not hidden, f"{name} imports {sorted(hidden)} inside a function"


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


# The model: what a student reads, plain Python, numpy and Pinocchio (docs/design.md).
MODEL = ("cgrail", "actor_critic", "kinematics", "scene", "checks")
# What the model may import beside the standard library.
MODEL_THIRD_PARTY = {"numpy", "pinocchio"}


def third_party_imports(name: str) -> set[str]:
    """The top-level names of the modules ``name`` imports that are not the project's and
    not the standard library's."""
    import sys
    with open(MODULES[name], encoding="utf-8") as f:
        tree = ast.parse(f.read())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != "__future__"
            and m not in MODULES}


def test_the_model_imports_no_numba_nothing_compiled_and_nothing_of_the_harness():
    """The seam (issue 34): the model's files run alone; the compiled engine and the harness
    import the model, never the other way (dynamic imports by name are refused too)."""
    for name in MODEL:
        imported = project_imports(name, top_level_only=False)
        assert imported <= set(MODEL), f"{name} imports {sorted(imported - set(MODEL))}"
        assert third_party_imports(name) <= MODEL_THIRD_PARTY, \
            f"{name} imports {sorted(third_party_imports(name) - MODEL_THIRD_PARTY)}"
        with open(MODULES[name], encoding="utf-8") as f:
            text = f.read()
        assert "import_module" not in text and "__import__" not in text, name
    assert "compiled" in project_imports("harness.experiment", top_level_only=True)
    assert "cgrail" in project_imports("compiled.engine", top_level_only=True)


def test_the_import_check_sees_a_forbidden_import(tmp_path, monkeypatch):
    """The check above can fail: a model file importing numba, the compiled package or the
    harness is named."""
    for line in ("import numba", "from compiled import engine", "from harness import plots"):
        bad = tmp_path / "bad.py"
        bad.write_text(line + "\n")
        monkeypatch.setitem(MODULES, "bad", str(bad))
        assert third_party_imports("bad") - MODEL_THIRD_PARTY or \
            project_imports("bad", top_level_only=False) - set(MODEL), line


def test_a_run_imports_neither_the_figures_nor_the_verdicts_libraries():
    """run_paper.py and every run worker import it: pyplot (the figures) and scipy.stats (the
    verdicts' bootstrap) are imported where they are first used, not at import (together
    about 0.8 s that every subprocess of a run and of the suite paid; numba's own import
    takes scipy's package, a few ms)."""
    import subprocess
    import sys
    probe = ("import sys, run_paper; "
             "print(sorted(m for m in ('matplotlib.pyplot', 'scipy.stats') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))), check=True)
    assert done.stdout.strip() == "[]", done.stdout
