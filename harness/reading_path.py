"""The reading path: how many lines of code a student reads for Algorithm 1 and its expert.

The files are the agent (``cgrail.py``: Algorithm 1 and the components of section IV) and
the expert (``actor_critic.py``: the Appendix's actor-critic and the time-step loop of a
trial); a line of code is what is left without docstrings, comments and blank lines
(``harness.experiment.code_text``, the code hash's reading). The world they act in
(``kinematics.py``, ``scene.py``) is counted apart: a reader of the algorithm can take it as
given.

    python -m harness.reading_path
"""
from __future__ import annotations

import argparse
import os

from harness import ROOT
from harness.experiment import code_text

ALGORITHM = ("cgrail.py", "actor_critic.py")      # Algorithm 1 and the Appendix's expert
WORLD = ("kinematics.py", "scene.py")             # the robot and the scene they act in


def lines_of_code(name: str, root: str = ROOT) -> int:
    """Lines of ``name`` that are code: no docstring, comment or blank line."""
    with open(os.path.join(root, name), encoding="utf-8") as f:
        text = code_text(f.read())
    return len(text.splitlines()) if text else 0


def main(argv=None) -> int:
    argparse.ArgumentParser(prog="python -m harness.reading_path",
                            description=__doc__.split("\n\n")[0]).parse_args(argv)
    for title, files in (("Algorithm 1 and its expert", ALGORITHM), ("the world", WORLD)):
        counts = {name: lines_of_code(name) for name in files}
        listed = ", ".join(f"{name} {n}" for name, n in counts.items())
        print(f"{title}: {sum(counts.values())} lines of code ({listed})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
