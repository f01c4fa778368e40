"""Speed of the project, measured (never asserted): ``python -m harness.bench`` (``--quick`` for less).

Prints, as medians over repeats with their spread (min, max):
- the compiled time-step loop (``compiled.step_loop._run_steps``) in us per step, and the very same source
  run as plain Python (``NUMBA_DISABLE_JIT=1``, in a subprocess), interleaved in the same run,
  and their ratio;
- per preset, end to end from a fresh agent (one process per core, all at once, so that the
  cores share the machine as in the sweep), over its first trials (long ones, goals being
  discovered) and over a later stretch: trials per second and us per step,
  the time per trial spent outside the compiled loop (goal and expert selection, the camera,
  competence bookkeeping; the noise's Gaussian draws are taken inside the loop) and its
  share, and the peak memory of the process;
- the same shares at the realistic mix of trial lengths: the mean steps per trial of each
  system over a whole 50,000-trial run, read from ``results/sealed/summary.json`` (early trials
  are long, ~400 steps, learnt ones short, 20-60);
- the memory of C-Transfer's worst case, all 3 x 512 x 2 experts allocated;
- the full protocol's wall time projected on this machine's cores, by part (the compiled
  loop, per-trial Python, the held-out evaluations, checkpoints and logs, start-up and a
  fresh clone's compilation, analysis and figures, the cores idle at the end): once from
  the measurements above (a trial's cost as the line through the two stretches), once from
  a sample, the protocol's settings with two seeds per system, whose runs' timing.json
  files are scheduled as the sweep schedules them (``--quick`` leaves the sample out);
- with ``--account FOLDER``, a finished protocol's wall time broken down into the same
  parts from the timing.json files that run_paper.py wrote, beside the projection.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

import compiled
from actor_critic import Expert
from cgrail import PLAIN, SYSTEMS, Agent, Config
from compiled import engine as compiled_engine
from harness import ROOT
from harness import experiment as ex
from harness.experiment import PAPER_PROTOCOL
from run_paper import LONGEST_FIRST, PROGRESS_EVERY
from scene import N_TARGETS, Scene, SceneConfig

REFERENCE_SUMMARY = os.path.join(ROOT, "results", "sealed", "summary.json")


def step_loop_us(n_trials: int, steps: int, seed: int = 0, engine=compiled.ENGINE) -> float:
    """us per step of an engine's time-step loop on full-length learning trials (nothing
    reachable is touched): the compiled one by default, or the plain model's (cgrail.PLAIN)."""
    far = Scene(SceneConfig(target_centres=((5, 5, 5), (6, 6, 6), (7, 7, 7))))
    agent = Agent(Config(max_steps=steps), np.random.default_rng(seed), far, engine)
    expert = Expert(1, 0)
    expert.actor_w[:] = np.random.default_rng(seed).normal(0, 0.5, expert.actor_w.shape)
    phi = np.zeros(9, np.uint8)
    agent.act(expert, phi, learn=True)                    # compile outside the timing
    start = time.perf_counter()
    total = sum(agent.act(expert, phi, learn=True).steps for _ in range(n_trials))
    return (time.perf_counter() - start) / total * 1e6


