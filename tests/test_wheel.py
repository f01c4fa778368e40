"""The project as a user installs it, not editable: build the wheel, install it into a fresh
virtual environment outside the repository, and use it from another folder.

The fresh environment sees the running one's packages (numpy, numba, Pinocchio, ...) through
a ``.pth`` file, so that nothing is downloaded; the project's own modules must come from the
wheel, which every import below checks by the module's file.
"""
import glob
import os
import shutil
import subprocess
import sys
import tomllib
import venv

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def top_level_modules() -> list[str]:
    """Every top-level module of the checkout."""
    return sorted(name[:-3] for name in os.listdir(ROOT) if name.endswith(".py"))


PACKAGES = ("compiled", "harness")


def project_modules() -> list[str]:
    """Every module of the checkout, the packages' included: what the wheel holds."""
    modules = top_level_modules()
    for package in PACKAGES:
        modules += [package] + sorted(
            f"{package}.{name[:-3]}" for name in os.listdir(os.path.join(ROOT, package))
            if name.endswith(".py") and name != "__init__.py")
    return modules


def package_data() -> list[str]:
    """The data files pyproject.toml puts in the wheel, relative to the checkout."""
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        listed = tomllib.load(f)["tool"]["setuptools"]["package-data"]
    return [os.path.join(package, name) for package, names in listed.items() for name in names]


def module_file(name: str) -> str:
    """A module's file relative to the checkout (or to site-packages)."""
    return os.path.join(name, "__init__.py") if name in PACKAGES else \
        name.replace(".", os.sep) + ".py"


def run(*args, cwd, timeout=300):
    result = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{' '.join(map(str, args))}:\n{result.stdout}\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def installed(made_once):
    """(the fresh environment's python, a folder outside the repository, its site-packages),
    installed once for the session."""
    setuptools = pytest.importorskip("setuptools")
    if int(setuptools.__version__.split(".")[0]) < 70:
        pytest.fail(f"building the wheel needs setuptools>=70.1 (it has bdist_wheel), found "
                    f"{setuptools.__version__}: pip install -e '.[test]'")
    tmp = made_once("wheel", install)
    python = str(tmp / "env" / "bin" / "python")
    site_packages = run(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))",
                        cwd=tmp).strip()
    return python, tmp / "elsewhere", site_packages


def install(tmp):
    """Build the wheel from a copy of the checkout and install it into ``tmp/env``."""
    source = tmp / "source"           # a copy: the build writes build/ and *.egg-info there
    source.mkdir()
    for package in PACKAGES:
        (source / package).mkdir()
    for name in ["pyproject.toml", "README.md", *package_data()] + [module_file(m) for m in project_modules()]:
        shutil.copy(os.path.join(ROOT, name), source / name)
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
        "-w", str(tmp / "dist"), str(source), cwd=tmp)
    env = tmp / "env"
    venv.EnvBuilder(with_pip=False).create(env)
    python = str(env / "bin" / "python")
    site_packages = run(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))",
                        cwd=tmp).strip()
    ours = [p for p in sys.path if p.endswith(("site-packages", "dist-packages")) and os.path.isdir(p)]
    with open(os.path.join(site_packages, "running-environment.pth"), "w") as f:
        f.writelines(f"import site; site.addsitedir({p!r})\n" for p in ours)
    (wheel,) = glob.glob(str(tmp / "dist" / "cgrail-*.whl"))
    run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
        "-q", wheel, cwd=tmp)
    (tmp / "elsewhere").mkdir()


def test_the_wheel_lists_every_module_of_the_checkout():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        listed = tomllib.load(f)["tool"]["setuptools"]
    assert sorted(listed["py-modules"]) == top_level_modules()
    assert listed["packages"] == list(PACKAGES)


@pytest.mark.long(5)
def test_every_module_imports_from_the_installed_wheel(installed):
    python, elsewhere, site_packages = installed
    code = ("import importlib, sys\n"
            f"for name in {project_modules()!r}:\n"
            "    print(name, importlib.import_module(name).__file__)\n")
    files = dict(line.split(" ", 1) for line in run(python, "-c", code, cwd=elsewhere).splitlines())
    assert sorted(files) == sorted(project_modules())
    for name, path in files.items():
        assert path == os.path.join(site_packages, module_file(name)), f"{name} came from {path}"


@pytest.mark.long(12)
def test_the_installed_run_paper_helps_and_runs_from_another_folder(installed):
    python, elsewhere, site_packages = installed
    assert "--set FIELD=VALUE" in run(python, "-m", "run_paper", "--help", cwd=elsewhere)
    # The main scene's ceilings come with the wheel (harness/ceilings.json): without them
    # the installed run computed them, compiling the flood fill first (10 s of this test).
    # The plain engine: the installed package has no numba cache yet, and compiling the step
    # loop there took 25 s (the compiled engine is held equal to it by tests/test_engines.py).
    assert os.path.isfile(os.path.join(site_packages, "harness", "ceilings.json"))
    run(python, "-m", "run_paper", "--systems", "bandit", "--seeds", "1", "--trials", "20",
        "--eval-every", "0", "--final-eval-trials", "2", "--jobs", "1", "--no-progress",
        "--engine", "plain", "--out", "res", cwd=elsewhere)
    for name in ("experiment.json", "summary.json", "comparison.md", "fig3_performance.png",
                 os.path.join("runs", "bandit-seed0", "log.csv.gz")):
        assert (elsewhere / "res" / name).exists(), name
    assert not glob.glob(os.path.join(site_packages, "__pycache__", "numba-*", "*", "reachability.*")), \
        "the installed run computed the ceilings the wheel carries"
