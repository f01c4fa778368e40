"""The paper's experiment: 4 systems x 10 seeds x 50,000 trials, in parallel and resumable.

    python run_paper.py                      # the full protocol in the sealed scene, into results/run-paper
    python run_paper.py --scene open         # the open scene, into results/run-paper-open
    python run_paper.py --quick              # C-GRAIL and the Bandit, 4 seeds x 30,000 trials, into results/run-quick
    python run_paper.py --systems c_grail,bandit --seeds 3 --trials 20000 --out results/x

Each run (system, seed) is one task that keeps its state in memory; every
``--checkpoint-every`` trials its whole state (agent with its Generator, the log so far, the
held-out evaluations) is written atomically. Running the same command again resumes every
unfinished run and ends with results identical to an uninterrupted run. The folder's layout
and every file in it belong to ``harness/experiment.py``; this file is the command line, the
scheduling and the run loop. The algorithm is ``cgrail.py``; the numbers and figures are
``harness/analysis.py`` and ``harness/plots.py``.
"""
from __future__ import annotations

import argparse
import ast
import contextlib
import ctypes
import dataclasses
import os
import re
import shutil
import signal
import socket
import sys
import threading
import time

import checks as check
from cgrail import SYSTEMS, Config
from harness import analysis, checkpoint
from harness import experiment as ex
from harness import plots
from harness.experiment import CheckpointError, Experiment, ResultsError
from scene import MAIN_SCENE, SCENES, SceneConfig

PROGRESS_EVERY = 500        # trials between updates of a run's progress file (each synced to
                            # disk, 0.4 ms: every 100 trials cost a 50,000-trial run 0.3-0.5 s)
# Scheduling order: mean steps per trial over whole reference runs 266, 326, 111 and 53.
LONGEST_FIRST = ("smart_c_bandit", "c_transfer", "c_grail", "bandit")
SCHEDULER_TIMEOUT = 10      # s to reach a dask scheduler given by --scheduler
IMPORTED = time.time()      # (process_started's fallback)


class UsageError(Exception):
    """Bad command-line input or a cluster that cannot be reached: exit code 2."""


# --------------------------------------------------------------------------- stopping
# What stops a run from outside: Ctrl-C, kill or a job scheduler, a closed terminal.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PR_SET_PDEATHSIG = 1        # prctl(2): the signal a process gets when its parent ends


