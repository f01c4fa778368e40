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

``python diagnosis.py capacity --scene pie`` trains the single experts;
``python diagnosis.py runs RESULTS_DIR`` reads a results folder's C-GRAIL logs; both print
markdown tables (``--out FILE`` writes them). Harness code: nothing here is part of the
agent.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

import kinematics as kin
from cgrail import Agent, Config, ContextRecord
from experiment import Experiment, load_run
from expert import Expert
from reachability import combination_name, combinations, context_of
from scene import FIRST_OBSTACLE_ID, NO_CONTACT, SCENES, TARGET_NAMES, Scene, SceneConfig

COMBOS = combinations()              # the 8 own-box combinations, fewest boxes first
WINDOW = 50                          # attempts of the moving success rate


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
        """First attempt at which the last WINDOW attempts succeed >= level (None: never)."""
        s = self.success
        if s.size < WINDOW:
            return None
        moving = np.convolve(s, np.ones(WINDOW), "valid") / WINDOW
        hit = np.nonzero(moving >= level)[0]
        return int(hit[0] + WINDOW) if hit.size else None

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
    agent = Agent(config, np.random.default_rng([seed, target, 7]), scene)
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


# --------------------------------------------------------------------------- command line
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    cap = sub.add_parser("capacity", help="train single experts in fixed contexts")
    cap.add_argument("--scene", default="pie", choices=tuple(SCENES))
    cap.add_argument("--targets", default="0,1,2")
    cap.add_argument("--seeds", type=int, default=2)
    cap.add_argument("--attempts", type=int, default=2000)
    cap.add_argument("--parent-attempts", type=int, default=2000)
    cap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                     help="a Config field for the experts (numbers only)")
    cap.add_argument("--copy-noise", choices=tuple(COPY_NOISE), default="inherit",
                     help="a copy's noise state d: the source's, or reset to 0")
    cap.add_argument("--out")
    runs = sub.add_parser("runs", help="read a results folder's logs")
    runs.add_argument("folder")
    runs.add_argument("--system", default="c_grail")
    runs.add_argument("--out")
    args = p.parse_args(argv)
    lines: list[str] = []
    if args.command == "capacity":
        scene = Scene(SceneConfig.preset(args.scene))
        config = Config(**{k: float(v) for k, v in (s.split("=", 1) for s in args.set)})
        for t in (int(x) for x in args.targets.split(",")):
            arm = 0 if scene.target_centres[t, 1] <= 0 else 1
            results = [capacity(scene, t, arm, seed, args.attempts, args.parent_attempts, config,
                                args.copy_noise)
                       for seed in range(args.seeds)]
            lines += [f"## Target {t + 1} ({TARGET_NAMES[t]}), {kin.ARMS[arm]} arm", ""]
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