def preset_run(system: str, trials: int, seed: int = 0, skip: int = 0) -> dict:
    """One agent from scratch, timed over ``trials`` trials after ``skip`` untimed ones:
    rates, time outside the compiled loop, peak memory. The compiled loop is timed by
    wrapping ``compiled.engine._run_steps`` for the duration (``loop_calls`` counts its calls)."""
    warm = Agent(Config.preset(system), np.random.default_rng(10_000 + seed),
                 engine=compiled.ENGINE)
    for _ in range(100):             # load every kernel from numba's cache before timing
        warm.run_trial()
    inside, calls = [0.0], [0]
    kernel = compiled_engine._run_steps

    def timed(*args):
        t = time.perf_counter()
        out = kernel(*args)
        inside[0] += time.perf_counter() - t
        calls[0] += 1
        return out
    compiled_engine._run_steps = timed
    try:
        agent = Agent(Config.preset(system), np.random.default_rng(seed), engine=compiled.ENGINE)
        log = [ex.log_row(agent.run_trial()) for _ in range(max(1, skip))]
        inside[0], calls[0] = 0.0, 0
        start = time.perf_counter()
        records = [agent.run_trial() for _ in range(trials)]
        elapsed = time.perf_counter() - start
    finally:
        compiled_engine._run_steps = kernel
    steps = sum(r.steps for r in records)
    t = time.perf_counter()
    log += [ex.log_row(r) for r in records]
    log_rows = (time.perf_counter() - t) / trials
    return {"system": system, "trials_per_s": trials / elapsed, "us_per_step": elapsed / steps * 1e6,
            "loop_us_per_step": inside[0] / steps * 1e6,
            "outside_us_per_trial": (elapsed - inside[0]) / trials * 1e6,
            "outside_share": 1 - inside[0] / elapsed, "steps_per_trial": steps / trials,
            "loop_calls": calls[0], "log_row_in_memory_s": log_rows,
            **harness_costs(agent, log, seed),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def harness_costs(agent: Agent, log: list, seed: int, eval_trials: int = 20) -> dict:
    """What a run spends beside its training trials, measured on this agent and its log:
    a held-out trial (learning off), a checkpoint split into its agent part and its log
    part per row, and the gzipped log per row (tests/test_bench.py runs it small)."""
    start = time.perf_counter()
    ex.held_out_evaluation(agent, np.random.default_rng([seed, 1]), eval_trials)
    held_out = (time.perf_counter() - start) / (eval_trials * len(agent.known_goals) or 1)
    with tempfile.TemporaryDirectory() as tmp:
        def timed_save(rows):
            state = {"format_version": ex.FORMAT_VERSION, "system": "bench", "seed": seed,
                     "agent": agent, "log": rows, "evaluation": [], "started_at": [0]}
            os.makedirs(ex.run_dir(tmp, "bench", seed), exist_ok=True)
            t = time.perf_counter()
            ex.save_checkpoint(tmp, state)
            return time.perf_counter() - t
        agent_only, with_log = timed_save([]), timed_save(log)
        t = time.perf_counter()
        ex.write_log(os.path.join(tmp, "log.csv.gz"), log)
        log_write = time.perf_counter() - t
        t = time.perf_counter()
        for n in range(20):
            ex.write_progress(tmp, "bench", seed, n)
        progress = (time.perf_counter() - t) / 20
    return {"held_out_s": held_out, "checkpoint_agent_s": agent_only, "progress_s": progress,
            "checkpoint_row_s": max(with_log - agent_only, 0.0) / len(log),
            "log_row_s": log_write / len(log)}


def all_experts_peak_mb() -> dict:
    """Peak memory of a process holding C-Transfer's worst case: 3 x 512 x 2 experts."""
    agent = Agent(Config.preset("c_transfer"), np.random.default_rng(0), engine=compiled.ENGINE)
    for _ in range(50):
        agent.run_trial()
    experts = [Expert(arm, i) for i in range(3 * 512) for arm in range(2)]
    mb = sum(e.actor_w.nbytes + e.critic_w.nbytes for e in experts) / 2 ** 20
    return {"experts": len(experts), "weights_mb": mb,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _subprocess(code: str, env=None) -> dict:
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, **(env or {})), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _measurement(expr: str) -> str:
    """Python code that prints ``bench.<expr>`` as JSON, for a process of its own."""
    return f"from harness import bench; import json; print(json.dumps(bench.{expr}))"


def _call(expr: str, env=None) -> dict:
    return _subprocess(_measurement(expr), env)


def _call_together(exprs: list[str]) -> list[dict]:
    """Each expression in its own process, all at once (the cores loaded as in a sweep)."""
    procs = [subprocess.Popen([sys.executable, "-c", _measurement(e)], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True) for e in exprs]
    outs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"a benchmark process failed: {exprs}")
    return [json.loads(o.strip().splitlines()[-1]) for o in outs]


def median_spread(values, fmt="8.2f") -> str:
    v = np.asarray(values, float)
    return f"{np.median(v):{fmt}} (min {v.min():.2f}, max {v.max():.2f})"


