"""Per-context diagnosis: in which (goal, own-box combination) does C-GRAIL stay below what
the scene allows, and which mechanism holds it back.

Four mechanisms are measured for each combination of a target's own three boxes:

- **capacity**: one expert, trained only in that context with the agent's own learning rule
  (``Agent.act`` with TD learning, ``learn_last_step``, the noise state d), from scratch and
  from a copy of an expert trained in a simpler context (the no-box one, or a one-box one),
  as a split or a transfer would hand it over. Success there means touching the target.
- **exploration**: in a run's log, how many attempts in that context before its first
  success, and how many of its attempts succeed at all.
- **attention**: how often the goal selector picks the goal when the goal's boxes are in
  that combination (the share of such trials, against 1/3 for three goals), and the goal
  selector's Q (``motivation`` in the log) while the context is failing.
- **transfer**: the transfer attempts made in that context, their success, the copies, and
  how many drew a superseded source (a context seen through an older, shorter ucf_g).

``python -m harness.diagnosis capacity --scene pie`` trains the single experts;
``python -m harness.diagnosis runs RESULTS_DIR`` reads a results folder's C-GRAIL logs; both print
markdown tables (``--out FILE`` writes them). Harness code: nothing here is part of the
agent.
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass

import numpy as np

import compiled
import kinematics as kin
from actor_critic import Expert
from cgrail import SYSTEM_TITLES, Agent, Config, ContextRecord
from harness import analysis, plots
from harness.experiment import Experiment, load_run
from harness.plots import GOAL_COLOURS, SYSTEM_COLOURS
from harness.reachability import (boxes_in_words, combination_name, combinations, context_of,
                                  flood_fill)
from scene import (FIRST_OBSTACLE_ID, MAIN_SCENE, N_TARGETS, NO_CONTACT, SCENES, TARGET_NAMES,
                   Scene, SceneConfig)

COMBOS = combinations()              # the 8 own-box combinations, fewest boxes first


# --------------------------------------------------------------------------- capacity
@dataclass
class Training:
    """The outcomes of one expert trained in one fixed context."""
    outcomes: np.ndarray             # per attempt: 1 target, -1 obstacle, 0 time-out, 2 other target

    @property
    def success(self) -> np.ndarray:
        return (self.outcomes == 1).astype(float)

    def final_success(self, last: int = 200) -> float:
        return float(self.success[-last:].mean())

    def final_timeouts(self, last: int = 200) -> float:
        return float((self.outcomes[-last:] == 0).mean())

    def attempts_to(self, level: float = 0.8):
        """First attempt at which the last 50 attempts succeed >= level (None: never)."""
        last = analysis.first_full_window(self.success, level)
        return None if last is None else last + 1

    def first_success(self):
        hit = np.nonzero(self.outcomes == 1)[0]
        return int(hit[0] + 1) if hit.size else None


def train_in_context(agent: Agent, expert: Expert, target: int, context: np.ndarray,
                     attempts: int) -> Training:
    """Train ``expert`` ``attempts`` times in one context with the agent's own rule: the
    step loop's TD learning, the last step rewarded (+1 the target, -1 an obstacle, -0.5 a
    time-out), and its noise state d updated with the outcome."""
    record = ContextRecord()
    outcomes = np.empty(attempts, np.int8)
    for i in range(attempts):
        attempt = agent.act(expert, context, learn=True)
        gm = int(attempt.touched == target)
        agent.learn_last_step(expert, attempt, gm, learn=True)
        agent.update_expert_selector(record, expert, gm, trained=True)
        outcomes[i] = (1 if gm else -1 if attempt.touched >= FIRST_OBSTACLE_ID
                       else 0 if attempt.touched == NO_CONTACT else 2)
    return Training(outcomes)


COPY_NOISE = {"inherit": True, "reset": False}


def copy_of(agent: Agent, source: Expert, noise: str = "inherit") -> Expert:
    """A new expert starting from ``source`` as a split hands it over (actor, critic, and
    the noise state d unless ``noise`` is "reset")."""
    expert = Expert(source.arm, -1)
    expert.copy_policy_from(source, with_noise=COPY_NOISE[noise])
    return expert


def capacity(scene: Scene, target: int, arm: int, seed: int, attempts: int,
             parent_attempts: int, config: Config | None = None, noise: str = "inherit") -> dict:
    """For each own-box combination of ``target`` (the other boxes absent): training from
    scratch, from a copy of the no-box expert, and (two boxes) from a copy of each one-box
    expert. Returns {combination: {"scratch": Training, "none": Training, "<combo>": ...}}."""
    config = config or Config()
    agent = Agent(config, np.random.default_rng([seed, target, 7]), scene, compiled.ENGINE)
    bits = {own: context_of(target, own, 0) for own in COMBOS}
    base = Expert(arm, -1)
    base_training = train_in_context(agent, base, target, bits[(0, 0, 0)], parent_attempts)
    singles = {}
    out = {(0, 0, 0): {"scratch": base_training}}
    for own in COMBOS[1:]:
        rows = {"scratch": train_in_context(agent, Expert(arm, -1), target, bits[own], attempts),
                "none": train_in_context(agent, copy_of(agent, base, noise), target, bits[own],
                                         attempts)}
        if sum(own) == 1:
            singles[own] = copy_of(agent, base)
            train_in_context(agent, singles[own], target, bits[own], parent_attempts)
        out[own] = rows
    for own in COMBOS[1:]:
        if sum(own) == 2:
            for single, expert in singles.items():
                if all(o >= s for o, s in zip(own, single)):
                    out[own][combination_name(single)] = train_in_context(
                        agent, copy_of(agent, expert, noise), target, bits[own], attempts)
    return out


def reaching_arms(scene: Scene, target: int) -> list[int]:
    """The arms that touch ``target`` in the empty context (reachability's flood fill)."""
    empty = context_of(target, (0, 0, 0), 0)
    return [a for a, arm in enumerate(kin.ARMS) if flood_fill(scene, arm, empty, stop_at=target).reachable(target)]


def tested_capacity(scene: Scene, target: int, seed: int, attempts: int, parent_attempts: int,
                    tests: int = 40, config: Config | None = None) -> dict:
    """What C-GRAIL's own mechanisms could reach in each own-box combination, per arm: the
    no-box expert trained from scratch, each one-box context from a copy of it (a split),
    each two-box context from the best of those experts in a test of ``tests`` attempts
    there (the transfer test). Returns {arm: {combination: (Training, start, its test)}}."""
    config = config or Config()
    agent = Agent(config, np.random.default_rng([seed, 17, target]), scene, compiled.ENGINE)
    bits = {own: context_of(target, own, 0) for own in COMBOS}
    out = {}
    for arm in reaching_arms(scene, target):
        base = Expert(arm, -1)
        rows = {(0, 0, 0): (train_in_context(agent, base, target, bits[(0, 0, 0)], parent_attempts),
                            "scratch", None)}
        experts = {"none": base}
        for own in COMBOS[1:4]:
            expert = copy_of(agent, base)
            rows[own] = (train_in_context(agent, expert, target, bits[own], parent_attempts), "none", None)
            experts[combination_name(own)] = expert
        for own in COMBOS[4:7]:
            scores = {name: np.mean([agent.act(e, bits[own], learn=False).touched == target
                                     for _ in range(tests)]) for name, e in experts.items()}
            best = max(scores, key=scores.get)
            rows[own] = (train_in_context(agent, copy_of(agent, experts[best]), target, bits[own],
                                          attempts), best, float(scores[best]))
        out[arm] = rows
    return out


def tested_capacity_table(results: list, attempts: int) -> list[str]:
    """Markdown: per combination, each arm's final success per seed (its start; the start's
    tested success for two-box contexts)."""
    arms = sorted({arm for per_seed in results for arm in per_seed})
    lines = ["| own boxes present | " + " | ".join(f"{kin.ARMS[a]} arm" for a in arms) + " |",
             "|---|" + "---|" * len(arms)]
    for own in COMBOS[:7]:
        cells = []
        for arm in arms:
            runs = [per_seed[arm][own] for per_seed in results]
            cells.append(", ".join(f"{t.final_success():.0%}" + (f" ({start} {test:.0%})" if test is not None else "")
                                   for t, start, test in runs))
        lines.append(f"| {combination_name(own)} | " + " | ".join(cells) + " |")
    lines += ["", f"(Final success = the last 200 attempts, one number per seed; the no-box and "
              f"one-box experts trained {attempts} attempts, the two-box ones from the named start, "
              "whose success in 40 test attempts there is in brackets.)"]
    return lines


def capacity_table(results: dict, attempts: int) -> list[str]:
    """Markdown: per combination and start, final success [first success; attempts to 80%]
    over seeds."""
    starts = ["scratch", "none", "left", "middle", "right"]
    lines = ["| own boxes present | " + " | ".join(
        f"from {s}" if s == "scratch" else f"copy of the {s} expert" for s in starts) + " |",
        "|---|" + "---|" * len(starts)]
    for own in COMBOS[1:]:
        cells = []
        for start in starts:
            runs = [per_seed[own][start] for per_seed in results if start in per_seed[own]]
            if not runs:
                cells.append("")
                continue
            finals = ", ".join(f"{r.final_success():.0%}" for r in runs)
            reach = [r.attempts_to(0.8) for r in runs]
            reach = ", ".join("-" if a is None else str(a) for a in reach)
            cells.append(f"{finals} [80% at {reach}]")
        lines.append(f"| {combination_name(own)} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"(Final success = the last 200 of {attempts} attempts, one number per seed; "
                 "[80% at ...] the attempt at which 50 in a row first succeed 80%, - never.)")
    return lines


def paths_figure(scene: Scene, target: int, seed: int, path: str, attempts: int = 2000,
                 shown: int = 15) -> str:
    """Where the experts of one arm go: the scoop's paths of the no-box expert and of each
    one-box expert trained from its copy, seen from the front (y, z) and from above (y, x),
    with the target's boxes. It shows the routes a split hands on (docs/diagnosis.md)."""
    plt = plots.pyplot()
    arm = reaching_arms(scene, target)[0]
    agent = Agent(Config(), np.random.default_rng([seed, target, 7]), scene, compiled.ENGINE)
    none = context_of(target, (0, 0, 0), 0)
    experts = {"no box": Expert(arm, -1)}
    train_in_context(agent, experts["no box"], target, none, attempts)
    for own in COMBOS[1:4]:
        expert = copy_of(agent, experts["no box"])
        train_in_context(agent, expert, target, context_of(target, own, 0), attempts)
        experts[f"{combination_name(own)} box"] = expert
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    colours = dict(zip(experts, ("black", "tab:pink", "gold", "0.6")))   # no goal's, no system's
    c, r = scene.target_centres[target], scene.target_radius
    for name, expert in experts.items():
        for k in range(shown):
            q = agent.act(expert, none, learn=False).q_trajectory
            p = np.array([kin.scoop_point(kin.ARMS[arm], qi) for qi in q])
            for ax, (i, j) in zip(axes, ((1, 2), (1, 0))):
                ax.plot(p[:, i], p[:, j], color=colours[name], lw=0.6, alpha=0.6,
                        label=(f"trained with {name}" if name == "no box" else
                               f"trained with the {name} present") if k == 0 and ax is axes[0] else None)
    for ax, (i, j), labels in zip(axes, ((1, 2), (1, 0)), (("y (m)", "z (m)"), ("y (m)", "x (m)"))):
        for side in range(3):
            lo, hi = scene.box_lo[3 * target + side], scene.box_hi[3 * target + side]
            ax.add_patch(plt.Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False,
                                       ec="saddlebrown"))
            ax.text(0.5 * (lo[i] + hi[i]), 0.5 * (lo[j] + hi[j]), "LMR"[side], color="saddlebrown")
        ax.add_patch(plt.Circle((c[i], c[j]), r, fill=False, ec=GOAL_COLOURS[target]))
        ax.set_xlim(c[1] - 0.15, c[1] + 0.15)
        ax.set_ylim(c[j] - (0.2 if j == 2 else 0.05), c[j] + (0.1 if j == 2 else 0.3))
        ax.set_aspect("equal")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
    axes[0].set_title("seen from the front")
    axes[1].set_title("seen from above")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"goal {target + 1} ({TARGET_NAMES[target]}), {kin.ARMS[arm]} arm: 15 attempts of each "
                 "expert, no box present")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- the runs' logs
