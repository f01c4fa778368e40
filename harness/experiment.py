"""The experiment's files: what one invocation runs, and everything it writes.

Harness code, not algorithm code: the agent is ``cgrail.py``. This module alone knows the
layout of a results folder,

    <out>/experiment.json            what was asked (:class:`Experiment`), with the code's hash
    <out>/.lock                      held by the run_paper.py that computes into the folder
    <out>/runs/<system>-seed<k>/
        .lock                        held by the task that computes the run
        checkpoint.npz               the run's whole state (agent, Generator, log so far, held-out),
                                     as data only (harness/checkpoint.py: reading it runs no code)
        progress.txt                 trials done, for the progress bar
        timing.json                  where the task's time went (python -m harness.bench --account reads it)
        log.csv.gz                   one line per trial (cgrail.TrialRecord)
        final.json                   held-out evaluations and the goals' summaries
    <out>/summary.json, comparison.md, reachability.json, *.png   (harness/analysis.py, harness/plots.py)
    <out>/timing.json                the invocation's phases: start-up, sweep, figures

how each file is written (atomically: write, then rename) and read back, and the held-out
trials that both the evaluation and the replay run (section V has none: the paper measures
performance on the attempts the agent chooses).
"""
from __future__ import annotations

import ast
import contextlib
import csv
import dataclasses
import gzip
import hashlib
import io
import json
import math
import operator
import os
import re
import time
import tokenize
from typing import Iterator

import numpy as np

import checks as check
import compiled
from cgrail import GM, PLAIN, SYSTEMS, Agent, Attempt, Config, Goal, TrialRecord
from harness import ROOT, checkpoint
from scene import MAIN_SCENE, SCENES, Scene, SceneConfig

FORMAT_VERSION = 3        # of checkpoints and experiment.json: a new layout of the state
LOG_FIELDS = [f.name for f in dataclasses.fields(TrialRecord)]
log_row = operator.attrgetter(*LOG_FIELDS)   # a record's values as a tuple (= astuple, 15x faster)
# The log's column names: the record's fields, Q under the name the log has always had
LOG_COLUMNS = [{"goal_value": "motivation"}.get(name, name) for name in LOG_FIELDS]
# What the code hash covers: every file whose code changes a run's numbers, so that a resume
# never mixes two versions: the simulation, the algorithm, its compiled engine (tested equal
# to the model, but it is what runs, and a kernel's edit that breaks the equality changes the
# numbers), the held-out trials and fresh state (this file), the state a resume reads back
# (harness/checkpoint.py), and of run_paper.py the function that runs a run's trials. Every
# other project file a run imports is in NOT_HASHED, with why: tests/test_shared_folder.py
# walks a run's imports, so that the next file that changes the numbers cannot be missed.
CODE_FILES = ("cgrail.py", "actor_critic.py", "kinematics.py", "scene.py", "checks.py",
              *(os.path.join("compiled", name) for name in
                ("__init__.py", "cache.py", "chain.py", "world.py", "step_loop.py", "engine.py")),
              os.path.join("harness", "experiment.py"), os.path.join("harness", "checkpoint.py"))
CODE_FUNCTIONS = {"run_paper.py": ("advance_run",)}     # a file's functions hashed, not the file
NOT_HASHED = {
    "run_paper.py": "the command line around advance_run (CODE_FUNCTIONS), which runs the trials",
    os.path.join("harness", "__init__.py"): "the repository's path",
    os.path.join("harness", "analysis.py"): "summary.json and comparison.md, read from the "
                                            "runs' final.json and logs at each invocation",
    os.path.join("harness", "plots.py"): "the figures, drawn from the same at each invocation",
    os.path.join("harness", "reachability.py"): "the scene's ceilings for comparison.md, cached "
                                                "in reachability.json with the scene they are of",
    os.path.join("harness", "planning.py"): "reachability's IK and RRT checks",
}
# What runs the agent (cgrail.Engine): the same results on either (tests/test_engines.py).
ENGINES = {"compiled": compiled.ENGINE, "plain": PLAIN}
CHECKPOINT = "checkpoint.npz"       # harness/checkpoint.py's format
LEGACY_CHECKPOINT = "checkpoint.pkl"  # earlier versions' pickle: refused unread (it can run code)
# A file being written is <path>.cgrail-tmp<pid> until it is renamed: this tool's own prefix,
# so that a user's "notes.tmp7" is never taken for one (remove_temporary_files).
TEMPORARY = ".cgrail-tmp"
RUN_LOCK_WAIT = 30.0      # s a task waits for the lock of its run (see RunLock)
EVALUATION_PROGRESS_EVERY = 2_000   # held-out attempts between progress reports (about 2 s)
# The paper's protocol (section V-B), and a first look: C-GRAIL and the context-blind Bandit
# only, long enough for C-GRAIL's held-out success to lead on every goal of the main scene
# (its reference run's lead, averaged over five evaluations, comes at trial 26,000).
PAPER_PROTOCOL = dict(systems=tuple(SYSTEMS), seeds=10, trials=50_000,
                      checkpoint_every=5_000, eval_every=1_000, eval_trials=20,
                      final_eval_trials=1_000)
QUICK_PROTOCOL = dict(systems=("c_grail", "bandit"), seeds=4, trials=30_000,
                      checkpoint_every=10_000, eval_every=2_000, eval_trials=20,
                      final_eval_trials=500)