class Stopped(BaseException):
    """A stop signal reached the main process (a BaseException, as KeyboardInterrupt is,
    so that no ``except Exception`` swallows it); the exit code is 128 + its number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


# A stop that arrived while the main process itself computes a run (--jobs 1), to be raised
# by that run at its next safe point (:func:`stop_point`): {"computing": bool, "signum": int}.
DEFERRED_STOP = {"computing": False, "signum": None}


@contextlib.contextmanager
def stop_signals():
    """While it lasts, each of :data:`STOP_SIGNALS` raises :class:`Stopped` in the main
    thread, once (later ones are ignored: the stop is under way); while the main process
    computes a run itself, the run raises it between two trials (:func:`computing_here`)."""
    def stop(signum, frame):
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
        if DEFERRED_STOP["computing"]:
            DEFERRED_STOP["signum"] = signum
            return
        raise Stopped(signum)
    previous = {s: signal.signal(s, stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def computing_here():
    """While the main process runs a task itself (--jobs 1, a rebuild for the replay), a
    stop signal is only noted, and raised at the run's next :func:`stop_point`. Raised from
    the handler, it could land inside a compiled kernel's call (at the namedtuple numba
    builds for its result), and numba then crashed: Ctrl-C of a --jobs 1 run ended in a
    segmentation fault, 2 stops in 4 during training, 4 in 4 in the final evaluation."""
    saved = dict(DEFERRED_STOP)
    DEFERRED_STOP.update(computing=True, signum=None)
    try:
        yield
        stop_point()
    finally:
        DEFERRED_STOP.update(saved)


def stop_point() -> None:
    """Raise :class:`Stopped` if a stop signal arrived while the main process computed."""
    if DEFERRED_STOP["signum"] is not None:
        signum, DEFERRED_STOP["signum"] = DEFERRED_STOP["signum"], None
        DEFERRED_STOP["computing"] = False
        raise Stopped(signum)


class MainProcessGone(Exception):
    """A task found that the run_paper.py process it works for has ended."""


@dataclasses.dataclass(frozen=True)
class MainProcess:
    """The run_paper.py process of a sweep, as its tasks see it: a task writes into the
    folder only while this process lives (docs/robustness.md, "workers end with their run")."""
    host: str
    pid: int

    @classmethod
    def this(cls) -> "MainProcess":
        return cls(socket.gethostname(), os.getpid())

    def adopt(self) -> None:
        """Tie the calling process, a worker running one of this main's tasks, to the main:
        the kernel kills it the moment the main ends (PR_SET_PDEATHSIG, Linux), and it leaves
        the stop signals to the main, which ends its workers itself."""
        if os.getpid() != self.pid and os.getppid() == self.pid:      # a worker of ours
            if sys.platform.startswith("linux"):
                ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
            if threading.current_thread() is threading.main_thread():   # loky's, not dask's
                for s in STOP_SIGNALS:
                    signal.signal(s, signal.SIG_IGN)
        self.check_alive()                  # it may have ended before the prctl

    def check_alive(self) -> None:
        """Raise MainProcessGone if the main has ended; a task calls it before each write.
        A worker's parent is its main until the main ends (it is then re-parented); a
        worker of another machine cannot tell, and goes on."""
        if self.host != socket.gethostname() or os.getppid() == self.pid:
            return
        if not ex.process_alive(self.pid):
            raise MainProcessGone(f"run_paper.py (pid {self.pid}) has ended")


# --------------------------------------------------------------------------- one run
def advance_run(out: str, system: str, seed: int, exp: Experiment,
                main: MainProcess | None = None) -> tuple:
    """Run (system, seed) from its checkpoint to the end, saving a checkpoint every
    ``exp.checkpoint_every`` trials and the trials done every ``PROGRESS_EVERY``.

    The state stays in memory between checkpoints: a checkpoint is only written, never read
    back, except when a run starts (resume). Returns (system, seed, trials run now). A
    finished run writes its log and ``final.json`` and keeps its checkpoint (the final
    agent, for replay). The run's folder has one writer at a time: this task holds its
    lock throughout, and writes only while ``main`` (the process that started the sweep;
    this one by default) lives.
    """
    main = main or MainProcess.this()
    main.adopt()

    def write(save, *args):
        main.check_alive()
        save(*args)

    watch = ex.Stopwatch()                         # where the time goes: python -m harness.bench --account
    here = computing_here() if os.getpid() == main.pid else contextlib.nullcontext()
    ex.make_run_dir(out, system, seed)
    with here, ex.RunLock(out, system, seed):
        ex.remove_temporary_files(ex.run_dir(out, system, seed))    # a killed writer's
        ex.refuse_legacy_checkpoint(out, system, seed)
        resumed = os.path.exists(ex.checkpoint_path(out, system, seed))
        with watch("state"):
            state = ex.load_checkpoint(out, system, seed) if resumed else \
                ex.fresh_state(exp, system, seed)
        agent, log = state["agent"], state["log"]
        log_text = checkpoint.LogText()            # each checkpoint encodes its new rows
        agent.engine = ex.ENGINES[exp.engine]      # a resumed agent runs on the engine asked
        start = agent.trial
        state["started_at"].append(start)          # 0, then each resume's checkpoint
        steps = 0
        with divergence_named(agent, exp, system, seed):
            while agent.trial < exp.trials:
                with watch("first trial" if agent.trial == start else "trials"):   # the first
                    record = agent.run_trial()     # compiles the kernels, or loads them
                stop_point()                       # a stop signal of --jobs 1, raised here
                steps += record.steps
                log.append(ex.log_row(record))
                if exp.eval_every and agent.trial % exp.eval_every == 0:
                    with watch("evaluations"):
                        state["evaluation"].append(ex.periodic_evaluation(agent, exp, seed))
                with watch("checkpoints"):
                    if agent.trial % exp.checkpoint_every == 0 or agent.trial == exp.trials:
                        ex.check_learning(agent, exp, system, seed)     # never a NaN saved
                        write(ex.save_checkpoint, out, state, log_text)
                    if agent.trial % PROGRESS_EVERY == 0 or agent.trial == exp.trials:
                        write(ex.write_progress, out, system, seed, agent.trial)

            def evaluated(done: int, due: int) -> None:
                """Called after each held-out attempt of the final evaluation."""
                stop_point()
                if done % ex.EVALUATION_PROGRESS_EVERY == 0:
                    write(ex.write_progress, out, system, seed, agent.trial, (done, due))
            with watch("final evaluation"):
                evaluation = ex.final_evaluation(agent, exp, seed, progress=evaluated)
        with watch("log and final.json"):
            write(ex.write_final, out, state, exp, evaluation)
            write(ex.write_progress, out, system, seed, agent.trial)
        write(ex.write_json, ex.timing_path(out, system, seed),
              watch.record(system=system, seed=seed, trials=agent.trial - start, steps=steps))
    return system, seed, agent.trial - start


@contextlib.contextmanager
def divergence_named(agent, exp: Experiment, system: str, seed: int):
    """Whatever error a diverged learning ends in while it lasts (a NaN refused somewhere in
    the step loop or a held-out trial), it is named as the divergence, with the trial and
    the settings that caused it (experiment.check_learning); other errors go on as they are."""
    try:
        yield
    except Exception:
        ex.check_learning(agent, exp, system, seed)
        raise                                   # the weights are finite: not a divergence


def checkpointed_trials(out: str, system: str, seed: int) -> int:
    """Trials a resumed run starts from: its checkpoint's (0 without one)."""
    ex.refuse_legacy_checkpoint(out, system, seed)
    if not os.path.exists(ex.checkpoint_path(out, system, seed)):
        return 0
    return ex.load_checkpoint(out, system, seed)["agent"].trial


def reset_progress(out: str, runs: list) -> None:
    """Before a sweep, each unfinished run's progress file says what its checkpoint holds
    (a killed run counted further than its last checkpoint, and restarts from there), so
    that the progress bar never runs backwards; under the run's lock, as every write.
    Reading the checkpoints checks them: one CheckpointError names every bad one. A run
    never started has no folder yet, and gets none here: 100,000 seeds start at once."""
    bad = []
    for system, seed in runs:
        if not os.path.isdir(ex.run_dir(out, system, seed)):
            continue        # never started: nothing to reset (its task makes the folder)
        with ex.RunLock(out, system, seed):
            try:
                ex.write_progress(out, system, seed, checkpointed_trials(out, system, seed))
            except CheckpointError as exc:
                bad.append(str(exc))
    if bad:
        raise CheckpointError(bad[0] if len(bad) == 1 else
                              f"{len(bad)} bad checkpoints: " + " | ".join(bad))


# --------------------------------------------------------------------------- the sweep
def check_jobs(jobs: int) -> int:
    """``--jobs`` as a run and ``--regenerate`` both take it: a positive count or -1."""
    if jobs == 0 or jobs < -1:
        raise UsageError(f"--jobs must be a positive count or -1 (all cores), got {jobs}")
    return jobs