def own_combo(context: str, target: int) -> tuple:
    return tuple(int(b) for b in context[3 * target:3 * target + 3])


def context_diagnosis(run: dict, target: int) -> dict:
    """Per own-box combination of ``target``, from one run's log: attention, success,
    exploration, Q while failing, transfers."""
    combos = [own_combo(c, target) for c in run["context"]]
    selected = run["target"] == target
    trials = run["trial"].size
    late = run["trial"] > 0.9 * trials
    out = {}
    for own in COMBOS:
        here = np.array([c == own for c in combos])
        mine = here & selected
        gm = run["gm"][mine]
        failing = mine & (run["prior"] < 0.4)
        first = np.nonzero(gm)[0]
        tried = mine & run["transfer_attempted"]
        superseded = [src.count(":") < phi.count(":")
                      for src, phi, t in zip(run["transfer_from"], run["phi_g"], tried) if t]
        out[own] = {
            "trials": int(here.sum()), "attempts": int(mine.sum()),
            "selection_rate": float(mine.sum() / max(1, here.sum())),
            "success": float(gm.mean()) if gm.size else None,
            "late_success": float(run["gm"][mine & late].mean()) if (mine & late).any() else None,
            "attempts_to_first_success": int(first[0] + 1) if first.size else None,
            "q_failing": float(np.median(run["motivation"][failing])) if failing.any() else None,
            "q_all": float(np.median(run["motivation"][mine])) if mine.any() else None,
            "transfer_attempts": int(tried.sum()),
            "transfer_success": float(run["gm"][tried].mean()) if tried.any() else None,
            "copies": int((mine & run["transfer_done"]).sum()),
            "superseded_sources": int(sum(superseded)),
        }
    return out


