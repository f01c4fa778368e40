"""The tutorial's helpers (docs/tutorial.py), kept out of what a student reads.

Importing this module first checks that the committed files the tutorial reads are there
(the summary.json and measures.json of results/sealed and results/sealed-paper-text: one
line naming what is missing and how to get it, before anything is computed or written), puts the repository's own modules first on
the path (whether the tutorial runs as a script, as a notebook in docs/ or in the tests: an
installed copy of the package elsewhere must not be picked up instead), makes matplotlib
draw into files, and names the figures' folder: the one the environment variable
TUTORIAL_FIGURES names (docs/render_tutorial.py names docs/tutorial_files/, the tests a
temporary folder), else a new temporary folder, so that running the tutorial never rewrites
the committed figures. Then: figures saved under stable names and shown; the agent's trials
run with the arm's path kept where a section draws it; log fields parsed back.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent          # docs/.. : the repository
# What the tutorial reads and does not compute: the committed reference run and, beside it,
# C-GRAIL with our three additions off (sections 7-9): harness.claims's folders for MAIN
# (tests/test_tutorial.py holds them equal).
COMMITTED = Path("results") / "sealed"
COMMITTED_SUMMARY = COMMITTED / "summary.json"
COMMITTED_MEASURES = COMMITTED / "measures.json"
PAPER_TEXT = Path("results") / "sealed-paper-text"
PAPER_TEXT_SUMMARY = PAPER_TEXT / "summary.json"
PAPER_TEXT_MEASURES = PAPER_TEXT / "measures.json"


def check_inputs(root: Path = ROOT) -> None:
    """Stop with one line on stderr and exit status 2 (the project's rule for an input that
    cannot be used) if a committed file the tutorial reads is missing."""
    how = {path: f"restore it with `git checkout -- {path.parent}`, or recompute it with the "
                 "command docs/results.md gives for that folder"
           for path in (COMMITTED_SUMMARY, COMMITTED_MEASURES, PAPER_TEXT_SUMMARY, PAPER_TEXT_MEASURES)}
    missing = [path for path in how if not (root / path).is_file()]
    if missing:
        print("docs/tutorial.py reads committed files that are missing here: "
              + "; ".join(f"{path} ({how[path]})" for path in missing), file=sys.stderr)
        raise SystemExit(2)


ENGINES = ("compiled", "plain")


def environment_problem(environ=os.environ) -> str | None:
    """What is wrong with the tutorial's environment variables (None: nothing):
    TUTORIAL_ENGINE, one of the two engines; TUTORIAL_FIGURES, a folder (or one to make);
    NUMBA_NUM_THREADS, a positive integer."""
    engine = environ.get("TUTORIAL_ENGINE")
    if engine is not None and engine not in ENGINES:
        return f"TUTORIAL_ENGINE={engine!r}: the engine is one of {', '.join(ENGINES)}"
    figures = environ.get("TUTORIAL_FIGURES")
    if figures:
        path = Path(figures)
        while not path.exists() and path != path.parent:
            path = path.parent
        if not path.is_dir():
            return (f"TUTORIAL_FIGURES={figures!r}: {path} is a file, not a folder (the "
                    "figures' folder, made if it is missing)")
    import checks                 # the repository's: no numba, nothing else imported
    return checks.numba_threads_problem(environ)


def check_environment() -> None:
    """Stop with one line on stderr and exit status 2 if an environment variable the
    tutorial reads cannot be used."""
    problem = environment_problem()
    if problem:
        print(f"docs/tutorial.py: {problem}", file=sys.stderr)
        raise SystemExit(2)


check_inputs()                   # before anything is computed or written
sys.path.insert(0, str(ROOT))
check_environment()

import matplotlib  # noqa: E402  (after the check)

matplotlib.use("Agg")            # figures are files first; the notebook shows the saved file

import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402

import cgrail  # noqa: E402
from cgrail import Agent  # noqa: E402
from harness import analysis  # noqa: E402  (after the path: the repository's own modules)
from harness import plots  # noqa: E402

assert Path(cgrail.__file__).resolve().parent == ROOT, cgrail.__file__
FIGURES_ASKED = bool(os.environ.get("TUTORIAL_FIGURES"))   # a folder was named for them
FIG_DIR = (Path(os.environ["TUTORIAL_FIGURES"]) if FIGURES_ASKED
           else Path(tempfile.mkdtemp(prefix="cgrail-tutorial-figures-")))
FIG_DIR.mkdir(parents=True, exist_ok=True)


def in_notebook() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    return get_ipython() is not None


def show_file(path: Path) -> None:
    """Show a saved figure: in a notebook rendered into a named folder (TUTORIAL_FIGURES),
    as a markdown link to the file, relative to the notebook's folder (so that the rendered
    markdown links the PNG instead of embedding it); in a notebook otherwise, the image
    itself; as a script, by its path."""
    if in_notebook():
        from IPython.display import Image, Markdown, display
        if FIGURES_ASKED:
            link = os.path.relpath(path, Path.cwd()).replace(os.sep, "/")
            display(Markdown(f"![{path.stem}]({link})"))
        else:
            display(Image(filename=str(path)))
    else:
        print(f"[figure] {path}")


def show(fig, name: str, dpi: int = 100) -> None:
    """Save ``fig`` as FIG_DIR/name (fixed size: no tight bounding box) and show it."""
    fig.savefig(FIG_DIR / name, dpi=dpi)
    plt.close(fig)
    show_file(FIG_DIR / name)


def goal_label(target: int) -> str:
    """A goal by the paper's name, from its target: goals 1, 2, 3 are the left, centre and
    right targets. (The agent numbers its goals in the order it discovers them; that
    internal index is printed only where a goal is discovered.)"""
    return analysis.PAPER_GOAL_NAMES[target]


def bits(text: str) -> np.ndarray:
    """A TrialRecord's context string ("010000110") as the 9 bits phi."""
    return np.array([int(c) for c in text], dtype=np.uint8)


