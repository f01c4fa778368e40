"""The paper's experiment: 4 systems x 10 seeds x 50,000 trials, in parallel and resumable.

    python run_paper.py                      # the full protocol into results/run-paper
    python run_paper.py --scene pie          # the sealed scene, into results/run-paper-pie
    python run_paper.py --quick              # 2 seeds x 3,000 trials into results/run-quick
    python run_paper.py --systems c_grail,bandit --seeds 3 --trials 20000 --out results/x

Each run (system, seed) is one task that keeps its state in memory; every
``--checkpoint-every`` trials its whole state (agent with its Generator, the log so far, the
held-out evaluations) is written atomically. Running the same command again resumes every
unfinished run and ends with results identical to an uninterrupted run. The folder's layout
and every file in it belong to ``experiment.py``; this file is the command line, the
scheduling and the run loop. The algorithm is ``cgrail.py``; the numbers and figures are
``analysis.py`` and ``plots.py``.
"""
from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import math
import os
import sys
import threading
import time

import experiment as ex
import plots
from cgrail import SYSTEMS, Config
from experiment import CheckpointError, Experiment, ResultsError
from scene import SCENES, SceneConfig

PROGRESS_EVERY = 100        # trials between updates of a run's progress file
# Scheduling order: mean steps per trial over whole reference runs 266, 326, 111 and 53.
LONGEST_FIRST = ("smart_c_bandit", "c_transfer", "c_grail", "bandit")
SCHEDULER_TIMEOUT = 10      # s to reach a dask scheduler given by --scheduler


class UsageError(Exception):
    """Bad command-line input or a cluster that cannot be reached: exit code 2."""


# --------------------------------------------------------------------------- one run
def advance_run(out: str, system: str, seed: int, exp: Experiment) -> tuple:
    """Run (system, seed) from its checkpoint to the end, saving a checkpoint every
    ``exp.checkpoint_every`` trials and the trials done every ``PROGRESS_EVERY``.

    The state stays in memory between checkpoints: a checkpoint is only written, never read
    back, except when a run starts (resume). Returns (system, seed, trials run now). A
    finished run writes its log and ``final.json`` and keeps its checkpoint (the final
    agent, for replay).
    """
    ex.make_run_dir(out, system, seed)
    resumed = os.path.exists(ex.checkpoint_path(out, system, seed))
    state = ex.load_checkpoint(out, system, seed) if resumed else ex.fresh_state(exp, system, seed)
    agent, log = state["agent"], state["log"]
    start = agent.trial
    state["started_at"].append(start)          # 0, then each resume's checkpoint
    while agent.trial < exp.trials:
        log.append(ex.log_row(agent.run_trial()))
        if exp.eval_every and agent.trial % exp.eval_every == 0:
            state["evaluation"].append(ex.periodic_evaluation(agent, exp, seed))
        if agent.trial % exp.checkpoint_every == 0 or agent.trial == exp.trials:
            ex.save_checkpoint(out, state)
        if agent.trial % PROGRESS_EVERY == 0:
            ex.write_progress(out, system, seed, agent.trial)
    ex.write_final(out, state, exp)
    ex.write_progress(out, system, seed, agent.trial)
    return system, seed, agent.trial - start


def checkpointed_trials(out: str, system: str, seed: int) -> int:
    """Trials a resumed run starts from: its checkpoint's (0 without one)."""
    if not os.path.exists(ex.checkpoint_path(out, system, seed)):
        return 0
    return ex.load_checkpoint(out, system, seed)["agent"].trial


def reset_progress(out: str, runs: list) -> None:
    """Before a sweep, each unfinished run's progress file says what its checkpoint holds
    (a killed run counted further than its last checkpoint, and restarts from there), so
    that the progress bar never runs backwards."""
    for system, seed in runs:
        ex.make_run_dir(out, system, seed)
        ex.write_progress(out, system, seed, checkpointed_trials(out, system, seed))


# --------------------------------------------------------------------------- the sweep
def parallel_backend(backend: str, jobs: int, scheduler: str | None):
    """(joblib.Parallel, context) on loky (local), or on a dask / ray cluster (optional
    extras). A cluster is reached here, before anything is written."""
    import joblib
    if backend == "loky":
        return (joblib.Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered"),
                contextlib.nullcontext())
    if backend == "dask":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise UsageError("--backend dask needs the dask extra: pip install -e '.[dask]'") from None
        if scheduler:
            try:
                client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"--scheduler {scheduler}: no dask scheduler answered within "
                                 f"{SCHEDULER_TIMEOUT} s ({type(exc).__name__})") from None
        else:
            client = Client(LocalCluster(n_workers=jobs if jobs > 0 else os.cpu_count(),
                                         threads_per_worker=1, processes=True,
                                         dashboard_address=None))
        stack = contextlib.ExitStack()
        stack.callback(client.close)
        stack.enter_context(joblib.parallel_config(backend="dask"))
        return joblib.Parallel(return_as="generator_unordered"), stack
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


