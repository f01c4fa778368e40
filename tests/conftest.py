import os
import shutil
import subprocess
import sys

import pytest

from hypothesis import settings

# Tests import the flat top-level modules from the checkout (also without `pip install -e`).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Property tests draw the same examples on every run, so that a failure reproduces
# (HYPOTHESIS_PROFILE=explore draws new ones).
settings.register_profile("project", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "project"))


@pytest.fixture(scope="session")
def made_once(tmp_path_factory):
    """``made_once(name, make)``: a folder that ``make(folder)`` fills once per test session,
    however many pytest-xdist workers ask for it: the first takes the lock and makes it, the
    others wait and read it. (A module's fixture is made once per worker, and the suite's
    costliest ones, its runs, were made twice.) A ``make`` that fails leaves the folder to
    the next. Tests read the folder; they copy it to change it."""
    from harness.experiment import FileLock
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent                    # the session's folder, shared by its workers

    def made(name: str, make):
        folder, done = root / name, root / f"{name}.made"
        with FileLock(str(root / f"{name}.lock"), f"{name} took more than 900 s", wait=900):
            if not done.exists():
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                make(folder)
                done.touch()
        return folder
    return made


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml): one worker more than the cores. Many of the long tests
    wait (on a run's subprocesses and its workers' start, a scheduler's timeout, a stopped
    run's settling, Chromium), and a spare worker keeps the cores busy meanwhile
    (docs/performance.md: the suite on 2 cores with 2 and 3 workers)."""
    return (os.cpu_count() or 1) + 1


def pytest_collection_modifyitems(items):
    """The tests marked ``long(seconds)`` first, the longest first, then the others in their
    order: pytest-xdist hands the tests out one at a time (pyproject.toml), so the long
    ones start on every worker at once and the short ones fill the end (collected in file
    order, the tutorial and the wheel came last, on two workers, while the third waited)."""
    def seconds(item):
        mark = item.get_closest_marker("long")
        return mark.args[0] if mark else 0
    items.sort(key=seconds, reverse=True)       # stable: the short ones keep their order


COMPILING: list[subprocess.Popen] = []     # tests/compile_kernels.py, while it runs


def pytest_configure(config):
    """Before pytest-xdist hands out a test, numba's kernels compiled once, in two processes
    side by side (tests/compile_kernels.py): in a fresh clone, whose cache is empty, every
    worker and every run's subprocess compiled the same kernels at once. They start here and
    the workers start and collect meanwhile; the first collection's end waits for them. A
    failure here is left to the tests, which compile what they need themselves."""
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None) \
            or os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "compile_kernels.py")
    COMPILING.extend(subprocess.Popen([sys.executable, script, part], stdout=subprocess.DEVNULL)
                     for part in ("trial", "world"))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_node_collection_finished(node, ids):
    """No test is handed out before the kernels are compiled (the controller waits here)."""
    while COMPILING:
        COMPILING.pop().wait()