def real_mean_steps(path: str = REFERENCE_SUMMARY) -> dict | None:
    """Mean steps per trial of each system over whole runs (the committed reference)."""
    try:
        with open(path) as f:
            systems = json.load(f)["systems"]
        return {s: float(systems[s]["mean_steps_per_trial"]) for s in SYSTEMS}
    except (OSError, KeyError, ValueError):
        return None


# --------------------------------------------------------------------------- the protocol
def startup_costs() -> dict:
    """The main process's start (interpreter and imports, until it could start the sweep),
    and a worker's first trial with the kernels loaded from numba's cache and compiled
    afresh (a fresh clone's first run: every worker compiles at once)."""
    def timed(code, env=None):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,
                       env=dict(os.environ, **(env or {})), capture_output=True)
        return time.perf_counter() - t
    first = ("import numpy as np, compiled; from cgrail import Agent, Config; "
             "Agent(Config(), np.random.default_rng(0), engine=compiled.ENGINE).run_trial()")
    with tempfile.TemporaryDirectory() as cache:
        cold = timed(first, {"NUMBA_CACHE_DIR": cache})
    return {"main_s": timed("import run_paper"), "worker_warm_s": timed(first),
            "worker_cold_s": cold}


def outputs_costs(rows: tuple = (800, 12_000)) -> dict:
    """summary.json, comparison.md and the figures of a finished folder, timed by
    run_paper.py itself (timing.json) on two small real runs of the four systems: a fixed
    part (the figures of four systems) and a part per log row (rough: the two differ by a
    second at most; a sample of the protocol measures it better, :func:`sample_projection`)."""
    seconds = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in rows:
            out = os.path.join(tmp, str(n))
            subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), "--seeds", "1",
                            "--trials", str(n // len(SYSTEMS)), "--eval-every",
                            str(n // len(SYSTEMS) // 2), "--final-eval-trials", "5",
                            "--no-progress", "--out", out], cwd=ROOT, check=True,
                           capture_output=True)
            t = ex.read_json(ex.timing_path(out))
            seconds.append(t["outputs_ended"] - t["sweep_ended"])
    per_row = max(seconds[1] - seconds[0], 0.0) / (rows[1] - rows[0])
    return {"fixed_s": seconds[0] - per_row * rows[0], "row_s": per_row}


def schedule(durations: list[float], cores: int) -> float:
    """The sweep's wall time: each task, in order, to the first core free (as joblib hands
    them out), so the last tasks may run while other cores idle."""
    free = [0.0] * cores
    for d in durations:
        free[free.index(min(free))] += d
    return max(free)


def trial_model(first: dict, later: dict) -> tuple[float, float]:
    """A trial's cost as (per trial, per step) in seconds, from two stretches of one preset
    with different trial lengths (early trials are long, learnt ones short): the line
    through their (steps per trial, seconds per trial). Everything a trial costs is in it:
    the compiled loop, its call and the random draws it discards, the Python around it."""
    s1, s2 = first["steps_per_trial"], later["steps_per_trial"]
    e1, e2 = 1 / first["trials_per_s"], 1 / later["trials_per_s"]
    per_step = (e1 - e2) / (s1 - s2) if abs(s1 - s2) > 20 else later["loop_us_per_step"] * 1e-6
    if per_step <= 0 or e2 - per_step * s2 <= 0:   # noise (a slope too steep or falling): the
        per_step = later["loop_us_per_step"] * 1e-6  # later stretch's loop alone
    return e2 - per_step * s2, per_step


