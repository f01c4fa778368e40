"""The tutorial (docs/tutorial.py) runs, and its figures keep their names and sizes.

It is executed as docs/render_tutorial.py executes it (jupytext reads the script as a
notebook, nbclient runs it in ipykernel's "python3" kernel, nbconvert writes the markdown),
with its figures in a temporary folder, and compared with the committed ones in
docs/tutorial_files/. After a change to the tutorial, render it again and commit the
result: ``python docs/render_tutorial.py`` rewrites docs/tutorial.md and docs/tutorial_files/.
About a minute.
"""
import importlib.util
import re
import struct
from pathlib import Path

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


def test_the_tutorial_runs_and_its_figures_keep_their_names_and_sizes(tmp_path):
    render = render_module()
    figures = tmp_path / "figures"
    notebook = render.execute(figures)                 # raises if a cell fails
    made = {p.name: png_size(p) for p in figures.glob("*.png")}
    committed = {p.name: png_size(p) for p in COMMITTED.glob("*.png")}
    assert made == committed, ("the tutorial's figures differ from docs/tutorial_files/ "
                               "(names or width x height); render it again: "
                               "python docs/render_tutorial.py")
    linked = IMAGE_LINK.findall(render.markdown(notebook))
    assert sorted(Path(link).name for link in linked) == sorted(committed)
