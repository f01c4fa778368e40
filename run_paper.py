"""The paper's experiment: 4 systems x 10 seeds x 50,000 trials, in parallel and resumable.

    python run_paper.py                      # the full protocol into results/run-paper
    python run_paper.py --quick              # 2 seeds x 3,000 trials into results/run-quick
    python run_paper.py --systems c_grail,bandit --seeds 3 --trials 20000 --out results/x

Each run (system, seed) is one task that keeps its state in memory; every
``--checkpoint-every`` trials its whole state (agent with its Generator, the log so far, the
held-out evaluations) is written atomically (write, then rename). Running the same command again resumes every
unfinished run and ends with results identical to an uninterrupted run. The outputs of one
invocation live in one folder: ``experiment.json`` (what was asked), ``runs/<system>-seed<k>/``
(``log.csv.gz``, ``evaluation.json``), ``summary.json``, ``comparison.md`` and the figures.

This file is harness only (CLI, scheduling, checkpoints, logs); the algorithm is in
``cgrail.py``, the numbers and figures in ``analysis.py`` and ``plots.py``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import gzip
import io
import json
import math
import operator
import os
import pickle
import sys
import time

import numpy as np

from cgrail import SYSTEMS, Agent, Config, TrialRecord
from scene import N_OBSTACLES, SCENES, Scene, SceneConfig

FORMAT_VERSION = 2
PROGRESS_EVERY = 100        # trials between updates of a run's progress file
# Scheduling order: mean steps per trial over whole reference runs 393, 326, 299 and 53.
LONGEST_FIRST = ("smart_c_bandit", "c_transfer", "c_grail", "bandit")
LOG_FIELDS = [f.name for f in dataclasses.fields(TrialRecord)]
log_row = operator.attrgetter(*LOG_FIELDS)   # a record's values as a tuple (= astuple, 15x faster)


class UsageError(Exception):
    """Bad command-line input or an output folder that cannot be used: exit code 2."""


class CheckpointError(Exception):
    """A checkpoint that cannot be read or belongs to another experiment."""


# --------------------------------------------------------------------------- experiment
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
    scene: str = "default"           # a name of scene.SCENES
    # ("field", value) for every system's Config, ("system.field", value) for one system's,
    # ("scene.field", value) for the SceneConfig: the --set options.
    overrides: tuple = ()

    def config(self, system: str) -> Config:
        fields = {k: v for k, v in self.overrides if "." not in k}
        fields.update({k.split(".", 1)[1]: v for k, v in self.overrides
                       if k.startswith(f"{system}.")})
        return Config.preset(system, **fields)

    def scene_config(self) -> SceneConfig:
        return SceneConfig.preset(self.scene, **{k[len("scene."):]: v for k, v in self.overrides
                                                 if k.startswith("scene.")})

    def fingerprint(self) -> dict:
        """Everything that determines the results (the resume check compares it)."""
        return {
            "format_version": FORMAT_VERSION,
            "systems": list(self.systems), "seeds": list(self.seeds), "trials": self.trials,
            "checkpoint_every": self.checkpoint_every, "eval_every": self.eval_every,
            "eval_trials": self.eval_trials, "final_eval_trials": self.final_eval_trials,
            "scene_name": self.scene, "overrides": [list(o) for o in self.overrides],
            "configs": {s: dataclasses.asdict(self.config(s)) for s in self.systems},
            "scene": dataclasses.asdict(self.scene_config()),
            "code": code_hash(),
        }


def code_hash(here: str | None = None) -> str:
    """Hash of the simulation and algorithm sources: results of other code never mix.

    Docstrings, comments and blank lines are left out (:func:`code_text`), so that editing
    them does not make the committed results look like another experiment's.
    """
    import hashlib
    here = here or os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in ("cgrail.py", "expert.py", "kinematics.py", "scene.py"):
        with open(os.path.join(here, name), encoding="utf-8") as f:
            h.update(code_text(f.read()).encode())
    return h.hexdigest()[:16]


def code_text(source: str) -> str:
    """``source`` without its docstrings, comments, trailing spaces and blank lines.

    Cut by position from the text (docstrings found with ``ast``, comments with ``tokenize``),
    so the result does not depend on the Python version's syntax-tree layout.
    """
    import ast
    import tokenize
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


def run_dir(out: str, system: str, seed: int) -> str:
    return os.path.join(out, "runs", f"{system}-seed{seed}")


# --------------------------------------------------------------------------- held-out test
def held_out_evaluation(agent: Agent, rng: np.random.Generator, trials_per_goal: int,
                        by_context: bool = False) -> list:
    """Each known goal in random contexts, learning off, the agent's state untouched.

    The expert acting is the one the expert selector values most in the goal's current
    context (an untrained expert where that context was never met), with its usual noise.
    Returns the success rate per goal, in goal index order; ``by_context``: per goal a dict
    {"success": rate, "by_own_boxes": {"010": [attempts, successes], ...}}, keyed by the
    presence bits of the goal's own three boxes (left, middle, right).
    """
    results = []
    for goal in agent.known_goals:
        wins, counts = 0, {}
        for _ in range(trials_per_goal):
            phi = agent.scene.sample_context(rng)
            attempt = agent.act(agent.best_expert(goal, phi, rng), phi, learn=False, rng=rng)
            gm = agent.observe_outcome(attempt, phi, goal.index, discover=False)[1]
            wins += gm
            own = "".join(map(str, phi[3 * goal.target:3 * goal.target + 3].tolist()))
            tally = counts.setdefault(own, [0, 0])
            tally[0] += 1
            tally[1] += gm
        rate = wins / trials_per_goal
        results.append({"success": rate, "by_own_boxes": dict(sorted(counts.items()))}
                       if by_context else rate)
    return results


# --------------------------------------------------------------------------- one run
def _fresh_state(exp: Experiment, system: str, seed: int) -> dict:
    agent = Agent(exp.config(system), np.random.default_rng(seed), Scene(exp.scene_config()))
    return {"format_version": FORMAT_VERSION, "system": system, "seed": seed,
            "agent": agent, "log": [], "evaluation": []}


def load_checkpoint(path: str, system: str, seed: int) -> dict:
    """Read a run's checkpoint; a clear CheckpointError naming the file otherwise."""
    try:
        with open(path, "rb") as f:
            state = pickle.load(f)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise CheckpointError(f"checkpoint {path} is corrupt or unreadable ({exc!r}); "
                              "delete it to restart that run") from None
    if (not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION
            or state.get("system") != system or state.get("seed") != seed):
        raise CheckpointError(f"checkpoint {path} belongs to another experiment or version "
                              "(system, seed or format differ); delete it to restart that run")
    return state