class CheckpointError(Exception):
    """A checkpoint that cannot be read or belongs to another experiment."""


class ResultsError(Exception):
    """A results folder that cannot be used as asked (unwritable, held by another process,
    missing or holding another experiment); the message names the path."""


class Diverged(Exception):
    """A run's learning diverged (an expert's weights are not finite) under its settings:
    the message names the run, the trial and the settings changed from the paper's."""


# --------------------------------------------------------------------------- what is run
@dataclasses.dataclass(frozen=True)
class Experiment:
    """What one invocation runs; stored as experiment.json in the output folder."""
    systems: tuple
    seeds: tuple
    trials: int
    checkpoint_every: int
    eval_every: int
    eval_trials: int
    final_eval_trials: int = 1000    # held-out attempts per goal by the final agent
    scene: str = MAIN_SCENE          # a name of scene.SCENES
    # ("field", value) for every system's Config, ("system.field", value) for one system's,
    # ("scene.field", value) for the SceneConfig: run_paper's --set options.
    overrides: tuple = ()
    # A name of ENGINES; not in the fingerprint: either engine gives the same results.
    engine: str = "compiled"

    def config(self, system: str) -> Config:
        fields = {k: v for k, v in self.overrides if "." not in k}
        fields.update({k.split(".", 1)[1]: v for k, v in self.overrides
                       if k.startswith(f"{system}.")})
        return Config.preset(system, **fields)

    def scene_config(self) -> SceneConfig:
        return SceneConfig.preset(self.scene, **{k[len("scene."):]: v for k, v in self.overrides
                                                 if k.startswith("scene.")})

    def fingerprint(self) -> dict:
        """Everything that determines the results (the resume check compares it), as JSON
        stores it (tuples as lists)."""
        return json.loads(json.dumps({
            "format_version": FORMAT_VERSION,
            "systems": list(self.systems), "seeds": list(self.seeds), "trials": self.trials,
            "checkpoint_every": self.checkpoint_every, "eval_every": self.eval_every,
            "eval_trials": self.eval_trials, "final_eval_trials": self.final_eval_trials,
            "scene_name": self.scene, "overrides": [list(o) for o in self.overrides],
            "configs": {s: dataclasses.asdict(self.config(s)) for s in self.systems},
            "scene": dataclasses.asdict(self.scene_config()),
            "code": code_hash(),
        }))

    @classmethod
    def load(cls, out: str) -> "Experiment":
        """The Experiment stored in a results folder's experiment.json, each value's kind
        checked (a ValueError or KeyError names the first wrong one: a results folder is
        data from elsewhere)."""
        held = read_json(experiment_path(out))
        if not isinstance(held, dict):
            raise ValueError("experiment.json must hold an object")
        for name, low in (("trials", 1), ("checkpoint_every", 1), ("eval_every", 0),
                          ("eval_trials", 0), ("final_eval_trials", 0)):
            check.whole(name, held[name], low)
        for name, values, kind in (("seeds", held["seeds"], int), ("systems", held["systems"], str),
                                   ("overrides", held["overrides"], list)):
            if not isinstance(values, list) or not all(type(v) is kind for v in values):
                raise ValueError(f"{name} must be a list of {kind.__name__}s, got {short(values)}")
        for seed in held["seeds"]:
            check.whole("seeds", seed, 0)
        for system in held["systems"]:
            check.choice("systems", system, tuple(SYSTEMS))
        check.choice("scene_name", held["scene_name"], tuple(SCENES))
        if not all(len(o) == 2 and type(o[0]) is str for o in held["overrides"]):
            raise ValueError(f"overrides must be [field, value] pairs, got {short(held['overrides'])}")
        return cls(systems=tuple(held["systems"]), seeds=tuple(held["seeds"]),
                   trials=held["trials"], checkpoint_every=held["checkpoint_every"],
                   eval_every=held["eval_every"], eval_trials=held["eval_trials"],
                   final_eval_trials=held["final_eval_trials"], scene=held["scene_name"],
                   overrides=tuple(tuple(o) for o in held["overrides"]))

    def runs(self) -> list[tuple[str, int]]:
        return [(system, seed) for system in self.systems for seed in self.seeds]


def code_hash(here: str | None = None) -> str:
    """Hash of the simulation and algorithm sources: results of other code never mix.

    Docstrings, comments and blank lines are left out (:func:`code_text`), so that editing
    them does not make the committed results look like another experiment's.
    """
    here = here or ROOT
    h = hashlib.sha256()
    for name in CODE_FILES:
        with open(os.path.join(here, name), encoding="utf-8") as f:
            h.update(code_text(f.read()).encode())
    for name, functions in CODE_FUNCTIONS.items():
        with open(os.path.join(here, name), encoding="utf-8") as f:
            source = f.read()
        for function in functions:
            h.update(code_text(function_source(source, function)).encode())
    return h.hexdigest()[:16]


def function_source(source: str, name: str) -> str:
    """The text of the module-level function ``name`` of ``source`` (its decorators aside);
    a ValueError if there is none (CODE_FUNCTIONS names one that was renamed)."""
    for node in ast.parse(source).body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return "\n".join(source.splitlines()[node.lineno - 1:node.end_lineno])
    raise ValueError(f"no function {name} to hash (experiment.CODE_FUNCTIONS)")