def held_out_by_combo(run: dict, target: int) -> dict:
    final = run["final"]["final_evaluation"]
    for t, goal in zip(final["targets"], final["goals"]):
        if t == target:
            return {tuple(int(b) for b in k): (n, w) for k, (n, w) in goal["by_own_boxes"].items()}
    return {}


def runs_table(out: str, system: str, seeds, target: int) -> list[str]:
    """Markdown: per own-box combination of ``target``, pooled over ``seeds``."""
    runs = [load_run(out, system, seed) for seed in seeds]
    per = [context_diagnosis(r, target) for r in runs]
    held = [held_out_by_combo(r, target) for r in runs]
    lines = ["| own boxes | held-out | training, last 10% | attempts (selected / met) | "
             "first success after | median Q while chi < 0.4 (all) | transfer attempts "
             "(success) | copies | superseded sources |",
             "|---|---|---|---|---|---|---|---|---|"]

    def pooled(key):
        vals = [p[own][key] for p in per if p[own][key] is not None]
        return vals

    for own in COMBOS:
        n = sum(h.get(own, (0, 0))[0] for h in held)
        w = sum(h.get(own, (0, 0))[1] for h in held)
        late = pooled("late_success")
        firsts = [p[own]["attempts_to_first_success"] for p in per]
        q_f, q_a = pooled("q_failing"), pooled("q_all")
        ta = sum(p[own]["transfer_attempts"] for p in per)
        ts = [p[own]["transfer_success"] * p[own]["transfer_attempts"] for p in per
              if p[own]["transfer_success"] is not None]
        lines.append(
            f"| {combination_name(own)} | {w / n:.0%} ({n}) | " if n else f"| {combination_name(own)} | - | ")
        lines[-1] += (f"{np.mean(late):.0%} | " if late else "- | ")
        lines[-1] += (f"{sum(p[own]['attempts'] for p in per)} / {sum(p[own]['trials'] for p in per)} | ")
        lines[-1] += ", ".join("never" if f is None else str(f) for f in firsts) + " | "
        lines[-1] += (f"{np.median(q_f):.3f} ({np.median(q_a):.3f}) | " if q_f else
                      (f"- ({np.median(q_a):.3f}) | " if q_a else "- | "))
        lines[-1] += f"{ta} ({sum(ts) / ta:.0%}) | " if ta else "0 | "
        lines[-1] += f"{sum(p[own]['copies'] for p in per)} | {sum(p[own]['superseded_sources'] for p in per)} |"
    return lines