def capped_jobs(jobs: int, runs: int) -> int:
    """The workers to start: ``--jobs`` (-1: the cores), at most one per run to compute, at
    least one. Each idle worker costs a process and its memory: ``--jobs 1000`` for one run
    started 1,000 and was OOM-killed; asking for more than the runs says so on stderr."""
    cores = os.cpu_count() or 1
    wanted = cores if jobs == -1 else jobs
    workers = max(1, min(wanted, runs))
    if jobs > workers:
        say(f"note: --jobs {jobs}: {workers} worker{'s' * (workers != 1)}, as many as the "
            f"runs to compute", None)
    return workers


def parallel_backend(backend: str, jobs: int, scheduler: str | None):
    """(joblib.Parallel, context) on loky (local), or on a dask cluster (an optional
    extra). A cluster is reached here, before anything is written. loky's workers are tied
    to this process from their start (:meth:`MainProcess.adopt` as their initializer): an
    idle one, which never ran a task, dies with it too."""
    import joblib
    scheduler = scheduler_address(backend, scheduler)
    if backend == "loky":
        start_resource_trackers()
        return (joblib.Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered",
                                initializer=MainProcess.this().adopt), contextlib.nullcontext())
    if backend == "dask":
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise UsageError("--backend dask needs the dask extra: pip install -e '.[dask]'") from None
        stack = contextlib.ExitStack()
        if scheduler:
            check_dask_scheduler(scheduler, SCHEDULER_TIMEOUT)
            try:
                client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"--scheduler {scheduler}: no dask scheduler answered within "
                                 f"{SCHEDULER_TIMEOUT} s ({type(exc).__name__})") from None
        else:
            cluster = LocalCluster(n_workers=jobs if jobs > 0 else os.cpu_count(),
                                   threads_per_worker=1, processes=True, dashboard_address=None)
            stack.callback(cluster.close)             # its workers end with the sweep
            client = Client(cluster)
        stack.callback(client.close)
        stack.enter_context(joblib.parallel_config(backend="dask"))
        return joblib.Parallel(return_as="generator_unordered"), stack
    raise UsageError(f"unknown backend {backend!r}")


def check_dask_scheduler(address: str, limit: float) -> None:
    """Connect to ``address``, handshake and ask who answers, all within ``limit`` seconds:
    a UsageError unless a dask scheduler says it is one. dask's own Client bounds the
    connection alone, and waited without end for a server that accepts and says nothing, or
    read a garbage answer as a message of any size."""
    import asyncio

    from distributed.comm import connect

    async def identity():
        comm = await connect(address, timeout=limit)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    where = f"--scheduler {address}"
    try:
        answer = asyncio.run(asyncio.wait_for(identity(), limit))
    except TimeoutError:
        raise UsageError(f"{where}: no dask scheduler answered within {limit:g} s (is it a "
                         "dask scheduler's address? its usual port is 8786)") from None
    except OSError as exc:
        raise UsageError(f"{where}: no dask scheduler reached within {limit:g} s "
                         f"({type(exc).__name__})") from None
    except Exception as exc:  # noqa: BLE001 - whatever a garbage answer makes dask raise
        raise UsageError(f"{where}: something answered that is not a dask scheduler "
                         f"({type(exc).__name__}: {str(exc)[:80]})") from None
    if not (isinstance(answer, dict) and answer.get("type") == "Scheduler"):
        raise UsageError(f"{where}: something answered that is not a dask scheduler "
                         f"(it said {str(answer)[:60]!r})")


def within(limit: float, call, where: str, silent: str):
    """``call()``'s result if it returns within ``limit`` seconds; else a UsageError
    "``where``: ``silent`` within ``limit`` s", or naming the error the call raised. A call
    still waiting goes on in a daemon thread, which ends with the process."""
    result, error = [], []

    def target():
        try:
            result.append(call())
        except Exception as exc:  # noqa: BLE001 - reported below, by name
            error.append(exc)
    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(limit)
    if thread.is_alive():
        raise UsageError(f"{where}: {silent} within {limit:g} s")
    if error:
        raise UsageError(f"{where}: {type(error[0]).__name__}: {str(error[0])[:120]}")
    return result[0]


def start_resource_trackers() -> None:
    """Start the helper processes that loky and multiprocessing use to clean up shared
    memory, with SIGHUP ignored (an ignored signal stays ignored in a child). They ignore
    SIGINT and SIGTERM themselves; a closed terminal's SIGHUP would kill them mid-run, and
    loky would restart them with a warning and tracebacks."""
    from multiprocessing import resource_tracker as multiprocessing_tracker

    from joblib.externals.loky.backend import resource_tracker as loky_tracker
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        loky_tracker.ensure_running()
        multiprocessing_tracker.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, previous)


def scheduler_address(backend: str, address: str | None) -> str | None:
    """``--scheduler`` checked: a dask scheduler's address, tcp://HOST:PORT or HOST:PORT (not
    its dashboard's http:// one); None when not given (a local cluster)."""
    if address is None:
        return None
    if backend != "dask":
        raise UsageError(f"--scheduler {address}: a scheduler needs --backend dask "
                         f"(--backend {backend} runs on this machine)")
    given, sep, rest = address.rpartition("://")        # rest: all of it without a scheme
    host, colon, port = rest.rpartition(":")
    if (sep and given != "tcp") or not colon or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        hint = " (http:// is the dashboard's address; the scheduler's is usually port 8786)" \
            if given in ("http", "https") else ""
        raise UsageError(f"--scheduler {address}: expected tcp://HOST:PORT or HOST:PORT{hint}")
    return address