def code_text(source: str) -> str:
    """``source`` without its docstrings, comments, trailing spaces and blank lines.

    Cut by position from the text (docstrings found with ``ast``, comments with ``tokenize``),
    so the result does not depend on the Python version's syntax-tree layout.
    """
    cuts = []                                     # (line, col, end line, end col), lines from 1
    for node in ast.walk(ast.parse(source)):
        body = getattr(node, "body", None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            doc = body[0]
            cuts.append((doc.lineno, doc.col_offset, doc.end_lineno, doc.end_col_offset))
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            cuts.append((*token.start, *token.end))
    lines = source.splitlines()
    for line, col, end_line, end_col in sorted(cuts, reverse=True):
        lines[line - 1:end_line] = [lines[line - 1][:col] + lines[end_line - 1][end_col:]]
    return "\n".join(text.rstrip() for text in lines if text.strip())


# --------------------------------------------------------------------------- the layout
def experiment_path(out: str) -> str:
    return os.path.join(out, "experiment.json")


def run_dir(out: str, system: str, seed: int) -> str:
    return os.path.join(out, "runs", f"{system}-seed{seed}")


def checkpoint_path(out: str, system: str, seed: int) -> str:
    return os.path.join(run_dir(out, system, seed), CHECKPOINT)


def legacy_checkpoint_path(out: str, system: str, seed: int) -> str:
    return os.path.join(run_dir(out, system, seed), LEGACY_CHECKPOINT)


def log_path(out: str, system: str, seed: int) -> str:
    return os.path.join(run_dir(out, system, seed), "log.csv.gz")


def final_path(out: str, system: str, seed: int) -> str:
    return os.path.join(run_dir(out, system, seed), "final.json")


def progress_path(out: str, system: str, seed: int) -> str:
    return os.path.join(run_dir(out, system, seed), "progress.txt")


def make_run_dir(out: str, system: str, seed: int) -> None:
    try:
        os.makedirs(run_dir(out, system, seed), exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"cannot create {run_dir(out, system, seed)}: "
                           f"{exc.strerror or exc}") from None


def run_finished(out: str, system: str, seed: int) -> bool:
    return os.path.exists(final_path(out, system, seed))


# --------------------------------------------------------------------------- writing
def save_atomically(path: str, write) -> None:
    """Write to ``path`` via a temporary file and a rename, so a kill never leaves half.

    A failing write (a full disk, a permission) removes the temporary file and raises
    ResultsError naming ``path``.
    """
    tmp = f"{path}{TEMPORARY}{os.getpid()}"
    try:
        with contextlib.suppress(FileNotFoundError):   # a dead writer's of this pid, or a link:
            os.unlink(tmp)                             # the file is made anew, never followed
        with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666),
                       "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise ResultsError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:                      # a failed or interrupted write (Ctrl-C) leaves nothing
        if os.path.lexists(tmp):
            os.remove(tmp)


def remove_temporary_files(folder: str) -> None:
    """Remove the temporary files that a killed writer of this tool left in ``folder``: only
    regular files named ``<name>.cgrail-tmp<pid>`` (:data:`TEMPORARY`) whose process has
    ended, and never in a folder that is a symlink (it leads outside the results). Only a
    holder of the folder's lock calls it."""
    if os.path.islink(folder) or not os.path.isdir(folder):
        return
    for entry in os.scandir(folder):
        found = re.fullmatch(rf".+{re.escape(TEMPORARY)}(\d+)", entry.name)
        pid = int(found[1]) if found else None
        if found and entry.is_file(follow_symlinks=False) and (    # this process is not
                pid == os.getpid() or not process_alive(pid)):      # writing one now
            os.remove(entry.path)