def save_atomically(path: str, write) -> None:
    """Write to ``path`` via a temporary file and a rename, so a kill never leaves half."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_log(path: str, log: list) -> None:
    def write(f):
        with gzip.GzipFile(fileobj=f, mode="wb", mtime=0) as gz:
            text = io.TextIOWrapper(gz, encoding="utf-8", newline="")
            writer = csv.writer(text)
            writer.writerow(LOG_FIELDS)
            writer.writerows(log)
            text.flush()
            text.detach()
    save_atomically(path, write)


def read_log(path: str) -> list[dict]:
    with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def advance_run(out: str, system: str, seed: int, exp: Experiment) -> tuple:
    """Run (system, seed) from its checkpoint to the end, saving a checkpoint every
    ``exp.checkpoint_every`` trials and the trials done every ``PROGRESS_EVERY``.

    The state stays in memory between checkpoints: a checkpoint is only written, never read
    back, except when a run starts (resume). Returns (system, seed, trials done). A finished
    run writes its log and ``final.json`` and keeps its checkpoint (the final agent, for
    replay).
    """
    folder = run_dir(out, system, seed)
    os.makedirs(folder, exist_ok=True)
    ckpt = os.path.join(folder, "checkpoint.pkl")
    state = load_checkpoint(ckpt, system, seed) if os.path.exists(ckpt) else _fresh_state(exp, system, seed)
    agent, log = state["agent"], state["log"]
    while agent.trial < exp.trials:
        record = agent.run_trial()
        log.append(log_row(record))
        if exp.eval_every and agent.trial % exp.eval_every == 0:
            rng = np.random.default_rng([seed, agent.trial, 1])   # its own stream
            state["evaluation"].append(
                {"trial": agent.trial,
                 "targets": [g.target for g in agent.known_goals],
                 "success": held_out_evaluation(agent, rng, exp.eval_trials)})
        if agent.trial % exp.checkpoint_every == 0 or agent.trial == exp.trials:
            save_atomically(ckpt, lambda f: pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL))
        if agent.trial % PROGRESS_EVERY == 0:
            write_progress(folder, agent.trial)
    write_log(os.path.join(folder, "log.csv.gz"), log)
    final_rng = np.random.default_rng([seed, agent.trial, 2])     # its own stream
    final = {"evaluation": state["evaluation"], "goals": goal_summaries(agent),
             "final_evaluation": {
                 "trials_per_goal": exp.final_eval_trials,
                 "targets": [g.target for g in agent.known_goals],
                 "goals": held_out_evaluation(agent, final_rng, exp.final_eval_trials,
                                              by_context=True) if exp.final_eval_trials else []}}
    save_atomically(os.path.join(folder, "final.json"),
                    lambda f: f.write(json.dumps(final, indent=1).encode()))
    write_progress(folder, agent.trial)
    return system, seed, agent.trial


def write_progress(folder: str, trials: int) -> None:
    """A run's trials done, for the progress bar (may lag its checkpoint, never leads it
    by more than PROGRESS_EVERY)."""
    save_atomically(os.path.join(folder, "progress.txt"), lambda f: f.write(b"%d" % trials))


def read_progress(out: str, system: str, seed: int) -> int:
    try:
        with open(os.path.join(run_dir(out, system, seed), "progress.txt")) as f:
            return int(f.read() or 0)
    except (OSError, ValueError):
        return 0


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


def run_finished(out: str, system: str, seed: int) -> bool:
    return os.path.exists(os.path.join(run_dir(out, system, seed), "final.json"))


# --------------------------------------------------------------------------- the sweep
def _parallel(backend: str, jobs: int, scheduler: str | None):
    """joblib.Parallel on loky (local), or on a dask / ray cluster (optional extras)."""
    import contextlib
    import joblib
    if backend == "loky":
        return joblib.Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered"), \
            contextlib.nullcontext()
    if backend == "dask":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise UsageError("--backend dask needs the dask extra: pip install -e '.[dask]'") from None
        client = Client(scheduler) if scheduler else Client(LocalCluster(
            n_workers=jobs if jobs > 0 else os.cpu_count(), threads_per_worker=1,
            processes=True, dashboard_address=None))
        ctx = joblib.parallel_config(backend="dask")
        return joblib.Parallel(return_as="generator_unordered"), _closing(ctx, client)
    if backend == "ray":
        try:
            import ray
            from ray.util.joblib import register_ray
        except ImportError:
            raise UsageError("--backend ray needs the ray extra: pip install -e '.[ray]'") from None
        register_ray()
        ray.init(address=scheduler, ignore_reinit_error=True)
        return joblib.Parallel(return_as="generator_unordered"), joblib.parallel_config(backend="ray")
    raise UsageError(f"unknown backend {backend!r}")


class _closing:
    def __init__(self, ctx, client):
        self.ctx, self.client = ctx, client

    def __enter__(self):
        return self.ctx.__enter__()

    def __exit__(self, *exc):
        self.ctx.__exit__(*exc)
        self.client.close()


def run_sweep(out: str, exp: Experiment, jobs: int = -1, backend: str = "loky",
              scheduler: str | None = None, progress: bool = True) -> None:
    """Run every unfinished run, one task per run; the bar polls the runs' progress files."""
    import threading
    from joblib import delayed
    from tqdm import tqdm
    runs = [(s, k) for s in exp.systems for k in exp.seeds]
    # Longest runs first, so that no core idles through a long run at the end.
    pending = sorted((run for run in runs if not run_finished(out, *run)),
                     key=lambda run: LONGEST_FIRST.index(run[0]))
    finished = [len(runs) - len(pending)]
    outcome: dict = {}

    def sweep():
        try:
            parallel, ctx = _parallel(backend, jobs, scheduler)
            with ctx:
                for _ in parallel(delayed(advance_run)(out, s, k, exp) for s, k in pending):
                    finished[0] += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            outcome["error"] = exc

    def trials_done():
        return sum(exp.trials if run_finished(out, *run) else read_progress(out, *run)
                   for run in runs)

    bar = tqdm(total=exp.trials * len(runs), initial=trials_done(), unit="trial",
               disable=not progress, dynamic_ncols=True, smoothing=0.05)
    worker = threading.Thread(target=sweep, daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(timeout=1.0)
        bar.n = trials_done()
        bar.set_postfix_str(f"runs {finished[0]}/{len(runs)}")   # refreshes the bar
    bar.close()
    if "error" in outcome:
        raise outcome["error"]


# --------------------------------------------------------------------------- CLI
def parse_systems(text: str) -> tuple:
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in names if s not in SYSTEMS]
    if not names or unknown:
        raise UsageError(f"--systems: unknown system(s) {unknown or [text]}; "
                         f"choose from {', '.join(SYSTEMS)}")
    return names