def run_sweep(out: str, exp: Experiment, parallel, context, progress: bool = True) -> None:
    """Run every unfinished run, one task per run.

    This thread (the main one) reads the tasks' results, so that a stop signal raises
    :class:`Stopped` inside joblib's loop, which then kills the workers and waits for them
    before the exception goes on; a thread redraws the progress bar meanwhile.
    """
    from joblib import delayed

    # Longest runs first, so that no core idles through a long run at the end.
    pending = sorted((run for run in exp.runs() if not ex.run_finished(out, *run)),
                     key=lambda run: LONGEST_FIRST.index(run[0]))
    reset_progress(out, pending)
    main = MainProcess.this()
    with context, progress_bar(out, exp, progress):
        try:
            for _ in parallel(delayed(advance_run)(out, s, k, exp, main) for s, k in pending):
                pass
        except BaseException:           # a stop, or a task's error (a full disk, ...)
            wait_for_queue_feeders()
            raise


def wait_for_queue_feeders(timeout: float = 5.0) -> None:
    """Wait for the queue feeder threads that loky leaves behind a stopped or failed sweep.
    One that ended during the interpreter's exit would unlink its queue's semaphore but be
    frozen before it told loky's resource tracker, which would then warn of a leak on
    stderr (one stop in twenty did; one full disk in six): a stop or an error prints one
    line."""
    for thread in threading.enumerate():
        if thread.name == "QueueFeederThread" and thread is not threading.current_thread():
            thread.join(timeout)


def final_evaluations(out: str, exp: Experiment) -> list[tuple[str, int, int, int]]:
    """(system, seed, attempts done, due) of each unfinished run in its final evaluation,
    from the progress files."""
    found = []
    for system, seed in exp.runs():
        if not ex.run_finished(out, system, seed):
            _, evaluated = ex.read_progress_and_evaluation(out, system, seed)
            if evaluated:
                found.append((system, seed, *evaluated))
    return found


def trials_done(out: str, exp: Experiment) -> int:
    """The trials the runs have done, from their progress files (finished runs: all)."""
    return sum(exp.trials if ex.run_finished(out, *run) else ex.read_progress(out, *run)
               for run in exp.runs())


@contextlib.contextmanager
def progress_bar(out: str, exp: Experiment, enabled: bool):
    """A bar of the trials done and the runs finished, redrawn every second by a thread
    from the runs' files."""
    from tqdm import tqdm
    runs = exp.runs()
    bar = tqdm(total=exp.trials * len(runs), initial=trials_done(out, exp), unit="trial",
               disable=not enabled, dynamic_ncols=True, smoothing=0.05)
    finished = threading.Event()

    def redraw():
        while not finished.wait(1.0):
            bar.n = max(bar.n, trials_done(out, exp))
            evaluating = final_evaluations(out, exp)
            bar.set_postfix_str(f"runs {sum(ex.run_finished(out, *r) for r in runs)}"
                                f"/{len(runs)}" + (", final evaluation {:,}/{:,} attempts".format(
                                    sum(e[2] for e in evaluating), sum(e[3] for e in evaluating))
                                    if evaluating else ""))   # refreshes the bar

    thread = threading.Thread(target=redraw, daemon=True)
    thread.start()
    try:
        yield
    finally:
        finished.set()
        thread.join()
        bar.close()


def run(out: str, exp: Experiment, parallel, context, progress: bool,
        figures: bool = True) -> list[str]:
    """The sweep and its outputs (their paths; the figures only if ``figures``), holding the
    folder's lock. On a stop signal
    the workers are already ended when :class:`Stopped` arrives here (joblib killed them);
    the temporary files they were writing are removed before it goes on, the lock held."""
    ex.prepare(out, exp)
    with ex.FolderLock(out):
        remove_leftovers(out, exp)              # a killed run_paper.py's (a figure's, ...)
        check_finished_runs(out, exp)
        sweep_started = time.time()
        try:
            run_sweep(out, exp, parallel, context, progress)
        except Stopped:
            remove_leftovers(out, exp)
            raise
        sweep_ended = time.time()
        paths = plots.write_outputs(out, exp, figures)   # summary, comparison, figures
        ex.write_json(ex.timing_path(out), {     # for python -m harness.bench --account
            "process_started": process_started(), "sweep_started": sweep_started,
            "sweep_ended": sweep_ended, "outputs_ended": time.time(),
            "workers": getattr(parallel, "n_jobs", None), "cores": os.cpu_count()})
        return paths


def remove_leftovers(out: str, exp: Experiment) -> None:
    """Remove the temporary files (``*.cgrail-tmp<pid>``) of the folder itself (the figures and
    summaries the main writes) and of each run's folder that no task holds; the caller
    holds the folder's lock, so no other main is writing them."""
    ex.remove_temporary_files(out)
    for system, seed in exp.runs():
        if os.path.isdir(ex.run_dir(out, system, seed)):
            with contextlib.suppress(ResultsError), ex.RunLock(out, system, seed, wait=0):
                ex.remove_temporary_files(ex.run_dir(out, system, seed))


def process_started() -> float:
    """When this process started (time.time() scale): from Linux's /proc, so that the
    interpreter's start and the imports count; else when this module was imported."""
    try:
        with open("/proc/self/stat") as f:
            ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/stat") as f:
            boot = next(int(line.split()[1]) for line in f if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, StopIteration):
        return IMPORTED


def check_finished_runs(out: str, exp: Experiment) -> None:
    """Every finished run of ``out`` verified against its final.json before a sweep resumes
    beside it and the analysis reads it (experiment.verify_finished_run). Runs without a log
    (a committed folder's) are named together, with the command that rebuilds them."""
    finished = ex.check_logs_present(out, exp)
    for system, seed in finished:
        ex.verify_finished_run(out, exp, system, seed)