def projection(measured: dict, real_steps: dict, startup: dict, outputs: dict, cores: int,
               protocol: dict = PAPER_PROTOCOL, cold: bool = True, first: dict | None = None) -> dict:
    """The full protocol's wall time from the measured costs, by part (seconds of wall
    time: the sweep's parts are core-seconds divided among the cores). With ``first`` (the
    same measurements on the first trials), a trial costs :func:`trial_model`'s line; else
    the loop's measured cost per step and the Python's per trial."""
    pr = protocol
    evals = (pr["trials"] // pr["eval_every"]) * N_TARGETS * pr["eval_trials"]
    finals = N_TARGETS * pr["final_eval_trials"]
    checkpoints = pr["trials"] // pr["checkpoint_every"]
    mean_rows = pr["trials"] * (1 + 1 / checkpoints) / 2            # the log in a checkpoint
    run_parts, durations = {}, {}
    for s in SYSTEMS:
        m = measured[s]
        per_trial, per_step = (trial_model(first[s], m) if first else
                               (m["outside_us_per_trial"] * 1e-6, m["loop_us_per_step"] * 1e-6))
        parts = {"compiled loop": pr["trials"] * real_steps[s] * per_step,
                 "per-trial Python": pr["trials"] * (per_trial + m["log_row_in_memory_s"]),
                 "held-out evaluations": (evals + finals) * m["held_out_s"],
                 "checkpoints and logs": checkpoints * (m["checkpoint_agent_s"]
                                                        + mean_rows * m["checkpoint_row_s"])
                                         + pr["trials"] * (m["log_row_s"]
                                                           + m["progress_s"] / PROGRESS_EVERY)}
        run_parts[s] = parts
        durations[s] = sum(parts.values())
    order = sweep_order(SYSTEMS, pr["seeds"])
    spawn = worker_start(startup, cold)
    tasks = [durations[s] + (spawn if i < cores else 0.0) for i, (s, _) in enumerate(order)]
    sweep = schedule(tasks, cores)
    busy = sum(tasks)
    parts = {name: sum(run_parts[s][name] for s, _ in order) / cores for name in run_parts[SYSTEMS[0]]}
    parts["start-up and compilation"] = startup["main_s"] + spawn * min(cores, len(order)) / cores
    parts["analysis and figures"] = outputs["fixed_s"] + outputs["row_s"] * len(order) * pr["trials"]
    parts["cores idle at the end"] = max(0.0, (cores * sweep - busy) / cores)   # no -0.0 from rounding
    return {"parts": parts, "wall_s": sum(parts.values()), "per_run_s": durations}


def sweep_order(systems, seeds: int) -> list[tuple[str, int]]:
    """The runs in the order run_paper's sweep hands them out: the longest systems first."""
    return sorted(((s, k) for s in systems for k in range(seeds)),
                  key=lambda run: (LONGEST_FIRST.index(run[0]), run[1]))


def worker_start(startup: dict, cold: bool) -> float:
    """What a worker's first run pays before its first trial: the imports, and the kernels
    loaded from numba's cache or, in a fresh clone (``cold``), compiled."""
    return startup["main_s"] + startup["worker_cold_s" if cold else "worker_warm_s"]


def read_timings(folder: str) -> tuple[dict, list[dict], int]:
    """A finished folder's timing.json, its runs' timing.json files, and its workers."""
    top = ex.read_json(ex.timing_path(folder))
    runs = [ex.read_json(p) for p in sorted(glob.glob(os.path.join(folder, "runs", "*", "timing.json")))]
    cores = top["workers"] if (top.get("workers") or -1) > 0 else top["cores"]
    return top, runs, cores


def sample_projection(folder: str, seeds: int, startup: dict, outputs: dict,
                      per_step: dict, cold: bool = True) -> dict:
    """The protocol of ``seeds`` seeds projected from a sample: a finished folder of the
    same settings with fewer seeds per system (:func:`run_sample`), whose timing.json
    files say what each run cost, phase by phase. Each run of the protocol costs the mean
    of its system's sample runs, split into the compiled loop and per-trial Python with
    ``per_step`` (us per step of the loop, by system); the runs are scheduled on the
    sample's cores in the sweep's order; the first run of each worker pays the start of a
    worker and a fresh clone's compilation (``startup``); the figures cost ``outputs``'s
    fixed part plus the sample's cost per log row."""
    top, records, cores = read_timings(folder)
    sample: dict = {}
    for r in records:
        sample.setdefault(r["system"], []).append(r)
    runs = {s: mean_run(rs) for s, rs in sample.items()}
    order = sweep_order(runs, seeds)
    spawn = worker_start(startup, cold)
    totals: dict = {}
    tasks = []
    for i, (s, _) in enumerate(order):
        r = runs[s]
        phases = dict(r["seconds"])
        trials = phases.pop("trials")
        phases.pop("first trial")         # loading the kernels: ``spawn``, once per worker
        loop = r["steps"] * per_step[s] * 1e-6
        parts = {"compiled loop": loop, "per-trial Python": trials - loop,
                 "held-out evaluations": phases.pop("evaluations", 0.0)
                 + phases.pop("final evaluation", 0.0),
                 "checkpoints and logs": phases.pop("checkpoints", 0.0)
                 + phases.pop("log and final.json", 0.0),
                 "start-up and compilation": phases.pop("state", 0.0)
                 + (spawn if i < cores else 0.0)}
        parts["the rest (between tasks, the log in memory)"] = (
            r["ended"] - r["started"] - sum(r["seconds"].values()))
        for name, seconds in parts.items():
            totals[name] = totals.get(name, 0.0) + seconds
        tasks.append(sum(parts.values()))
    sweep = schedule(tasks, cores)
    rows = sum(r["trials"] for rs in sample.values() for r in rs)
    per_row = max(top["outputs_ended"] - top["sweep_ended"] - outputs["fixed_s"], 0.0) / rows
    parts = {name: seconds / cores for name, seconds in totals.items()}
    parts["start-up and compilation"] += top["sweep_started"] - top["process_started"]
    parts["cores idle at the end"] = max(0.0, (cores * sweep - sum(tasks)) / cores)
    parts["analysis and figures"] = outputs["fixed_s"] + per_row * len(order) * (rows / sum(
        len(rs) for rs in sample.values()))
    return {"parts": parts, "wall_s": sum(parts.values()), "cores": cores, "runs": len(order)}


def mean_run(records: list[dict]) -> dict:
    """One system's sample runs as one: the mean of their durations, phases and steps."""
    n = len(records)
    phases = {k for r in records for k in r["seconds"]}
    return {"started": 0.0, "ended": sum(r["ended"] - r["started"] for r in records) / n,
            "seconds": {k: sum(r["seconds"].get(k, 0.0) for r in records) / n for k in phases},
            "steps": sum(r["steps"] for r in records) / n,
            "trials": sum(r["trials"] for r in records) / n}


def run_sample(out: str, seeds: int = 2, trials: int = PAPER_PROTOCOL["trials"]) -> None:
    """The protocol's settings with ``seeds`` seeds per system, into ``out`` (two seeds: a
    minute and a half on two cores)."""
    subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), "--seeds", str(seeds),
                    "--trials", str(trials), "--no-progress", "--out", out], cwd=ROOT,
                   check=True, capture_output=True)


