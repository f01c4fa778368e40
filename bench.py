"""Speed of the project, measured (never asserted): ``python bench.py`` (``--quick`` for less).

Prints, as medians over repeats with their spread (min, max):
- the compiled time-step loop (``expert._run_steps``) in us per step, and the very same source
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
- the projected wall time of the full protocol (4 x 10 x 50,000 trials plus the held-out
  evaluations) on this machine's cores, from the later stretch's per-step and per-trial costs
  at the real runs' mean trial lengths.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

import cgrail
from cgrail import SYSTEMS, Agent, Config
from experiment import PAPER_PROTOCOL
from expert import Expert
from scene import N_TARGETS, Scene, SceneConfig

HERE = os.path.dirname(os.path.abspath(__file__))
REFERENCE_SUMMARY = os.path.join(HERE, "results", "sealed", "summary.json")


def step_loop_us(n_trials: int, steps: int, seed: int = 0) -> float:
    """us per step of _run_steps on full-length learning trials (nothing reachable is touched)."""
    far = Scene(SceneConfig(target_centres=((5, 5, 5), (6, 6, 6), (7, 7, 7))))
    agent = Agent(Config(max_steps=steps), np.random.default_rng(seed), far)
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
    wrapping ``cgrail._run_steps`` for the duration (``loop_calls`` counts its calls)."""
    inside, calls = [0.0], [0]
    compiled = cgrail._run_steps

    def timed(*args):
        t = time.perf_counter()
        out = compiled(*args)
        inside[0] += time.perf_counter() - t
        calls[0] += 1
        return out
    cgrail._run_steps = timed
    try:
        agent = Agent(Config.preset(system), np.random.default_rng(seed))
        for _ in range(max(1, skip)):
            agent.run_trial()
        inside[0], calls[0] = 0.0, 0
        start = time.perf_counter()
        steps = sum(agent.run_trial().steps for _ in range(trials))
        elapsed = time.perf_counter() - start
    finally:
        cgrail._run_steps = compiled
    return {"system": system, "trials_per_s": trials / elapsed, "us_per_step": elapsed / steps * 1e6,
            "loop_us_per_step": inside[0] / steps * 1e6,
            "outside_us_per_trial": (elapsed - inside[0]) / trials * 1e6,
            "outside_share": 1 - inside[0] / elapsed, "steps_per_trial": steps / trials,
            "loop_calls": calls[0],
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def all_experts_peak_mb() -> dict:
    """Peak memory of a process holding C-Transfer's worst case: 3 x 512 x 2 experts."""
    agent = Agent(Config.preset("c_transfer"), np.random.default_rng(0))
    for _ in range(50):
        agent.run_trial()
    experts = [Expert(arm, i) for i in range(3 * 512) for arm in range(2)]
    mb = sum(e.actor_w.nbytes + e.critic_w.nbytes for e in experts) / 2 ** 20
    return {"experts": len(experts), "weights_mb": mb,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _subprocess(code: str, env=None) -> dict:
    out = subprocess.run([sys.executable, "-c", code], cwd=HERE, capture_output=True, text=True,
                         env=dict(os.environ, **(env or {})), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _call(expr: str, env=None) -> dict:
    return _subprocess(f"import bench, json; print(json.dumps(bench.{expr}))", env)


def _call_together(exprs: list[str]) -> list[dict]:
    """Each expression in its own process, all at once (the cores loaded as in a sweep)."""
    procs = [subprocess.Popen([sys.executable, "-c",
                               f"import bench, json; print(json.dumps(bench.{e}))"],
                              cwd=HERE, stdout=subprocess.PIPE, text=True) for e in exprs]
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats and trials")
    p.add_argument("--repeats", type=int, default=None, help="repeats per measurement")
    args = p.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        p.error("--repeats must be at least 1")
    repeats = args.repeats or (3 if args.quick else 5)
    trials = 600 if args.quick else 2000

    print("== the compiled time-step loop (expert._run_steps) vs the same source un-jitted")
    jit, plain = [], []
    for k in range(repeats):                       # interleaved, so both see the same machine
        jit.append(step_loop_us(20, 700, seed=k))
        plain.append(_call(f"step_loop_us(1, 300, {k})", env={"NUMBA_DISABLE_JIT": "1"}))
    ratios = np.array(plain) / np.array(jit)
    print("compiled step loop      us/step", median_spread(jit))
    print("plain Python (no JIT)   us/step", median_spread(plain))
    print("speed-up (per repeat)          ", median_spread(ratios, "8.1f"), "x")

    skip = 2400 if args.quick else 8000
    cores = os.cpu_count() or 1
    measured = {}
    for phase, offset in (("first", 0), ("later", skip)):
        print(f"\n== end to end, {phase} {trials} trials of a fresh agent per preset (trials "
              f"{offset + 1}-{offset + trials}; {cores} runs at once, one process per core, "
              "as in the sweep)")
        for system in SYSTEMS:
            runs = _call_together([f"preset_run({system!r}, {trials}, {k}, {offset})"
                                   for k in range(cores)])
            m = {key: float(np.median([r[key] for r in runs])) for key in runs[0] if key != "system"}
            measured[system] = m          # the later stretch stays for the projection
            print(f"{system:15s} trials/s {median_spread([r['trials_per_s'] for r in runs])}"
                  f"  us/step {m['us_per_step']:5.2f} (loop {m['loop_us_per_step']:4.2f})"
                  f"  outside loop {m['outside_us_per_trial']:4.0f} us/trial = {m['outside_share']:5.1%}"
                  f"  steps/trial {m['steps_per_trial']:4.0f}  peak {m['peak_mb']:4.0f} MB")

    real = real_mean_steps()
    if real is None:
        print(f"\n(no {os.path.relpath(REFERENCE_SUMMARY, HERE)}: using the trial lengths measured "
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

    pr = PAPER_PROTOCOL
    trials_per_run = (pr["trials"] * (1 + N_TARGETS * pr["eval_trials"] / pr["eval_every"])
                      + N_TARGETS * pr["final_eval_trials"])
    seconds = sum(pr["seeds"] * trials_per_run * per_trial[s] * 1e-6 for s in SYSTEMS) / cores
    print(f"\nprojected full protocol (4 x {pr['seeds']} x {pr['trials']:,} trials, with the held-out "
          f"evaluations) on {cores} cores: {seconds / 60:.0f} min (checkpoints, figures and "
          "compilation come on top)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