def results_folder(folder: str) -> Experiment:
    """The experiment of a results folder of run_paper.py, or a ResultsError saying what
    ``folder`` is instead (missing, a file, a folder without a readable experiment.json)."""
    if ex.broken_link(folder):
        raise ResultsError(f"{folder}: {ex.broken_link(folder)}")
    if not os.path.exists(folder):
        raise ResultsError(f"{folder}: no such folder (a results folder of run_paper.py)")
    if not os.path.isdir(folder):
        raise ResultsError(f"{folder} is a file, not a results folder of run_paper.py")
    path = ex.experiment_path(folder)
    if not os.path.isfile(path):
        raise ResultsError(f"{folder} is not a results folder of run_paper.py (it holds no "
                           "experiment.json)")
    ex.refuse_links(folder)
    try:
        return ex.Experiment.load(folder)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ResultsError(f"{path} is not an experiment.json of run_paper.py "
                           f"({type(exc).__name__}: {exc})") from None


def selected_runs(folder: str, exp: Experiment, systems: tuple | None, seeds: tuple | None,
                  first_seed: int = 0) -> list[tuple[str, int]]:
    """The folder's finished runs that ``systems`` and ``seeds`` (None: all) and
    ``first_seed`` select; a ResultsError naming what the folder holds when one asked for
    is not there, or is not finished."""
    holds = (f"{folder} holds {', '.join(exp.systems)} with seeds "
             f"{', '.join(map(str, exp.seeds))}")
    absent = [s for s in systems or () if s not in exp.systems] + \
        [f"seed {k}" for k in seeds or () if k not in exp.seeds]
    chosen = [(s, k) for s, k in exp.runs() if (systems is None or s in systems)
              and (seeds is None or k in seeds) and k >= first_seed]
    if absent or not chosen:
        raise ResultsError(f"{', '.join(absent) or f'--first-seed {first_seed}'}: not in "
                           f"{folder}; {holds}")
    unfinished = [(s, k) for s, k in chosen if not ex.run_finished(folder, s, k)]
    if unfinished:
        raise ResultsError(f"{', '.join(f'{s} seed {k}' for s, k in unfinished)}: no "
                           f"final.json in {folder}, nothing to regenerate it against; "
                           "--regenerate rebuilds finished runs (resume an unfinished one "
                           "with the command that started it)")
    return chosen


def regenerate(folder: str, systems: tuple | None, parallel, context, progress: bool,
               seeds: tuple | None = None, first_seed: int = 0) -> list[str]:
    """Recompute the logs and checkpoints a results folder does not commit (their runs are
    deterministic): each selected run whose log or checkpoint is missing is rerun from its seed in a
    temporary folder beside ``folder``; its log and final agent are moved in only if its
    final.json equals the committed one, the log's sha256 included. The runs present are
    verified against their final.json first. Returns a line per run."""
    exp = results_folder(folder)
    with ex.FolderLock(folder):              # one run_paper.py per folder, --regenerate too
        return regenerate_locked(folder, exp, systems, parallel, context, progress, seeds,
                                 first_seed)


def regenerate_locked(folder: str, exp: Experiment, systems: tuple | None, parallel, context,
                      progress: bool, seeds: tuple | None, first_seed: int) -> list[str]:
    """:func:`regenerate`'s work, the folder's lock held."""
    held, here = ex.read_json(ex.experiment_path(folder)), exp.fingerprint()
    if without(held, "code") != without(here, "code"):
        raise ResultsError(f"{folder}'s experiment.json holds settings this checkout does not "
                           "make (another version of the defaults); check out the commit that made it")
    note = [] if held.get("code") == here.get("code") else [
        f"note: {folder} was computed by code with hash {held.get('code')}, this checkout's is "
        f"{here.get('code')}; each rerun is kept only if it reproduces the committed final.json"]
    wanted = selected_runs(folder, exp, systems, seeds, first_seed)
    missing = [(s, k) for s, k in wanted if ex.log_digest(ex.log_path(folder, s, k)) is None
               or not os.path.exists(ex.checkpoint_path(folder, s, k))
               or os.path.lexists(ex.legacy_checkpoint_path(folder, s, k))]   # replaced unread
    present = [run for run in wanted if run not in missing]
    for system, seed in present:
        ex.verify_finished_run(folder, exp, system, seed)
    lines = note + [f"{s} seed {k}: log and checkpoint present, both match its final.json"
                    for s, k in present]
    if not missing:
        return lines
    tmp = regenerate_folder(folder)
    try:
        for system in dict.fromkeys(s for s, _ in missing):     # one sweep per system
            part = dataclasses.replace(exp, systems=(system,),
                                       seeds=tuple(k for s, k in missing if s == system))
            out = os.path.join(tmp, system)
            ex.prepare(out, part)
            with ex.FolderLock(out):
                run_sweep(out, part, parallel, context, progress)
            lines += [adopt_run(out, folder, system, seed) for seed in part.seeds]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return lines


def regenerate_folder(folder: str) -> str:
    """A new temporary folder beside ``folder`` for its reruns, ``.regenerate-<name>.<pid>``
    (the same file system, so that the results move in by a rename), after removing those
    that a killed --regenerate of ``folder`` left (its caller holds the folder's lock: none
    is in use). A ResultsError naming the parent if it cannot be made there."""
    parent, name = os.path.split(os.path.abspath(folder))
    stale = re.compile(rf"\.regenerate-{re.escape(name)}\.\d+")
    for entry in os.listdir(parent):
        if stale.fullmatch(entry):
            shutil.rmtree(os.path.join(parent, entry), ignore_errors=True)
    tmp = os.path.join(parent, f".regenerate-{name}.{os.getpid()}")
    try:
        os.mkdir(tmp)
    except OSError as exc:
        raise ResultsError(f"cannot regenerate {folder}: its reruns are computed in a temporary "
                           f"folder beside it, and {parent} does not take one ({exc.strerror or exc})"
                           ) from None
    return tmp