def account(folder: str, loop_us_per_step: dict | None = None) -> dict:
    """Where a measured protocol's wall time went, from the timing.json files that
    run_paper.py wrote (seconds of wall time, as :func:`projection` gives them). The
    training trials are split into the compiled loop and per-trial Python with the loop's
    cost per step measured by this benchmark, when given."""
    top, runs, cores = read_timings(folder)
    sweep = top["sweep_ended"] - top["sweep_started"]
    total = lambda phase: sum(r["seconds"].get(phase, 0.0) for r in runs) / cores  # noqa: E731
    loop = (sum(r["steps"] * loop_us_per_step[r["system"]] * 1e-6 for r in runs) / cores
            if loop_us_per_step else None)
    trials = total("trials")
    parts = {"compiled loop": loop, "per-trial Python": trials - loop if loop else None,
             "training trials (loop and Python)": None if loop else trials,
             "held-out evaluations": total("evaluations") + total("final evaluation"),
             "checkpoints and logs": total("checkpoints") + total("log and final.json"),
             "start-up and compilation": (top["sweep_started"] - top["process_started"])
             + total("first trial") + total("state")}
    workers: dict = {}
    for r in runs:
        workers.setdefault(r["pid"], []).append(r)
    spawn = sum(min(r["started"] for r in rs) - top["sweep_started"] for rs in workers.values())
    tail = sum(top["sweep_ended"] - max(r["ended"] for r in rs) for rs in workers.values())
    tail += (cores - len(workers)) * sweep                          # a worker never used
    parts["start-up and compilation"] += spawn / cores
    parts["cores idle at the end"] = tail / cores
    parts["analysis and figures"] = top["outputs_ended"] - top["sweep_ended"]
    parts = {k: v for k, v in parts.items() if v is not None}
    wall = top["outputs_ended"] - top["process_started"]
    # What no phase names: between a worker's tasks, and inside a task around its phases
    # (the log's rows kept in memory).
    parts["the rest (between tasks, the log in memory)"] = wall - sum(parts.values())
    return {"parts": parts, "wall_s": wall, "cores": cores, "runs": len(runs)}