def run_trials(agent: Agent, n: int, keep=lambda record: False):
    """``agent.run_trial()`` n times: the TrialRecords, and the Attempt (the arm's path) of
    the trials that ``keep(record)`` selects. A TrialRecord does not carry the path, so
    ``agent.act`` is wrapped for the duration to remember the last one."""
    act, last, records, kept = agent.act, [], [], {}

    def act_and_remember(*args, **kwargs):
        last[:] = [act(*args, **kwargs)]
        return last[0]

    agent.act = act_and_remember
    try:
        for _ in range(n):
            record = agent.run_trial()
            records.append(record)
            if keep(record):
                kept[record.trial] = last[0]
    finally:
        del agent.act                 # back to the class's method
    return records, kept


def phi_of(text: str) -> tuple:
    """A TrialRecord's phi_g string ("0:1,1:0") as the context tuple ((0, 1), (1, 0))."""
    return tuple(tuple(int(v) for v in pair.split(":")) for pair in text.split(",") if pair)


def performance_panel(ax, records, title: str) -> None:
    """Training performance of each goal over one run's TrialRecords, as the paper's Fig. 3
    plots it (its window is ours, the paper gives none: the last 50 attempts at the goal),
    drawn from its 50th attempt on."""
    run = as_run(records)
    for t in range(3):
        ax.plot(analysis.reading_trials(len(records)),
                analysis.performance_curve(run, t, len(records), full_windows_only=True),
                color=plots.GOAL_COLOURS[t], label=analysis.PAPER_GOAL_NAMES[t])
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("trial")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)


def as_run(records) -> dict:
    """TrialRecords as the arrays ``analysis`` reads from a log (experiment.load_run)."""
    return {"trial": np.array([r.trial for r in records]),
            "target": np.array([r.goal_target for r in records]),
            "gm": np.array([r.gm for r in records])}


def context_in_words(text: str, target: int) -> str:
    """A goal's context phi_g as the log writes it ("0:0,1:1") in words, for the goal of
    ``target``: its own boxes by side ("left box absent, middle box present"), another
    target's with that target's goal ("left box of goal 2 present"); "" is the blank context."""
    from scene import SIDES
    words = []
    for k, bit in phi_of(text):
        side, owner = SIDES[k % 3], k // 3
        box = f"{side} box" if owner == target else f"{side} box of goal {owner + 1}"
        words.append(f"{box} {'present' if bit else 'absent'}")
    return ", ".join(words) or "the blank context (no box read yet)"