def without(record: dict, key: str) -> dict:
    """``record`` but for ``key``: what two folders must agree on beside what may differ."""
    return {k: v for k, v in record.items() if k != key}


def rebuild_run(folder: str, system: str, seed: int, progress: bool = True) -> str:
    """Regenerate one finished run's log and checkpoint on one core (the replay's need, in a
    fresh clone, which commits neither); stop signals end it as they end a sweep."""
    parallel, context = parallel_backend("loky", 1, None)
    with stop_signals():
        try:
            lines = regenerate(folder, (system,), parallel, context, progress, seeds=(seed,))
        except Stopped as stop:
            raise ResultsError(f"rebuilding {system} seed {seed} stopped by "
                               f"{signal.Signals(stop.signum).name}") from None
    return lines[-1]


def adopt_run(tmp: str, folder: str, system: str, seed: int) -> str:
    """Move a regenerated run's log and checkpoint into ``folder`` if its final.json is the
    committed one (the trials each invocation started from aside); a ResultsError if not."""
    committed = ex.read_json_or_refuse(ex.final_path(folder, system, seed))
    again = ex.read_json(ex.final_path(tmp, system, seed))
    found = ex.first_difference(without(again, "started_at"), without(committed, "started_at"))
    if found:
        raise ResultsError(f"{system} seed {seed} rerun differs from {ex.final_path(folder, system, seed)} "
                           f"in {ex.difference_text(found, 'rerun', 'committed')}: the committed "
                           "file was edited, or this checkout's code or this machine's libraries "
                           "compute other numbers")
    for path in (ex.log_path, ex.checkpoint_path):
        if os.path.islink(path(folder, system, seed)):   # replaced, never moved into its target
            os.unlink(path(folder, system, seed))
        shutil.move(path(tmp, system, seed), path(folder, system, seed))
    with contextlib.suppress(FileNotFoundError):     # an earlier version's, now replaced
        os.remove(ex.legacy_checkpoint_path(folder, system, seed))
    return f"{system} seed {seed}: regenerated, identical to the committed final.json (log sha256 {committed['log_sha256'][:12]}...)"


def stop_message(out: str | None, exp: Experiment | None, signum: int) -> str:
    """The one line a stopped run prints: where it stopped and how to resume."""
    name = signal.Signals(signum).name
    if exp is None or not os.path.exists(ex.experiment_path(out)):
        return f"stopped by {name} before any run started"
    runs = exp.runs()
    finished = sum(ex.run_finished(out, *run) for run in runs)
    evaluating = final_evaluations(out, exp)
    where = "".join(f", {system} seed {seed} in its final evaluation at {done:,} of {due:,} "
                    "held-out attempts" for system, seed, done, due in evaluating)
    return (f"stopped by {name} at {trials_done(out, exp):,} of {exp.trials * len(runs):,} "
            f"trials{where} ({finished:,} of {len(runs):,} runs finished) in {out}; run the same "
            f"command again to resume from each run's last checkpoint (every "
            f"{exp.checkpoint_every:,} trials{'; a final evaluation starts again' if where else ''})")


# --------------------------------------------------------------------------- CLI
def parse_systems(text: str) -> tuple:
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    unknown = [s for s in names if s not in SYSTEMS]
    if not names or unknown:
        raise UsageError(f"--systems: unknown system(s) {unknown or [text]}; "
                         f"choose from {', '.join(SYSTEMS)}")
    twice = sorted({s for s in names if names.count(s) > 1})
    if twice:
        raise UsageError(f"--systems: {', '.join(twice)} given more than once; each system "
                         "runs once per seed")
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


# The words --set reads as a switch's value, in both cases.
SWITCH_WORDS = {"true": True, "yes": True, "on": True, "1": True,
                "false": False, "no": False, "off": False, "0": False}


def parse_override(text: str) -> tuple:
    """``FIELD=VALUE`` -> (key, value), VALUE read by the field's kind: a switch from
    :data:`SWITCH_WORDS`, a number (``nan`` and ``inf`` too: the field's own check then
    refuses what it does not allow), a name as written, a tuple as a Python literal."""
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    text = check.cut(text)                 # as the messages echo it (a 100,000-digit value)
    if not sep or not key or not value:
        raise UsageError(f"--set {text!r}: expected FIELD=VALUE")
    owner, _, name = key.rpartition(".")
    if owner and owner != "scene" and owner not in SYSTEMS:
        raise UsageError(f"--set {text!r}: {owner!r} is neither a system ({', '.join(SYSTEMS)}) "
                         "nor 'scene'")
    kind = SceneConfig if owner == "scene" else Config
    defaults = {f.name: f.default for f in dataclasses.fields(kind) if f.name != "system"}
    if kind is Config and name == "system":
        raise UsageError(f"--set {text!r}: a run's systems are chosen with --systems")
    if name not in defaults:
        raise UsageError(f"--set {text!r}: no field {check.brief(name)} in {kind.__name__}")
    return key, parse_value(f"--set {check.cut(f'{key}={value}')}", name, defaults[name], value)