def contexts_figure(folder: str, path: str) -> str:
    """Held-out success per goal and own-box combination, one bar per system of a results
    folder (read from its summary.json), pooled over seeds."""
    import json

    plt = plots.pyplot()

    with open(f"{folder}/summary.json") as f:
        systems = json.load(f)["systems"]
    keys = ["".join(map(str, own)) for own in COMBOS]
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    width = 0.8 / len(systems)
    for k, (system, summary) in enumerate(systems.items()):
        for t, (ax, goal) in enumerate(zip(axes, summary["goals"].values())):
            by = goal["held_out_final"]["by_own_boxes"]
            values = [by[key]["success"] if key in by else np.nan for key in keys]
            ax.bar(np.arange(len(keys)) + (k - (len(systems) - 1) / 2) * width, values, width,
                   label=SYSTEM_TITLES[system], color=SYSTEM_COLOURS[system])
            ax.set_title(f"goal {t + 1} ({TARGET_NAMES[t]})", fontsize=9)
            ax.set_ylabel("held-out success")
            ax.set_ylim(0, 1.05)
            ax.axhline(0.9, color="grey", lw=0.6, ls="--")
    axes[0].legend(fontsize=8, loc="lower left", ncol=len(systems))
    scene = os.path.basename(os.path.normpath(folder))
    fig.suptitle(f"Held-out success by the goal's own boxes present, {scene} scene (final "
                 "agents, pooled over seeds; dashed: 90%)", fontsize=10)
    axes[-1].set_xticks(np.arange(len(keys)), [boxes_in_words(own) for own in COMBOS],
                        rotation=20, fontsize=8)
    axes[-1].set_xlabel("the goal's own boxes")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- command line
