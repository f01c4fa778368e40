"""The experiment's harness: what runs the paper's experiment, checks it and reads it, kept
apart from the algorithm (``cgrail.py``, ``actor_critic.py``) and the world
(``kinematics.py``, ``scene.py``) so that a reader can skip it, as the compiled engine
(``compiled/``) beside them can be.

- ``experiment``: a results folder (fingerprint, logs, checkpoints, timing, held-out trials);
- ``checkpoint``: a run's state as data only (a checkpoint that cannot run code);
- ``analysis``, ``plots``: ``summary.json``, ``measures.json``, ``comparison.md`` and the
  figures;
- ``claims``: the docs' claims tables and each reference folder's ``comparison.md``,
  written from the committed results (``--check`` says what differs);
- ``reachability``, ``planning``, ``diagnosis``: the scenes' geometry (ceilings, IK and RRT
  checks) and the per-context diagnosis of a run;
- ``bench``: the speed benchmark and the protocol's accounting;
- ``engine_check``: how often the two engines' rounding changes an attempt;
- ``reading_path``: the lines of code a student reads for Algorithm 1 and its expert.

Each runs as ``python -m harness.NAME --help``; ``run_paper.py`` (the main job) and
``replay.py`` stay at the top level.
"""
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # the repository