def parse_value(where: str, name: str, default, text: str):
    """``text`` read as a value of the kind of ``default`` (see :func:`parse_override`)."""
    if isinstance(default, bool):
        if text.lower() not in SWITCH_WORDS:
            raise UsageError(f"{where}: {name} is a switch: write one of "
                             f"{'/'.join(SWITCH_WORDS)}")
        return SWITCH_WORDS[text.lower()]
    if isinstance(default, (int, float)):
        try:
            # past Python's 4,300 digits an int is refused: read as a float, out of range
            return int(text) if text.lstrip("+-").isdigit() and len(text) < 4300 else float(text)
        except ValueError:
            raise UsageError(f"{where}: {name} takes a number (such as 3, 0.25, 1e-3, inf "
                             "or nan)") from None
    if isinstance(default, str):
        return text
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, RecursionError, MemoryError):
        raise UsageError(f"{where}: {name} takes a Python {type(default).__name__} "
                         "literal") from None


def build_parser() -> argparse.ArgumentParser:
    paper, quick = ex.PAPER_PROTOCOL, ex.QUICK_PROTOCOL
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", help=f"comma-separated, from {', '.join(SYSTEMS)} (default: "
                   f"all four; {','.join(quick['systems'])} with --quick; with --regenerate, all "
                   "the folder's)")
    p.add_argument("--seeds", type=int, help=f"number of seeds per system (default "
                   f"{paper['seeds']}; {quick['seeds']} with --quick; with --regenerate, "
                   "the folder's seeds from --first-seed on)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed+seeds-1")
    p.add_argument("--trials", type=int, help=f"trials per run (default {paper['trials']:,}; "
                   f"{quick['trials']:,} with --quick)")
    p.add_argument("--jobs", type=int, default=-1, help="parallel workers: a positive count, "
                   "or -1 for all cores (default)")
    p.add_argument("--out", help="results folder (default results/run-paper[-SCENE]; "
                   "results/run-quick[-SCENE] with --quick); results/sealed and results/open hold "
                   "the committed reference runs")
    p.add_argument("--quick", action="store_true", help="a first look: C-GRAIL against the "
                   "context-blind Bandit, long enough to see C-GRAIL lead (about a minute)")
    p.add_argument("--regenerate", metavar="FOLDER", help="recompute the per-trial logs and final "
                   "agents that a committed results folder leaves out (--systems selects), each "
                   "checked against the folder's final.json before it is kept")
    p.add_argument("--checkpoint-every", type=int, help="trials between checkpoints (default "
                   f"{paper['checkpoint_every']:,}; {quick['checkpoint_every']:,} with --quick)")
    p.add_argument("--eval-every", type=int, help="trials between held-out evaluations (default "
                   f"{paper['eval_every']:,}; {quick['eval_every']} with --quick; 0 = none)")
    p.add_argument("--eval-trials", type=int, help="held-out attempts per goal at each of them "
                   f"(default {paper['eval_trials']})")
    p.add_argument("--final-eval-trials", type=int, help="held-out attempts per goal by each "
                   f"run's final agent (default {paper['final_eval_trials']:,}; "
                   f"{quick['final_eval_trials']} with --quick; 0 = none)")
    p.add_argument("--scene",
                   help=f"the scene: {', '.join(SCENES)} (default: {MAIN_SCENE}; docs/scenes.md)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="change a setting: a Config field for every system (detector_proximity_px=inf), "
                   "SYSTEM.FIELD for one (c_grail.inherit_at_split=false), scene.FIELD for the "
                   f"scene (scene.obstacle_prob=0.2); a switch reads {'/'.join(SWITCH_WORDS)}, a "
                   "number also nan and inf, and each field refuses what it does not allow; "
                   "repeatable")
    p.add_argument("--backend", choices=["loky", "dask"], default="loky",
                   help="joblib backend: loky (local processes) or dask (a cluster; the dask extra)")
    p.add_argument("--scheduler", help="with --backend dask, the scheduler's address "
                   "tcp://HOST:PORT or HOST:PORT (default: start a local cluster)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write summary.json and "
                   "comparison.md, draw no figures (python -m harness.plots results OUT draws "
                   "them later; they take a few seconds a system)")
    p.add_argument("--engine", choices=tuple(ex.ENGINES),
                   help="what runs the agent: compiled (numba, the default) or plain (the model "
                   "as it reads, about 100x slower); the same results either way")
    return p


def experiment_from_args(args) -> tuple[str, Experiment]:
    protocol = ex.QUICK_PROTOCOL if args.quick else ex.PAPER_PROTOCOL

    def given(name, value, allow_zero=False):
        return positive(f"--{name.replace('_', '-')}",
                        protocol[name] if value is None else value, allow_zero)

    first = positive("--first-seed", args.first_seed, allow_zero=True)
    seeds = given("seeds", args.seeds)
    exp = Experiment(
        systems=parse_systems(args.systems or ",".join(protocol["systems"])),
        seeds=tuple(range(first, first + seeds)),
        trials=given("trials", args.trials),
        checkpoint_every=given("checkpoint_every", args.checkpoint_every),
        eval_every=given("eval_every", args.eval_every, allow_zero=True),
        eval_trials=given("eval_trials", args.eval_trials),
        final_eval_trials=given("final_eval_trials", args.final_eval_trials, allow_zero=True),
        scene=parse_scene(args.scene or MAIN_SCENE),
        overrides=tuple(parse_override(text) for text in args.set),
        engine=args.engine or "compiled")
    for system in exp.systems:           # every setting checked before anything runs
        try:
            exp.config(system)
            exp.scene_config()
        except ValueError as exc:
            raise UsageError(f"--set: {exc}") from None
    check_jobs(args.jobs)
    if args.out is not None and not args.out.strip():
        raise UsageError("--out must name a folder, got an empty string")
    name = "run-quick" if args.quick else "run-paper"
    out = args.out or os.path.join("results", name if exp.scene == MAIN_SCENE else f"{name}-{exp.scene}")
    return out, exp


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = exp = context = None
    with stop_signals():
        try:
            if args.regenerate:
                return regenerate_from_args(args)
            out, exp = experiment_from_args(args)
            unfinished = sum(not ex.run_finished(out, *run) for run in exp.runs())
            parallel, context = parallel_backend(args.backend, capped_jobs(args.jobs, unfinished),
                                                 args.scheduler)
            t0 = time.time()
            paths = run(out, exp, parallel, context, progress=not args.no_progress,
                        figures=not args.no_figures)
        except (UsageError, ResultsError, CheckpointError, ex.Diverged) as exc:
            return say(f"error: {exc}", 2)
        except Stopped as stop:
            return say(stop_message(out, exp, stop.signum), 128 + stop.signum)
        finally:
            getattr(context, "close", lambda: None)()       # a dask client, if any
    print(f"done in {time.time() - t0:.0f} s; {len(paths)} files in {out}")
    if args.no_figures:
        print(f"no figures drawn (--no-figures): python -m harness.plots results {out} draws them")
    for line in analysis.findings(analysis.folder_numbers(out), out):
        print(line)
    return 0