def process_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (another user's counts)."""
    try:
        os.kill(pid, 0)                     # signal 0: does the process exist?
    except (ProcessLookupError, OverflowError):      # none, or a number no pid can be
        return False
    except PermissionError:
        return True
    return True


def write_json(path: str, data) -> None:
    save_atomically(path, lambda f: f.write(json.dumps(data, indent=1).encode()))


def read_json(path: str):
    """The JSON file ``path``; one nested deeper than Python's reader goes (100,000 ``[``) is
    a ValueError naming it, as junk is, never a RecursionError."""
    with open(path, encoding="utf-8") as f:
        try:
            return json.load(f)
        except RecursionError:
            raise ValueError("nested deeper than any JSON file of run_paper.py (Python's "
                             "reader stops at about 1,000 levels)") from None


def log_text(log: list) -> bytes:
    """The per-trial log as CSV bytes: what log.csv.gz holds and log_sha256 hashes."""
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow(LOG_COLUMNS)
    writer.writerows(log)
    return text.getvalue().encode("utf-8")


def write_log(path: str, log: list) -> str:
    """Write the log gzipped; returns the sha256 of its CSV text (final.json keeps it, so that
    a regenerated log can be checked against the committed results)."""
    data = log_text(log)

    def write(f):
        # No name and no time in the gzip header, so that the same log is the same bytes;
        # level 6, not gzip's 9: a 50,000-trial log in 0.11 s instead of 0.36, 7% larger.
        with gzip.GzipFile(filename="", fileobj=f, mode="wb", mtime=0, compresslevel=6) as gz:
            gz.write(data)
    save_atomically(path, write)
    return hashlib.sha256(data).hexdigest()


def log_digest(path: str) -> str | None:
    """The sha256 of a log file's CSV text (None if there is no readable log)."""
    try:
        with gzip.open(path, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except (OSError, EOFError):
        return None


def read_log(path: str) -> list[dict]:
    with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def write_progress(out: str, system: str, seed: int, trials: int,
                   evaluated: tuple[int, int] | None = None) -> None:
    """A run's trials done, for the progress bar (it may lag the run, never lead it); in
    its final evaluation also the held-out attempts done and due (``evaluated``), so that
    a long evaluation shows its own progress and a stop there says where it was."""
    text = b"%d" % trials + (b" %d %d" % evaluated if evaluated else b"")
    save_atomically(progress_path(out, system, seed), lambda f: f.write(text))


def timing_path(out: str, system: str | None = None, seed: int | None = None) -> str:
    """A run's timing.json (the folder's own without a run)."""
    folder = out if system is None else run_dir(out, system, seed)
    return os.path.join(folder, "timing.json")


class Stopwatch:
    """Seconds spent in named phases (``with watch("checkpoints"): ...``), and when the
    watch was started and last read (time.time()): what timing.json holds."""

    def __init__(self):
        self.started = time.time()
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, phase: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - start

    def record(self, **counts) -> dict:
        return {"started": self.started, "ended": time.time(), "pid": os.getpid(),
                "seconds": self.seconds, **counts}


def read_progress(out: str, system: str, seed: int) -> int:
    """A run's trials done by its progress file (0 without one)."""
    return read_progress_and_evaluation(out, system, seed)[0]


def read_progress_and_evaluation(out: str, system: str, seed: int) -> tuple[int, tuple | None]:
    """(trials done, (final-evaluation attempts done, due) or None) by the run's progress
    file; (0, None) without a readable one."""
    try:
        with open(progress_path(out, system, seed)) as f:
            numbers = [int(word) for word in f.read().split()]
    except (OSError, ValueError):
        return 0, None
    return (numbers[0] if numbers else 0), (tuple(numbers[1:3]) if len(numbers) == 3 else None)


# --------------------------------------------------------------------------- checkpoints
def fresh_state(exp: Experiment, system: str, seed: int) -> dict:
    """A run's state before its first trial: the agent (with the run's Generator), its log
    and its held-out evaluations so far, and the trial each invocation started it from."""
    agent = Agent(exp.config(system), np.random.default_rng(seed), Scene(exp.scene_config()),
                  ENGINES[exp.engine])
    return {"format_version": FORMAT_VERSION, "system": system, "seed": seed,
            "agent": agent, "log": [], "evaluation": [], "started_at": []}


# What a checkpoint's state holds beside its header (fresh_state), with each value's kind.
STATE_FIELDS = {"agent": Agent, "log": list, "evaluation": list, "started_at": list}


def save_checkpoint(out: str, state: dict, log_text: checkpoint.LogText | None = None) -> None:
    """Write a run's checkpoint (``log_text``: the run's, which encodes only new rows)."""
    data = checkpoint.dumps(state, log_text)
    save_atomically(checkpoint_path(out, state["system"], state["seed"]), lambda f: f.write(data))


def checkpoint_advice(out: str, system: str, seed: int) -> str:
    """What to do about a bad checkpoint: only the checkpoint goes, never a result."""
    if os.path.exists(final_path(out, system, seed)):
        return (f"delete that file and rebuild it from the run's seed with python run_paper.py "
                f"--regenerate {out} --systems {system} (the run's final.json stays)")
    return "delete that file and run the same command again: that run restarts from its seed"


def refuse_legacy_checkpoint(out: str, system: str, seed: int) -> None:
    """A CheckpointError if the run holds an earlier version's checkpoint.pkl: a pickle,
    which can run any code as it is read, so it is never read; --regenerate replaces it."""
    path = legacy_checkpoint_path(out, system, seed)
    if os.path.lexists(path):
        raise CheckpointError(f"checkpoint {path} is an earlier version's pickle, never read "
                              "(reading one can run any code); " + (
                                  f"rebuild the run with python run_paper.py --regenerate {out}, "
                                  "which replaces it" if run_finished(out, system, seed) else
                                  "delete that file and run the same command again: that run "
                                  "restarts from its seed"))


def load_checkpoint(out: str, system: str, seed: int) -> dict:
    """Read a run's checkpoint (data only: harness/checkpoint.py); a clear CheckpointError
    naming the file otherwise, and for an earlier version's pickle, which is never read."""
    refuse_legacy_checkpoint(out, system, seed)
    path = checkpoint_path(out, system, seed)
    try:
        with open(path, "rb") as f:
            state = checkpoint.load(f, ENGINES)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable ({type(exc).__name__}: "
                              f"{exc}); "
                              + checkpoint_advice(out, system, seed)) from None
    if (not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION
            or state.get("system") != system or state.get("seed") != seed):
        raise CheckpointError(f"checkpoint {path} belongs to another experiment or version "
                              "(system, seed or format differ); " + checkpoint_advice(out, system, seed))
    wrong = [key for key, kind in STATE_FIELDS.items() if not isinstance(state.get(key), kind)]
    if wrong:
        raise CheckpointError(f"checkpoint {path} is not a run's state (its "
                              f"{', '.join(wrong)} missing or of the wrong kind); "
                              + checkpoint_advice(out, system, seed))
    return state


def load_agent(out: str, system: str, seed: int) -> Agent:
    """The agent of a saved run's checkpoint (its final one once the run has finished)."""
    refuse_legacy_checkpoint(out, system, seed)
    if not os.path.exists(checkpoint_path(out, system, seed)):
        held = saved_runs(out)
        raise CheckpointError(
            f"no saved run {checkpoint_path(out, system, seed)}; "
            + (f"{out} holds " + "; ".join(f"{name} (seeds {', '.join(map(str, seeds))})"
                                            for name, seeds in held.items())
               if held else f"run run_paper.py with --out {out} first"))
    return load_checkpoint(out, system, seed)["agent"]


def saved_runs(out: str) -> dict[str, list[int]]:
    """The systems with a checkpoint in ``out``, each with its seeds."""
    runs = os.path.join(out, "runs")
    held: dict[str, list[int]] = {}
    for name in sorted(os.listdir(runs)) if os.path.isdir(runs) else []:
        system, _, seed = name.rpartition("-seed")
        if seed.isdigit() and os.path.exists(os.path.join(runs, name, CHECKPOINT)):
            held.setdefault(system, []).append(int(seed))
    return {system: sorted(seeds) for system, seeds in held.items()}


# --------------------------------------------------------------------------- verifying a run
def first_difference(a, b, path: str = ""):
    """The first place where two JSON values differ, as (path, a's value, b's value), the
    path in dots and brackets (``final_evaluation.trials_per_goal``, ``goals[1].ucf``); None
    if they are equal. A key one side lacks is compared as ``<absent>``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            found = first_difference(a.get(key, ABSENT), b.get(key, ABSENT),
                                     f"{path}.{key}" if path else str(key))
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{path}[{i}]")
            if found:
                return found
        return None if len(a) == len(b) else (f"{path} (its length)", len(a), len(b))
    if a == b and type(a) is type(b):     # true is not 1, nor 1.0 (a count) 1, in JSON
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    return path, a, b


ABSENT = "<absent>"


def difference_text(found: tuple, a_name: str, b_name: str) -> str:
    """``final_evaluation.trials_per_goal: 1000 (rerun) vs 999 (committed)``."""
    path, a, b = found
    return f"{path}: {short(a)} ({a_name}) vs {short(b)} ({b_name})"


def short(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 80 else text[:77] + "..."


def verify_finished_run(out: str, exp: Experiment, system: str, seed: int) -> None:
    """Check a finished run's log, and its checkpoint if it has one, against its final.json
    before they are used (:func:`verify_log`, :func:`verify_checkpoint`)."""
    final = read_json_or_refuse(final_path(out, system, seed))
    verify_log(out, system, seed, final)
    refuse_legacy_checkpoint(out, system, seed)
    if os.path.exists(checkpoint_path(out, system, seed)):
        verify_checkpoint(out, exp, system, seed, final)


def check_logs_present(out: str, exp: Experiment) -> list[tuple[str, int]]:
    """The finished runs of ``out``; a ResultsError naming those without a log together
    (a committed folder's: it holds final.json, not the logs), with the command that
    rebuilds them. run_paper.py's resume and ``python -m harness.plots results`` check it."""
    finished = [run for run in exp.runs() if run_finished(out, *run)]
    no_log = [run for run in finished if log_digest(log_path(out, *run)) is None]
    if no_log:
        raise ResultsError(
            f"{len(no_log)} of the {len(finished)} finished runs in {out} have a final.json "
            f"but no log.csv.gz ({', '.join(f'{s} seed {k}' for s, k in no_log[:6])}"
            f"{', ...' if len(no_log) > 6 else ''}): a committed results folder holds "
            f"final.json, not the logs; rebuild them with python run_paper.py --regenerate {out}")
    return finished


def run_name(out: str, system: str, seed: int) -> str:
    return f"{system} seed {seed} ({run_dir(out, system, seed)})"


def verify_log(out: str, system: str, seed: int, final: dict) -> None:
    """The log's sha256 is final.json's log_sha256; ResultsError naming the run otherwise."""
    digest = log_digest(log_path(out, system, seed))
    if digest is None:
        raise ResultsError(f"{run_name(out, system, seed)}: final.json is present but "
                           "log.csv.gz is missing or unreadable (results folders commit "
                           "final.json, not the logs); rebuild it with python run_paper.py "
                           f"--regenerate {out}")
    if digest != final.get("log_sha256"):
        raise ResultsError(f"{run_name(out, system, seed)}: log.csv.gz does not match "
                           "final.json: " + difference_text(
                               ("log_sha256", digest, final.get("log_sha256")), "log.csv.gz",
                               "final.json") + "; delete the log and the checkpoint and rebuild "
                           f"them with python run_paper.py --regenerate {out}")


def verify_checkpoint(out: str, exp: Experiment, system: str, seed: int, final: dict) -> dict:
    """A finished run's checkpoint is the final state its final.json describes: the agent at
    the experiment's last trial, its log's sha256 and its goals' summaries those of
    final.json. Returns the state; ResultsError naming the run and the first differing field
    otherwise (CheckpointError for a checkpoint that is no run's state)."""
    state = load_checkpoint(out, system, seed)
    agent = state["agent"]
    if agent.trial != exp.trials:             # the number is experiment.json's, not final.json's
        raise ResultsError(f"{run_name(out, system, seed)}: {CHECKPOINT}'s agent is at trial "
                           f"{agent.trial:,}, where experiment.json's runs end at trial "
                           f"{exp.trials:,}: experiment.json was edited since the run (restore "
                           "it), or the checkpoint is another run's (delete it and rebuild it "
                           f"with python run_paper.py --regenerate {out})")
    held = {"log_sha256": hashlib.sha256(log_text(state["log"])).hexdigest(),
            "goals": goal_summaries(agent)}
    wanted = {"log_sha256": final.get("log_sha256"), "goals": final.get("goals")}
    found = first_difference(held, wanted)
    if found:
        raise ResultsError(f"{run_name(out, system, seed)}: {CHECKPOINT} is not the final "
                           "state final.json describes: " + difference_text(
                               found, "checkpoint", "final.json") + "; delete the checkpoint "
                           f"and rebuild it with python run_paper.py --regenerate {out}")
    return state


def verify_final_evaluation(out: str, system: str, seed: int, final: dict, agent: Agent) -> dict:
    """A finished run's final_evaluation as final.json holds it, verified against the final
    ``agent``'s, recomputed from its own stream (:func:`final_evaluation`), before its
    numbers are shown; ResultsError naming the run and the first differing field otherwise."""
    again = json.loads(json.dumps(final_evaluation(agent, Experiment.load(out), seed)))
    found = first_difference(again, final.get("final_evaluation", ABSENT), "final_evaluation")
    if found:
        raise ResultsError(f"{run_name(out, system, seed)}: final.json's final_evaluation is "
                           "not the final agent's: " + difference_text(
                               found, "recomputed", "final.json") + "; restore the run's "
                           "final.json (it was edited), or rerun it")
    return again


def read_json_or_refuse(path: str):
    """A JSON file of a results folder, or a ResultsError naming it."""
    try:
        return read_json(path)
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path} is unreadable ({exc})") from None


# --------------------------------------------------------------------------- held-out trials
@dataclasses.dataclass
class HeldOutTrial:
    """One held-out attempt: the goal tried, the contextual features phi, what happened."""
    goal: Goal
    phi: np.ndarray
    attempt: Attempt
    gm: int


def held_out_trials(agent: Agent, rng: np.random.Generator, trials_per_goal: int
                    ) -> Iterator[HeldOutTrial]:
    """Each known goal ``trials_per_goal`` times in contexts drawn at the scene's presence
    probability, learning off, the agent's state untouched (the draws come from ``rng``).

    The expert acting is the one the expert selector values most in the goal's current
    context (an untrained expert where that context was never met), with its usual noise.
    """
    for goal in agent.known_goals:
        for _ in range(trials_per_goal):
            phi = agent.scene.sample_context(rng)
            attempt = agent.act(agent.best_expert(goal, phi, rng), phi, learn=False, rng=rng)
            event = agent.camera_event(attempt)
            yield HeldOutTrial(goal, phi, attempt, GM(event, goal.goal_map))


def held_out_evaluation(agent: Agent, rng: np.random.Generator, trials_per_goal: int,
                        by_context: bool = False, progress=None) -> list:
    """The success rate per goal (goal index order) of :func:`held_out_trials`; with
    ``by_context``, per goal a dict {"success": rate, "by_own_boxes": {"010": [attempts,
    successes], ...}}, keyed by the presence bits of the goal's own boxes (left, middle,
    right). ``progress(done, due)``, if given, is called after each attempt (run_paper.py
    reports every :data:`EVALUATION_PROGRESS_EVERY`, and stops there)."""
    tallies = [{"wins": 0, "counts": {}} for _ in agent.known_goals]
    due = trials_per_goal * len(agent.known_goals)
    for done, trial in enumerate(held_out_trials(agent, rng, trials_per_goal), 1):
        if progress:
            progress(done, due)
        tally = tallies[trial.goal.index]
        tally["wins"] += trial.gm
        t = trial.goal.target
        own = "".join(map(str, trial.phi[3 * t:3 * t + 3].tolist()))
        counts = tally["counts"].setdefault(own, [0, 0])
        counts[0] += 1
        counts[1] += trial.gm
    rates = [t["wins"] / trials_per_goal for t in tallies]
    if not by_context:
        return rates
    return [{"success": rate, "by_own_boxes": dict(sorted(t["counts"].items()))}
            for rate, t in zip(rates, tallies)]


def periodic_evaluation(agent: Agent, exp: Experiment, seed: int) -> dict:
    """The held-out evaluation every ``exp.eval_every`` trials, from its own stream."""
    rng = np.random.default_rng([seed, agent.trial, 1])
    return {"trial": agent.trial, "targets": [g.target for g in agent.known_goals],
            "success": held_out_evaluation(agent, rng, exp.eval_trials)}


def final_evaluation(agent: Agent, exp: Experiment, seed: int, progress=None) -> dict:
    """The final agent's held-out evaluation, by own-box combination, from its own stream
    (``progress``: as :func:`held_out_evaluation`'s)."""
    rng = np.random.default_rng([seed, agent.trial, 2])
    return {"trials_per_goal": exp.final_eval_trials,
            "targets": [g.target for g in agent.known_goals],
            "goals": held_out_evaluation(agent, rng, exp.final_eval_trials, by_context=True,
                                         progress=progress)
            if exp.final_eval_trials else []}


def goal_summaries(agent: Agent) -> list[dict]:
    """Per goal at the end of a run: its sphere, ucf, contexts and experts.

    ``contexts`` counts every context ever created (Phi_g); ``live_contexts`` those seen
    through the final ucf_g (the ones still met: 2^|ucf_g| at most).
    """
    out = []
    for g in agent.known_goals:
        final_keys = set(g.ucf)
        out.append({"target": g.target, "ucf": list(g.ucf), "contexts": len(g.contexts),
                    "live_contexts": sum({k for k, _ in ctx} == final_keys for ctx in g.contexts),
                    "experts": sum(e is not None for r in g.contexts.values() for e in r.experts)})
    return out


# The arrays of an expert that learning changes (expert.Expert).
WEIGHTS = ("actor_w", "actor_b", "critic_w", "critic_b")


def non_finite_weights(agent: Agent) -> list[str]:
    """Where the agent's experts (every goal's and context's, and the explorers) hold a
    weight that is not finite, as "goal 0 context 1:1 arm 0 critic_w"; [] if none."""
    experts = [(f"explorer arm {arm}", e) for arm, e in enumerate(agent.explorers)]
    for goal in agent.known_goals:
        for context, record in goal.contexts.items():
            name = ",".join(f"{k}:{b}" for k, b in context) or "-"
            experts += [(f"goal {goal.index} context {name} arm {arm}", e)
                        for arm, e in enumerate(record.experts) if e is not None]
    return [f"{where} {field}" for where, e in experts for field in WEIGHTS
            if np.count_nonzero(np.isfinite(getattr(e, field))) != getattr(e, field).size]


def changed_settings(exp: Experiment, system: str) -> list[str]:
    """The settings of ``system``'s runs that differ from the paper's (its preset and the
    scene's), as --set writes them, each with the paper's value."""
    pairs = [("", exp.config(system), Config.preset(system)),
             ("scene.", exp.scene_config(), SceneConfig.preset(exp.scene))]
    return [f"{prefix}{f.name}={getattr(mine, f.name)} (the paper's {getattr(paper, f.name)})"
            for prefix, mine, paper in pairs for f in dataclasses.fields(mine)
            if getattr(mine, f.name) != getattr(paper, f.name)]


def check_learning(agent: Agent, exp: Experiment, system: str, seed: int) -> None:
    """Raise :class:`Diverged` if the agent's weights are not all finite: a setting far
    from the paper's (a learning rate of 1e6) makes the TD updates grow without bound, and
    the first error that follows (a NaN refused somewhere) would not say why."""
    bad = non_finite_weights(agent)
    if not bad:
        return
    changed = changed_settings(exp, system)
    raise Diverged(
        f"{system} seed {seed}: the learning diverged by trial {agent.trial:,} (weights not "
        f"finite: {bad[0]}{f' and {len(bad) - 1} more' if len(bad) > 1 else ''}) "
        + (f"under --set {', '.join(changed)}; choose values nearer the paper's"
           if changed else "with the paper's settings: a bug of the project, please report it"))


def write_final(out: str, state: dict, exp: Experiment, evaluation: dict | None = None) -> None:
    """A finished run's log and final.json (held-out evaluations, the goals' summaries);
    ``evaluation``: the final evaluation if already computed."""
    system, seed, agent = state["system"], state["seed"], state["agent"]
    digest = write_log(log_path(out, system, seed), state["log"])
    write_json(final_path(out, system, seed),
               {"evaluation": state["evaluation"], "goals": goal_summaries(agent),
                "final_evaluation": evaluation or final_evaluation(agent, exp, seed),
                "started_at": state["started_at"], "log_sha256": digest})


# --------------------------------------------------------------------------- reading a run
def obstacle_of(outcome: str) -> int:
    """The obstacle index of a log's outcome label "obstacle:<k>" (-1 for any other)."""
    kind, _, index = outcome.partition(":")
    return int(index) if kind == "obstacle" else -1


def load_run(out: str, system: str, seed: int) -> dict:
    """A finished run's log as columns (numpy arrays) and its final.json."""
    rows = read_log(log_path(out, system, seed))
    col = lambda name, t=int: np.array([t(r[name]) for r in rows])  # noqa: E731
    flag = lambda v: v == "True"  # noqa: E731
    return {
        "trial": col("trial"), "target": col("goal_target"), "gm": col("gm"),
        "steps": col("steps"), "delta_c": col("delta_c", float),
        "context": [r["context"] for r in rows], "phi_g": [r["phi_g"] for r in rows],
        "transfer_done": col("transfer_done", flag),
        "transfer_attempted": col("transfer_attempted", flag),
        "feature_added": col("feature_added"), "outcome": [r["outcome"] for r in rows],
        "obstacle": np.array([obstacle_of(r["outcome"]) for r in rows]),
        "prior": col("prior", float), "hit_px": col("hit_px", float),
        "motivation": col("motivation", float), "transfer_from": [r["transfer_from"] for r in rows],
        "final": read_json(final_path(out, system, seed)),
    }


# --------------------------------------------------------------------------- the folder
def prepare(out: str, exp: Experiment) -> None:
    """Create the folder, or check that it holds this same experiment (then resume).

    ResultsError (naming the path) when ``out`` is not a folder, cannot be written, holds
    another experiment or other files; nothing is created then.
    """
    path = experiment_path(out)
    if os.path.exists(out) and not os.path.isdir(out):
        raise ResultsError(f"--out {out} exists and is not a folder")
    link = broken_link(out)
    if link:
        raise ResultsError(f"cannot create {out}: {link}")
    wanted = exp.fingerprint()
    refuse_links(out)
    if os.path.exists(path):
        try:
            held = read_json(path)
        except (OSError, ValueError) as exc:
            raise ResultsError(f"{path} is unreadable ({exc}); refusing to touch {out}") from None
        if held != wanted:
            changed = sorted(k for k in set(held) | set(wanted) if held.get(k) != wanted.get(k))
            raise ResultsError(f"{out} holds a different experiment (differs in: "
                               f"{', '.join(changed)}); choose another --out"
                               + ("" if "code" not in changed else code_differs_advice(out, held)))
        _check_writable(out)
        return
    if os.path.isdir(out) and os.listdir(out):
        raise ResultsError(f"{out} is not empty and holds no experiment.json; choose another --out")
    parent = _existing_parent(out)
    if not os.path.isdir(parent):
        raise ResultsError(f"cannot create {out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ResultsError(f"cannot create {out}: {parent} is not writable")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"cannot create {out}: {exc.strerror or exc}") from None
    write_json(path, wanted)


def refuse_links(out: str) -> None:
    """ResultsError if the folder's ``runs`` or a run's folder in it is a symlink: what is
    written and deleted there would be elsewhere, outside the folder (its target is named)."""
    runs = os.path.join(out, "runs")
    inside = [runs]
    if os.path.isdir(runs) and not os.path.islink(runs):
        inside += sorted(entry.path for entry in os.scandir(runs))
    for path in inside:
        if os.path.islink(path):
            raise ResultsError(
                f"{path} is a symlink to {os.path.realpath(path)}: a run's files are written and "
                "deleted inside its results folder, never through a link to elsewhere; put a "
                "copy of the folder it leads to in its place, or choose another folder")


def code_differs_advice(out: str, held: dict) -> str:
    """What to do with a folder computed by other code: --regenerate rebuilds finished runs
    (each checked against its final.json); an unfinished run only the code that started it
    can finish (--regenerate refuses it)."""
    try:
        exp = Experiment.load(out)
        unfinished = [f"{s} seed {k}" for s, k in exp.runs() if not run_finished(out, s, k)]
    except (OSError, ValueError, KeyError, TypeError):
        unfinished = []
    if unfinished:
        return (f" (its unfinished runs, {', '.join(unfinished[:4])}"
                f"{', ...' if len(unfinished) > 4 else ''}, can be finished only by the code "
                f"that started them, hash {held.get('code')}: --regenerate reruns finished runs only)")
    return (f" (to rebuild its logs and checkpoints, each checked against its final.json: "
            f"run_paper.py --regenerate {out})")


def broken_link(path: str) -> str | None:
    """What is wrong if ``path`` or a folder above it is a symlink that leads nowhere (a
    dangling one, or a loop), in words; None otherwise. makedirs said only "File exists"."""
    import errno
    here = os.path.abspath(path)
    while here != os.path.dirname(here):
        if os.path.islink(here) and not os.path.exists(here):
            try:
                os.stat(here)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    return f"{here} is a symlink loop (its links lead back to one another)"
            return f"{here} is a symlink to {os.readlink(here)}, which does not exist"
        here = os.path.dirname(here)
    return None


def _existing_parent(path: str) -> str:
    path = os.path.abspath(path)
    while not os.path.exists(path):
        path = os.path.dirname(path)
    return path


def _check_writable(out: str) -> None:
    for folder in (out, os.path.join(out, "runs")):
        if os.path.isdir(folder) and not os.access(folder, os.W_OK | os.X_OK):
            raise ResultsError(f"{folder} is not writable")


class FileLock:
    """An exclusive lock (flock) on the file ``path``, held from ``with`` to its end, or to
    its holder's death: the kernel releases it then. Taken at once, or retried for ``wait``
    seconds; ResultsError(``busy``) if another process holds it still."""

    def __init__(self, path: str, busy: str, wait: float = 0.0):
        self.path, self.busy, self.wait = path, busy, wait
        self._file = None

    def __enter__(self):
        import fcntl
        try:                      # never a link's target: the lock is the folder's own file
            self._file = os.fdopen(os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW,
                                           0o666), "a+")
        except OSError as exc:
            raise ResultsError(f"cannot create the lock {self.path}: {exc.strerror or exc}") from None
        deadline = time.monotonic() + self.wait
        while True:
            try:
                fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return self
            except OSError:
                if time.monotonic() >= deadline:
                    self._file.close()
                    raise ResultsError(self.busy) from None
                time.sleep(0.05)

    def __exit__(self, *exc):
        self._file.close()        # releases the lock


class FolderLock(FileLock):
    """The results folder's lock (``<out>/.lock``), held by the main process of
    run_paper.py, so that two invocations never compute into the same folder at once."""

    def __init__(self, out: str):
        path = os.path.join(out, ".lock")
        super().__init__(path, f"{out} is in use by another run_paper.py (it holds the lock "
                               f"{path}); wait for it or choose another --out")


class RunLock(FileLock):
    """A run's lock (``runs/<system>-seed<k>/.lock``), held by the task computing the run,
    so that a run's files have one writer at a time: a task that finds it held (by a worker
    of a run_paper.py that was killed, and is itself being ended) waits ``wait`` seconds."""

    def __init__(self, out: str, system: str, seed: int, wait: float = RUN_LOCK_WAIT):
        folder = run_dir(out, system, seed)
        path = os.path.join(folder, ".lock")
        super().__init__(path, f"{folder} is still being written by another process (it "
                               f"holds the lock {path} after {wait:g} s): a worker of an "
                               "earlier run_paper.py? Wait for it to end", wait)