def run_sweep(out: str, exp: Experiment, parallel, context, progress: bool = True) -> None:
    """Run every unfinished run, one task per run; the bar polls the runs' progress files."""
    from joblib import delayed
    from tqdm import tqdm
    runs = exp.runs()
    # Longest runs first, so that no core idles through a long run at the end.
    pending = sorted((run for run in runs if not ex.run_finished(out, *run)),
                     key=lambda run: LONGEST_FIRST.index(run[0]))
    reset_progress(out, pending)
    finished = [len(runs) - len(pending)]
    outcome: dict = {}

    def sweep():
        try:
            with context:
                for _ in parallel(delayed(advance_run)(out, s, k, exp) for s, k in pending):
                    finished[0] += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            outcome["error"] = exc

    def trials_done():
        return sum(exp.trials if ex.run_finished(out, *run) else ex.read_progress(out, *run)
                   for run in runs)

    bar = tqdm(total=exp.trials * len(runs), initial=trials_done(), unit="trial",
               disable=not progress, dynamic_ncols=True, smoothing=0.05)
    worker = threading.Thread(target=sweep, daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(timeout=1.0)
        bar.n = max(bar.n, trials_done())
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


def parse_scene(name: str) -> str:
    if name not in SCENES:
        raise UsageError(f"--scene: unknown scene {name!r}; choose from {', '.join(SCENES)}")
    return name


def parse_override(text: str) -> tuple:
    """``FIELD=VALUE`` -> (key, value): VALUE a Python literal, or inf / true / false."""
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


def build_parser() -> argparse.ArgumentParser:
    paper, quick = ex.PAPER_PROTOCOL, ex.QUICK_PROTOCOL
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default=",".join(SYSTEMS),
                   help=f"comma-separated, from {', '.join(SYSTEMS)} (default: all four)")
    p.add_argument("--seeds", type=int, help=f"number of seeds per system (default "
                   f"{paper['seeds']}; {quick['seeds']} with --quick)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed+seeds-1")
    p.add_argument("--trials", type=int, help=f"trials per run (default {paper['trials']:,}; "
                   f"{quick['trials']:,} with --quick)")
    p.add_argument("--jobs", type=int, default=-1, help="parallel workers: a positive count, "
                   "or -1 for all cores (default)")
    p.add_argument("--out", help="results folder (default results/run-paper[-SCENE]; "
                   "results/run-quick[-SCENE] with --quick); results/paper and results/pie hold "
                   "the committed reference runs")
    p.add_argument("--quick", action="store_true", help="a short look, for CI and a first try")
    p.add_argument("--checkpoint-every", type=int, help="trials between checkpoints (default "
                   f"{paper['checkpoint_every']:,}; {quick['checkpoint_every']:,} with --quick)")
    p.add_argument("--eval-every", type=int, help="trials between held-out evaluations (default "
                   f"{paper['eval_every']:,}; {quick['eval_every']} with --quick; 0 = none)")
    p.add_argument("--eval-trials", type=int, help="held-out attempts per goal at each of them "
                   f"(default {paper['eval_trials']})")
    p.add_argument("--final-eval-trials", type=int, help="held-out attempts per goal by each "
                   f"run's final agent (default {paper['final_eval_trials']:,}; "
                   f"{quick['final_eval_trials']} with --quick; 0 = none)")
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
    protocol = ex.QUICK_PROTOCOL if args.quick else ex.PAPER_PROTOCOL

    def given(name, value, allow_zero=False):
        return positive(f"--{name.replace('_', '-')}",
                        protocol[name] if value is None else value, allow_zero)

    first = positive("--first-seed", args.first_seed, allow_zero=True)
    seeds = given("seeds", args.seeds)
    exp = Experiment(
        systems=parse_systems(args.systems), seeds=tuple(range(first, first + seeds)),
        trials=given("trials", args.trials),
        checkpoint_every=given("checkpoint_every", args.checkpoint_every),
        eval_every=given("eval_every", args.eval_every, allow_zero=True),
        eval_trials=given("eval_trials", args.eval_trials),
        final_eval_trials=given("final_eval_trials", args.final_eval_trials, allow_zero=True),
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
    name = "run-quick" if args.quick else "run-paper"
    out = args.out or os.path.join("results", name if exp.scene == "default" else f"{name}-{exp.scene}")
    return out, exp


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        out, exp = experiment_from_args(args)
        parallel, context = parallel_backend(args.backend, args.jobs, args.scheduler)
    except UsageError as exc:
        print(f"run_paper.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        ex.prepare(out, exp)
        with ex.FolderLock(out):
            t0 = time.time()
            run_sweep(out, exp, parallel, context, progress=not args.no_progress)
            paths = plots.write_outputs(out, exp)   # summary, comparison, figures
    except ResultsError as exc:
        print(f"run_paper.py: error: {exc}", file=sys.stderr)
        return 2
    except CheckpointError as exc:
        print(f"run_paper.py: error: {exc}", file=sys.stderr)
        return 1
    finally:
        getattr(context, "close", lambda: None)()       # a dask client, if any
    print(f"done in {time.time() - t0:.0f} s; results in {out}:")
    for p in paths:
        print("  ", p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