# What --regenerate cannot honour: the folder's experiment.json says what was run.
NOT_WITH_REGENERATE = ("trials", "checkpoint_every", "eval_every", "eval_trials",
                       "final_eval_trials", "scene", "set", "out", "quick", "engine")


def regenerate_from_args(args) -> int:
    """``--regenerate FOLDER``: --systems, --seeds and --first-seed select the folder's runs;
    the options that would describe another experiment are refused, not ignored."""
    given = [f"--{name.replace('_', '-')}" for name in NOT_WITH_REGENERATE
             if not_default(getattr(args, name))]
    if given:
        raise UsageError(f"{', '.join(given)}: not with --regenerate, which reruns what "
                         f"{args.regenerate}'s experiment.json describes (--systems, --seeds "
                         "and --first-seed select its runs)")
    first = positive("--first-seed", args.first_seed, allow_zero=True)
    seeds = None if args.seeds is None else \
        tuple(range(first, first + positive("--seeds", args.seeds)))
    systems = None if args.systems is None else parse_systems(args.systems)
    check_jobs(args.jobs)
    runs = selected_runs(args.regenerate, results_folder(args.regenerate), systems, seeds, first)
    parallel, context = parallel_backend(args.backend, capped_jobs(args.jobs, len(runs)),
                                         args.scheduler)
    t0 = time.time()
    with contextlib.ExitStack() as stack:
        stack.callback(getattr(context, "close", lambda: None))     # a dask client, if any
        for line in regenerate(args.regenerate, systems, parallel, context,
                               progress=not args.no_progress, seeds=seeds, first_seed=first):
            print(line)
    print(f"done in {time.time() - t0:.0f} s")
    return 0


def not_default(value) -> bool:
    """An option given: not None, False or [] (argparse's defaults); 0 is given (0 == False,
    so ``--eval-every 0`` passed as absent)."""
    return not (value is None or value is False or value == [])


def say(line: str, code: int | None) -> int | None:
    """Print one line on stderr and return the exit code; print nothing where nothing can be
    written any more (a closed terminal, after its SIGHUP)."""
    with contextlib.suppress(OSError):
        print(f"run_paper.py: {line}", file=sys.stderr)
    return code


class GuardedStdout:
    """``sys.stdout`` while :func:`command_line` runs a command: a write or flush that fails
    (``> /dev/full``, a full disk) is kept, not raised, so that the command goes on and its
    files are written, and then ends with one line on stderr and exit 2 (``--help`` too,
    which argparse's own writing left at exit 0 with the help lost). A reader gone away
    (BrokenPipeError) is still raised: command_line ends quietly on it."""

    def __init__(self, stream):
        self.stream, self.failure = stream, None

    def _guarded(self, act, *args):
        if self.failure is None:
            try:
                return act(*args)
            except BrokenPipeError:
                raise
            except OSError as exc:
                self.failure = exc
                drop_stdout()              # the interpreter's last flush would fail again
        return None

    def write(self, text: str) -> int:
        self._guarded(self.stream.write, text)
        return len(text)

    def flush(self) -> None:
        self._guarded(self.stream.flush)

    def __getattr__(self, name):
        return getattr(self.stream, name)


def drop_stdout() -> None:
    """Point file descriptor 1 at /dev/null: what is still buffered for it goes nowhere."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)


def command_line(main, argv=None) -> int:
    """Run ``main`` as a command. If its reader goes away (``run_paper.py ... | head -1``),
    it ends quietly, as command-line tools do: no traceback, exit code 128 + SIGPIPE (the
    results are written before anything is printed). A closed stdout (``>&-``) is refused
    before anything runs; one that cannot be written (:class:`GuardedStdout`) ends in exit 2."""
    name = os.path.basename(sys.argv[0] or "run_paper.py")
    if sys.stdout is None:
        print(f"{name}: error: stdout is closed (>&-): the command reports there; give it a "
              "file, or /dev/null to drop the report", file=sys.stderr)
        return 2
    guarded = sys.stdout = GuardedStdout(sys.stdout)
    try:
        try:
            code = main(argv)
        except SystemExit as exit_:               # argparse's --help, and its errors
            code = exit_.code if isinstance(exit_.code, int) else (exit_.code is not None)
        guarded.flush()                     # here, not in the interpreter's exit
    except BrokenPipeError:
        drop_stdout()
        return 128 + signal.SIGPIPE
    finally:
        sys.stdout = guarded.stream
    if guarded.failure is not None:
        reason = guarded.failure.strerror or guarded.failure
        print(f"{name}: error: stdout cannot be written ({reason}): the command's report is "
              "lost; the files it wrote are kept", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(command_line(main))