def print_parts(title: str, result: dict) -> None:
    print(title)
    for name, seconds in result["parts"].items():
        print(f"  {name:45s} {seconds:7.1f} s  {seconds / result['wall_s']:6.1%}")
    print(f"  {'total':45s} {result['wall_s']:7.1f} s  ({result['wall_s'] / 60:.1f} min)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats and trials")
    p.add_argument("--repeats", type=int, default=None, help="repeats per measurement")
    p.add_argument("--account", metavar="FOLDER", help="also break down the protocol measured "
                   "in FOLDER (a finished run_paper.py folder with its timing.json files) and "
                   "set the projection beside it")
    args = p.parse_args(argv)
    if args.account and not os.path.isfile(ex.timing_path(args.account)):
        p.error(f"--account {args.account}: no {ex.timing_path(args.account)} (a folder that "
                "run_paper.py finished with this version writes one)")
    if args.repeats is not None and args.repeats < 1:
        p.error("--repeats must be at least 1")
    repeats = args.repeats or (3 if args.quick else 5)
    trials = 600 if args.quick else 2000

    print("== the compiled time-step loop (compiled.step_loop._run_steps) vs the same source un-jitted")
    jit, plain = [], []
    for k in range(repeats):                       # interleaved, so both see the same machine
        jit.append(step_loop_us(20, 700, seed=k))
        plain.append(_call(f"step_loop_us(1, 300, {k})", env={"NUMBA_DISABLE_JIT": "1"}))
    ratios = np.array(plain) / np.array(jit)
    print("compiled step loop      us/step", median_spread(jit))
    print("plain Python (no JIT)   us/step", median_spread(plain))
    print("speed-up (per repeat)          ", median_spread(ratios, "8.1f"), "x")
    model = [step_loop_us(1, 300, seed=k, engine=PLAIN) for k in range(repeats)]
    print("the model (cgrail.PLAIN) us/step", median_spread(model),
          "(numpy and Pinocchio: actor_critic.run_steps)")

    skip = 2400 if args.quick else 8000
    cores = os.cpu_count() or 1
    measured, first_stretch = {}, {}
    for phase, offset in (("first", 0), ("later", skip)):
        print(f"\n== end to end, {phase} {trials} trials of a fresh agent per preset (trials "
              f"{offset + 1}-{offset + trials}; {cores} runs at once, one process per core, "
              "as in the sweep)")
        for system in SYSTEMS:
            runs = _call_together([f"preset_run({system!r}, {trials}, {k}, {offset})"
                                   for k in range(cores)])
            m = {key: float(np.median([r[key] for r in runs])) for key in runs[0] if key != "system"}
            (first_stretch if phase == "first" else measured)[system] = m
            print(f"{system:15s} trials/s {median_spread([r['trials_per_s'] for r in runs])}"
                  f"  us/step {m['us_per_step']:5.2f} (loop {m['loop_us_per_step']:4.2f})"
                  f"  outside loop {m['outside_us_per_trial']:4.0f} us/trial = {m['outside_share']:5.1%}"
                  f"  steps/trial {m['steps_per_trial']:4.0f}  peak {m['peak_mb']:4.0f} MB")

    real = real_mean_steps()
    if real is None:
        print(f"\n(no {os.path.relpath(REFERENCE_SUMMARY, ROOT)}: using the trial lengths measured "
              "above, which are those of early, long trials)")
        real = {s: measured[s]["steps_per_trial"] for s in SYSTEMS}
    print("\n== the later stretch's costs at the mean trial length of whole 50,000-trial runs "
          "(results/sealed/summary.json)")
    per_trial = {}
    for system in SYSTEMS:
        m = measured[system]
        loop = m["loop_us_per_step"] * real[system]
        per_trial[system] = loop + m["outside_us_per_trial"]
        print(f"{system:15s} steps/trial {real[system]:5.0f}  trial {per_trial[system]:6.0f} us"
              f"  outside loop {m['outside_us_per_trial'] / per_trial[system]:5.1%}")
    total = sum(per_trial.values())
    share = sum(measured[s]["outside_us_per_trial"] for s in SYSTEMS) / total
    print(f"{'all four':15s} outside loop {share:5.1%} of the protocol's trial time")

    worst = _call("all_experts_peak_mb()")
    print(f"\nC-Transfer worst case: {worst['experts']} experts, {worst['weights_mb']:.0f} MB of "
          f"weights, process peak {worst['peak_mb']:.0f} MB")

    print("\n== start-up, compilation, analysis and figures (subprocesses)")
    startup, outputs = startup_costs(), outputs_costs()
    print(f"main process to the sweep {startup['main_s']:.1f} s; a worker's first trial "
          f"{startup['worker_warm_s']:.1f} s (cached kernels), {startup['worker_cold_s']:.1f} s "
          f"(compiled: a fresh clone); figures {outputs['fixed_s']:.1f} s + "
          f"{outputs['row_s'] * 1e6:.1f} us per log row")
    projected = projection(measured, real, startup, outputs, cores, first=first_stretch)
    pr = PAPER_PROTOCOL
    print_parts(f"\n== projected full protocol from the measurements above (4 x {pr['seeds']} "
                f"x {pr['trials']:,} trials, held-out evaluations, checkpoints, a fresh clone's "
                f"compilation) on {cores} cores", projected)
    # The loop as the wrapper times it (its call, its discarded draws): the same split in
    # the projections and the account.
    per_step = {s: measured[s]["loop_us_per_step"] for s in SYSTEMS}
    if not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            run_sample(os.path.join(tmp, "sample"))
            took = time.perf_counter() - start
            projected = sample_projection(os.path.join(tmp, "sample"), pr["seeds"], startup,
                                          outputs, per_step)
        print_parts(f"\n== projected full protocol from a sample (the protocol with two seeds "
                    f"per system, run here in {took:.0f} s) on {cores} cores", projected)
    if args.account:
        measured_wall = account(args.account, per_step)
        print_parts(f"\n== measured: {args.account} ({measured_wall['runs']} runs on "
                    f"{measured_wall['cores']} cores, from its timing.json files)", measured_wall)
        differs = protocol_difference(args.account)
        if differs:
            print(f"projection / measured: none: {args.account} is not a protocol run "
                  f"({differs}); the protocol's projection compares only with its own time")
        else:
            print(f"projection / measured: {projected['wall_s'] / measured_wall['wall_s']:.3f}")
    return 0


def protocol_difference(folder: str) -> str | None:
    """How the experiment of ``folder`` differs from the paper's protocol, in words (None:
    it is the protocol), the projection's only match: "300 trials, not 50,000; ..."."""
    exp = ex.Experiment.load(folder)
    p = PAPER_PROTOCOL
    held = {"systems": tuple(exp.systems), "seeds": len(exp.seeds), "trials": exp.trials,
            "eval_every": exp.eval_every, "eval_trials": exp.eval_trials,
            "final_eval_trials": exp.final_eval_trials}
    words = [f"{name.replace('_', ' ')} {value if name != 'systems' else ','.join(value)}, "
             f"not {p[name] if name != 'systems' else ','.join(p[name])}"
             for name, value in held.items() if value != p[name]]
    return "; ".join(words) or None


if __name__ == "__main__":
    sys.exit(main())
