"""The tutorial (docs/tutorial.py) runs, and its figures keep their names and sizes.

It is executed as docs/render_tutorial.py executes it (jupytext reads the script as a
notebook, nbclient runs it in ipykernel's "python3" kernel, nbconvert writes the markdown),
with its figures in a temporary folder, and compared with the committed ones in
docs/tutorial_files/. After a change to the tutorial, render it again and commit the
result: ``python docs/render_tutorial.py`` rewrites docs/tutorial.md and docs/tutorial_files/.
About a minute. Running the tutorial rewrites no committed file, and it says in one line
which committed file it lacks before it computes or writes anything (issue 36).
"""
import hashlib
import importlib.util
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
COMMITTED = DOCS / "tutorial_files"
IMAGE_LINK = re.compile(r"^!\[[^\]]*\]\(([^)\s]+\.png)\)", re.MULTILINE)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels, from the PNG's header (IHDR)."""
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def render_module():
    spec = importlib.util.spec_from_file_location("render_tutorial", DOCS / "render_tutorial.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_markdown_links_every_committed_figure():
    linked = IMAGE_LINK.findall((DOCS / "tutorial.md").read_text())
    assert linked and all(link.startswith("tutorial_files/") for link in linked), linked
    assert sorted(Path(link).name for link in linked) == sorted(p.name for p in COMMITTED.glob("*.png"))


def committed_bytes() -> dict:
    """sha256 of every committed file the tutorial could write: its figures and markdown."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in [*COMMITTED.glob("*"), DOCS / "tutorial.md"]}


@pytest.mark.long(25)
def test_the_tutorial_runs_and_its_figures_keep_their_names_and_sizes(tmp_path):
    render = render_module()
    figures = tmp_path / "figures"
    untouched = committed_bytes()
    notebook = render.execute(figures)                 # raises if a cell fails
    assert committed_bytes() == untouched, "the tutorial wrote into docs/tutorial_files/"
    made = {p.name: png_size(p) for p in figures.glob("*.png")}
    committed = {p.name: png_size(p) for p in COMMITTED.glob("*.png")}
    assert made == committed, ("the tutorial's figures differ from docs/tutorial_files/ "
                               "(names or width x height); render it again: "
                               "python docs/render_tutorial.py")
    linked = IMAGE_LINK.findall(render.markdown(notebook))
    assert sorted(Path(link).name for link in linked) == sorted(committed)


def helpers_in_a_subprocess(code: str, tmp_path: Path, **env_changes) -> subprocess.CompletedProcess:
    """``code`` run after ``import tutorial_helpers`` in a fresh interpreter from docs/, as
    ``python docs/tutorial.py`` imports it, TUTORIAL_FIGURES unset unless given."""
    env = {k: v for k, v in os.environ.items() if k != "TUTORIAL_FIGURES"}
    env.update(env_changes)
    return subprocess.run([sys.executable, "-c", "import tutorial_helpers as h\n" + code],
                          cwd=DOCS, env=env, capture_output=True, text=True, timeout=120)


def test_without_a_named_folder_the_figures_go_to_a_new_temporary_one(tmp_path):
    done = helpers_in_a_subprocess("print(h.FIG_DIR, h.FIGURES_ASKED)", tmp_path)
    assert done.returncode == 0, done.stderr
    folder, asked = done.stdout.split()
    try:
        assert asked == "False" and Path(folder).is_dir()
        assert DOCS not in Path(folder).resolve().parents, folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    named = helpers_in_a_subprocess("print(h.FIG_DIR)", tmp_path, TUTORIAL_FIGURES=str(tmp_path / "f"))
    assert named.stdout.strip() == str(tmp_path / "f")


def test_a_missing_committed_file_is_named_in_one_line_before_anything_runs(tmp_path):
    """check_inputs on a root without the committed summaries it reads: what
    ``python docs/tutorial.py`` says in a tree without them (it runs at import, first)."""
    done = helpers_in_a_subprocess(f"h.check_inputs(__import__('pathlib').Path({str(tmp_path)!r}))",
                                   tmp_path, TUTORIAL_FIGURES=str(tmp_path / "f"))
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    line, = done.stderr.strip().splitlines()
    for words in ("results/sealed/summary.json", "git checkout -- results/sealed",
                  "results/sealed-paper-text/measures.json", "docs/results.md"):
        assert words in line, line
    source = (DOCS / "tutorial_helpers.py").read_text()
    assert source.index("\ncheck_inputs()") < source.index("FIG_DIR ="), "checked before the figures' folder"
    first_code = next(line for line in (DOCS / "tutorial.py").read_text().splitlines()
                      if line and not line.startswith("#"))
    assert first_code.startswith("import tutorial_helpers"), first_code


def test_the_tutorial_reads_the_folders_the_claims_read():
    """docs/tutorial_helpers.py names, before it imports anything, the folders that
    harness.claims names by MAIN: re-pointing one without the other fails here."""
    from harness import claims
    source = (DOCS / "tutorial_helpers.py").read_text()
    for role in ("main", "paper_text"):
        name = os.path.basename(claims.folders()[role])
        assert f'Path("results") / "{name}"' in source, (role, name)


@pytest.mark.parametrize("env, says", [
    ({"TUTORIAL_ENGINE": "bogus"}, "TUTORIAL_ENGINE='bogus': the engine is one of compiled, plain"),
    ({"TUTORIAL_FIGURES": "A_FILE"}, "is a file, not a folder (the figures' folder"),
    ({"NUMBA_NUM_THREADS": "0"}, "NUMBA_NUM_THREADS='0': numba's thread count must be a positive integer"),
], ids=["engine=bogus", "figures=a-file", "numba-threads=0"])
def test_the_tutorials_environment_is_checked_by_name_before_anything_runs(tmp_path, env, says):
    """TUTORIAL_ENGINE=bogus ran the compiled engine with no word, TUTORIAL_FIGURES=<a file>
    gave FileExistsError, NUMBA_NUM_THREADS=0 numba's error at import."""
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    env = {k: v.replace("A_FILE", str(a_file)) for k, v in env.items()}
    done = helpers_in_a_subprocess("print('ran')", tmp_path, **env)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    line, = done.stderr.strip().splitlines()
    assert line.startswith("docs/tutorial.py: ") and says in line, line
    assert a_file.read_text() == "x"