def goal_targets(parser: argparse.ArgumentParser, goals: str) -> list[int]:
    """The targets of the paper's goal numbers "1,3" (0-based target indices), or exit 2."""
    try:
        numbers = [int(x) for x in goals.split(",")]
    except ValueError:
        numbers = []
    if not numbers or not all(1 <= g <= N_TARGETS for g in numbers):
        parser.error(f"--goals {goals!r}: give goal numbers 1-3 separated by commas (1 left, "
                     "2 centre, 3 right)")
    return [g - 1 for g in numbers]


def input_problem(args) -> str | None:
    """What is wrong with the command's input, checked before anything is computed (None:
    nothing): a count below 1, a negative seed, an output file whose folder is missing, a
    folder that is not a finished results folder with its logs (or, for ``figure``, its
    summary.json), a system it does not hold."""
    for name in ("seeds", "attempts", "parent_attempts"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            return f"--{name.replace('_', '-')} must be a positive count, got {value}"
    if getattr(args, "seed", 0) < 0:
        return f"--seed must be 0 or more (numpy's seeds are), got {args.seed}"
    out = getattr(args, "out", None)
    if out:
        folder = os.path.dirname(os.path.abspath(out))
        if os.path.isdir(out) or not os.path.isdir(folder):
            return (f"--out {out}: " + ("a folder; name a file in it" if os.path.isdir(out)
                                        else f"the folder {os.path.dirname(out) or '.'} does not exist"))
    if args.command == "figure":
        if not os.path.isdir(args.folder):
            return f"{args.folder} is not a folder (a results folder of run_paper.py)"
        if not os.path.isfile(os.path.join(args.folder, "summary.json")):
            return (f"{args.folder} holds no summary.json (a finished results folder has one; "
                    f"write it with python -m harness.plots results {args.folder})")
    if args.command == "runs":
        problem = plots.results_problem(args.folder)
        if problem:
            return problem
        held = Experiment.load(args.folder).systems
        if args.system not in held:
            return f"--system {args.system}: {args.folder} holds {', '.join(held)}"
    return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness.diagnosis", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    cap = sub.add_parser("capacity", help="train single experts in fixed contexts")
    cap.add_argument("--scene", default=MAIN_SCENE, choices=tuple(SCENES))
    cap.add_argument("--goals", default="1,2,3", help="the paper's goal numbers: 1 (left), "
                     "2 (centre), 3 (right)")
    cap.add_argument("--seeds", type=int, default=2)
    cap.add_argument("--attempts", type=int, default=2000)
    cap.add_argument("--parent-attempts", type=int, default=2000)
    cap.add_argument("--copy-noise", choices=tuple(COPY_NOISE), default="inherit",
                     help="a copy's noise state d: the source's, or reset to 0")
    cap.add_argument("--tested", action="store_true", help="per arm, two-box contexts from the "
                     "best tested start (what splits and the transfer test can reach)")
    cap.add_argument("--out")
    paths = sub.add_parser("paths", help="draw where the experts of one arm go")
    paths.add_argument("--scene", default=MAIN_SCENE, choices=tuple(SCENES))
    paths.add_argument("--goal", type=int, default=1, choices=(1, 2, 3),
                       help="the paper's goal number: 1 (left), 2 (centre), 3 (right)")
    paths.add_argument("--seed", type=int, default=0)
    paths.add_argument("--out", required=True)
    figure = sub.add_parser("figure", help="per-context held-out bars of a folder's systems")
    figure.add_argument("folder")
    figure.add_argument("--out", required=True)
    runs = sub.add_parser("runs", help="read a results folder's logs")
    runs.add_argument("folder")
    runs.add_argument("--system", default="c_grail")
    runs.add_argument("--out")
    args = p.parse_args(argv)
    problem = input_problem(args)
    if problem:
        print(f"python -m harness.diagnosis {args.command}: error: {problem}", file=sys.stderr)
        return 2
    lines: list[str] = []
    if args.command == "figure":
        print(contexts_figure(args.folder, args.out))
        return 0
    if args.command == "paths":
        print(paths_figure(Scene(SceneConfig.preset(args.scene)), args.goal - 1, args.seed, args.out))
        return 0
    if args.command == "capacity":
        scene = Scene(SceneConfig.preset(args.scene))
        config = Config()
        for t in goal_targets(p, args.goals):
            if args.tested:
                results = [tested_capacity(scene, t, seed, args.attempts, args.parent_attempts,
                                           config=config) for seed in range(args.seeds)]
                lines += [f"## Goal {t + 1} ({TARGET_NAMES[t]})", ""]
                lines += tested_capacity_table(results, args.attempts) + [""]
                continue
            arm = 0 if scene.target_centres[t, 1] <= 0 else 1
            results = [capacity(scene, t, arm, seed, args.attempts, args.parent_attempts, config,
                                args.copy_noise)
                       for seed in range(args.seeds)]
            lines += [f"## Goal {t + 1} ({TARGET_NAMES[t]}), {kin.ARMS[arm]} arm", ""]
            lines += capacity_table(results, args.attempts) + [""]
    else:
        exp = Experiment.load(args.folder)
        for t in range(3):
            lines += [f"## Goal {t + 1} ({TARGET_NAMES[t]}), {args.system}, seeds {list(exp.seeds)}", ""]
            lines += runs_table(args.folder, args.system, exp.seeds, t) + [""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