def positive(name: str, value: int, allow_zero: bool = False) -> int:
    if value < 0 or (value == 0 and not allow_zero):
        raise UsageError(f"{name} must be {'non-negative' if allow_zero else 'positive'}, "
                         f"got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default=",".join(SYSTEMS),
                   help=f"comma-separated, from {', '.join(SYSTEMS)} (default: all four)")
    p.add_argument("--seeds", type=int, help="number of seeds per system (default 10; 2 with --quick)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed+seeds-1")
    p.add_argument("--trials", type=int, help="trials per run (default 50,000; 3,000 with --quick)")
    p.add_argument("--jobs", type=int, default=-1, help="parallel workers (default: all cores)")
    p.add_argument("--out", help="results folder (default results/run-paper; results/run-quick "
                   "with --quick); results/paper holds the committed reference run")
    p.add_argument("--quick", action="store_true", help="2 seeds x 3,000 trials, for CI and a first look")
    p.add_argument("--checkpoint-every", type=int, help="trials between checkpoints (default 5,000; 1,000 with --quick)")
    p.add_argument("--eval-every", type=int, help="trials between held-out evaluations (default 1,000; 500 with --quick; 0 = none)")
    p.add_argument("--eval-trials", type=int, default=20, help="held-out attempts per goal (default 20)")
    p.add_argument("--final-eval-trials", type=int, default=1000,
                   help="held-out attempts per goal by each run's final agent (default 1,000; 0 = none)")
    p.add_argument("--scene", default="default",
                   help=f"the scene: {', '.join(SCENES)} (default: default; docs/deviations.md)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="change a number: a Config field for every system (detector_proximity=inf), "
                   "SYSTEM.FIELD for one (c_grail.inherit_at_split=false), scene.FIELD for the "
                   "scene (scene.obstacle_prob=0.2); repeatable")
    p.add_argument("--backend", choices=["loky", "dask", "ray"], default="loky",
                   help="joblib backend: loky (local processes), dask or ray (clusters; optional extras)")
    p.add_argument("--scheduler", help="dask scheduler / ray address (default: start a local cluster)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def experiment_from_args(args) -> tuple[str, Experiment]:
    quick = args.quick
    seeds = positive("--seeds", args.seeds if args.seeds is not None else (2 if quick else 10))
    first = positive("--first-seed", args.first_seed, allow_zero=True)
    exp = Experiment(
        systems=parse_systems(args.systems),
        seeds=tuple(range(first, first + seeds)),
        trials=positive("--trials", args.trials if args.trials is not None else (3000 if quick else 50000)),
        checkpoint_every=positive("--checkpoint-every", args.checkpoint_every
                                  if args.checkpoint_every is not None else (1000 if quick else 5000)),
        eval_every=positive("--eval-every", args.eval_every if args.eval_every is not None
                            else (500 if quick else 1000), allow_zero=True),
        eval_trials=positive("--eval-trials", args.eval_trials),
        final_eval_trials=positive("--final-eval-trials", args.final_eval_trials, allow_zero=True),
        scene=parse_scene(args.scene),
        overrides=tuple(parse_override(text) for text in args.set))
    for system in exp.systems:           # every number checked before anything runs
        try:
            exp.config(system)
            exp.scene_config()
        except (TypeError, ValueError) as exc:
            raise UsageError(f"--set: {exc}") from None
    if args.jobs == 0 or args.jobs < -1:
        raise UsageError(f"--jobs must be a positive count or -1 (all cores), got {args.jobs}")
    name = "run-quick" if quick else "run-paper"
    out = args.out or os.path.join("results", name if exp.scene == "default" else f"{name}-{exp.scene}")
    return out, exp


def parse_scene(name: str) -> str:
    if name not in SCENES:
        raise UsageError(f"--scene: unknown scene {name!r}; choose from {', '.join(SCENES)}")
    return name


def parse_override(text: str) -> tuple:
    """``FIELD=VALUE`` -> (key, value): VALUE a Python literal, or inf / true / false."""
    import ast
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
        raise UsageError(f"--set {text!r}: expected FIELD=VALUE")
    owner, _, name = key.rpartition(".")
    if owner and owner != "scene" and owner not in SYSTEMS:
        raise UsageError(f"--set {text!r}: {owner!r} is neither a system ({', '.join(SYSTEMS)}) "
                         "nor 'scene'")
    fields = {f.name for f in dataclasses.fields(SceneConfig if owner == "scene" else Config)}
    if name not in fields - {"system"}:
        raise UsageError(f"--set {text!r}: no field {name!r} in "
                         f"{'SceneConfig' if owner == 'scene' else 'Config'}")
    words = {"inf": math.inf, "true": True, "false": False}
    if value.lower() in words:
        return key, words[value.lower()]
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value                # a string (e.g. goal_signal=signed)


def prepare_output(out: str, exp: Experiment) -> None:
    """Create the folder, or check that it holds this same experiment (then resume)."""
    path = os.path.join(out, "experiment.json")
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out} exists and is not a folder")
    wanted = json.loads(json.dumps(exp.fingerprint()))    # tuples -> lists, as stored
    if os.path.exists(path):
        try:
            with open(path) as f:
                held = json.load(f)
        except (OSError, ValueError) as exc:
            raise UsageError(f"{path} is unreadable ({exc}); refusing to touch {out}") from None
        if held != wanted:
            changed = sorted(k for k in set(held) | set(wanted) if held.get(k) != wanted.get(k))
            raise UsageError(f"{out} holds a different experiment (differs in: "
                             f"{', '.join(changed)}); choose another --out or delete it")
        return
    if os.path.isdir(out) and os.listdir(out):
        raise UsageError(f"{out} is not empty and holds no experiment.json; "
                         "choose another --out")
    os.makedirs(out, exist_ok=True)
    save_atomically(path, lambda f: f.write(json.dumps(wanted, indent=1).encode()))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        out, exp = experiment_from_args(args)
        prepare_output(out, exp)
        t0 = time.time()
        run_sweep(out, exp, jobs=args.jobs, backend=args.backend, scheduler=args.scheduler,
                  progress=not args.no_progress)
    except UsageError as exc:
        print(f"run_paper.py: error: {exc}", file=sys.stderr)
        return 2
    except CheckpointError as exc:
        print(f"run_paper.py: error: {exc}", file=sys.stderr)
        return 1
    import analysis
    paths = analysis.write_outputs(out, exp)
    print(f"done in {time.time() - t0:.0f} s; results in {out}:")
    for p in paths:
        print("  ", p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
