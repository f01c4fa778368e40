"""Render the tutorial: execute docs/tutorial.py as a notebook, write docs/tutorial.md.

    python docs/render_tutorial.py

jupytext reads the percent-format script as a notebook, nbclient executes it in the
"python3" kernel of ipykernel (jupyter_client starts it with this interpreter), with the
notebook's folder, docs/, as its working directory and the figures written to
docs/tutorial_files/ (the tutorial's TUTORIAL_FIGURES); nbconvert's markdown exporter turns
the executed notebook into docs/tutorial.md. The tutorial shows each figure as a markdown
link to its PNG file, so the markdown links the committed PNGs and embeds nothing.
tests/test_tutorial.py runs the same :func:`execute` with the figures in a temporary folder.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jupytext
import nbformat
from nbclient import NotebookClient

DOCS = Path(__file__).resolve().parent
SCRIPT = DOCS / "tutorial.py"
FIGURES = DOCS / "tutorial_files"
MARKDOWN = DOCS / "tutorial.md"


def execute(figures: Path = FIGURES, timeout: int = 600) -> nbformat.NotebookNode:
    """The tutorial executed as a notebook, its figures written to ``figures``; a cell that
    fails raises nbclient's CellExecutionError with the cell's traceback."""
    notebook = jupytext.read(SCRIPT)
    saved = os.environ.get("TUTORIAL_FIGURES")
    os.environ["TUTORIAL_FIGURES"] = str(figures)      # the kernel inherits the environment
    try:
        NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                       resources={"metadata": {"path": str(DOCS)}}).execute()
    finally:
        if saved is None:
            del os.environ["TUTORIAL_FIGURES"]
        else:
            os.environ["TUTORIAL_FIGURES"] = saved
    return notebook


def markdown(notebook: nbformat.NotebookNode) -> str:
    """The executed notebook as markdown: text, code, printed outputs, figure links."""
    from nbconvert import MarkdownExporter
    body, resources = MarkdownExporter().from_notebook_node(notebook)
    if resources.get("outputs"):          # an embedded image would land beside the markdown
        raise ValueError(f"the tutorial embedded images: {sorted(resources['outputs'])}; "
                         "show figures with its show() helper")
    return body


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    FIGURES.mkdir(exist_ok=True)
    for old in FIGURES.glob("*.png"):      # a figure no longer made must not linger
        old.unlink()
    MARKDOWN.write_text(markdown(execute(FIGURES)))
    print(f"{MARKDOWN.relative_to(DOCS.parent)}, {len(list(FIGURES.glob('*.png')))} figures "
          f"in {FIGURES.relative_to(DOCS.parent)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
