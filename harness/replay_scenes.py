"""What a replay shows when it is to show the paper's phenomenon (issue 35), for replay.py:

* **a comparison** (``--systems bandit,c_grail``): the final agents of two or more systems of
  a results folder in the same drawn contexts, chosen where their held-out outcomes differ
  (each system's attempt in a context draws the same exploration noise);
* **stages** (``--at 1000,5000,50000``): one run's agent as it was after those trials, in the
  same contexts, its states rebuilt by rerunning the seed (checked against final.json where
  the rerun reaches the run's end, and said so where it stops earlier);
* **a split** (``--split GOAL``): the first trial at which the smart context detector added
  a box to goal GOAL's context, read from the rerun's log, and the split's context replayed
  with the parent context's expert (the agent just before that trial) and with the new
  context's expert (the agent at the last stage).

Each returns :class:`ReplayedTrial` s labelled with their system, stage and note, and
the lines the legend prints above them. Harness code: it only reads the agent (learning off).
"""
from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass

import numpy as np

import kinematics as kin
from cgrail import CM, GM, SYSTEM_TITLES
from harness import experiment as ex
from harness import reachability
from harness.analysis import PAPER_GOAL_NAMES
from harness.experiment import ResultsError
from scene import N_TARGETS
CANDIDATES_PER_GOAL = 60       # contexts drawn per goal for a comparison, before the choice
SNAPSHOT_EVERY = 500           # a rerun keeps its state this often (a split's "before")


@dataclass
class ReplayedTrial:
    goal_target: int
    phi: np.ndarray           # the trial's contextual features (which boxes are present)
    arm: int
    outcome: str
    touched: int
    q_trajectory: np.ndarray
    system: str = ""          # what the legend names beside the trial (harness/replay_scenes.py)
    stage: str = ""           # "after 5,000 trials"
    note: str = ""            # "before the split at trial 1,234: the parent context's expert"
    detail: str = ""          # said in the caption only (the held-out rate in final.json)

    def caption(self) -> str:
        """The trial as the on-screen caption says it while it plays: system, stage, goal,
        boxes in words, arm, outcome."""
        return " \u00b7 ".join(part for part in (self.system, self.stage, self.label()) if part)

    def label(self) -> str:
        """The trial in words: its goal and that goal's own boxes present, then each other
        goal's boxes present, the arm and the outcome."""
        t = self.goal_target
        boxes = [tuple(int(b) for b in self.phi[3 * g:3 * g + 3]) for g in range(N_TARGETS)]
        others = [f"goal {g + 1}: {reachability.boxes_in_words(boxes[g])}"
                  for g in range(N_TARGETS) if g != t and any(boxes[g])]
        return (f"{goal_name(t)}, {reachability.boxes_in_words(boxes[t])}; "
                f"{'; '.join(others) or 'no other box'}; {kin.ARMS[self.arm]} arm: {self.outcome}")


class ReplayInputError(ResultsError):
    """An option naming what the run does not hold (a stage past its end, a split that never
    happened): exit 2 with the message."""


def box_name(k: int) -> str:
    """Obstacle ``k`` (0-8) in words: "the middle box of goal 1"."""
    return f"{reachability.SIDES[k % 3]} box of goal {k // 3 + 1}"


def system_name(system: str) -> str:
    return SYSTEM_TITLES.get(system, system)


def goal_name(target: int) -> str:
    """A goal as the paper numbers it: "goal 1 (left)"."""
    return PAPER_GOAL_NAMES[target]


# --------------------------------------------------------------------------- parsing
def parse_stages(text: str) -> list[int]:
    """``--at 1000,5000,50000``: positive trial counts, ascending, each once."""
    stages = []
    for part in text.split(","):
        part = part.strip().replace("_", "")
        try:
            value = int(part)
        except ValueError:
            raise ReplayInputError(f"--at {text}: {part!r} is not a trial count (write "
                                   "trial counts after which to replay, e.g. 1000,5000,50000)") from None
        if value < 1:
            raise ReplayInputError(f"--at {text}: {value} is not a positive trial count (a "
                                   "stage is the agent after that many trials, 1 or more)")
        stages.append(value)
    if len(set(stages)) != len(stages):
        raise ReplayInputError(f"--at {text}: a stage given more than once")
    return sorted(stages)


def parse_systems(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if len(names) < 2 or len(set(names)) != len(names):
        raise ReplayInputError(f"--systems {text}: name two or more different systems "
                               f"(e.g. bandit,c_grail)")
    return names


def check_stages(stages: list[int], trials: int) -> None:
    beyond = [s for s in stages if s > trials]
    if beyond:
        raise ReplayInputError(f"--at {beyond[0]:,}: beyond the run's {trials:,} trials (a "
                               f"stage is 1 to {trials:,})")


def check_split(folder: str, system: str, seed: int, goal: int) -> None:
    """ReplayInputError unless goal ``goal`` (1-3, the paper's numbering) ever split in the
    run: its final.json's ucf for that goal names the boxes added."""
    if goal not in range(1, N_TARGETS + 1):
        raise ReplayInputError(f"--split {goal}: a goal is 1, 2 or 3 (left, centre, right)")
    path = ex.final_path(folder, system, seed)
    final, goals = ex.read_json_or_refuse(path), None
    if isinstance(final, dict):
        goals = final.get("goals")
    if not isinstance(goals, list) or not all(
            isinstance(g, dict) and type(g.get("target")) is int and isinstance(g.get("ucf"), list)
            for g in goals):
        raise ResultsError(f"{path}: its goals are not a list of goal summaries (each with an "
                           "integer target and a list ucf)")
    summary = next((g for g in goals if g["target"] == goal - 1), None)
    if summary is None:
        raise ReplayInputError(f"--split {goal}: {system} seed {seed} never discovered "
                               f"{goal_name(goal - 1)}, so it never split")
    if not summary["ucf"]:
        raise ReplayInputError(f"--split {goal}: {goal_name(goal - 1)} never split in {system} "
                               f"seed {seed} (its context stays blank"
                               + (": the Bandit detects no context)" if system == "bandit" else ")"))


# --------------------------------------------------------------------------- agents
def rerun(folder: str, system: str, seed: int, until: int, split_target: int | None = None,
          keep: tuple = ()) -> dict:
    """Rerun a run's seed deterministically on the experiment's engine (as
    ``experiment.fresh_state`` starts it) to trial ``until``, keeping the agent after each
    trial of ``keep``; with ``split_target``, also the trial at which that goal first split
    and the agent just before it, the rerun going on to that trial if ``until`` comes first.
    Where the rerun reaches the run's end it is checked against final.json (the trial, the
    log's sha256, the goals' summaries); ResultsError if it differs.

    Returns {"agents": {trial: agent}, "checked": bool, "split": {...} or None, "trials":
    the run's length}."""
    exp = ex.Experiment.load(folder)
    agent = ex.fresh_state(exp, system, seed)["agent"]
    log, agents, split, snapshot = [], {}, None, None
    while agent.trial < exp.trials and (agent.trial < until or
                                        (split_target is not None and split is None)):
        if split_target is not None and split is None and agent.trial % SNAPSHOT_EVERY == 0:
            snapshot = copy.deepcopy(agent)
        record = agent.run_trial()
        log.append(ex.log_row(record))
        if agent.trial in keep:
            agents[agent.trial] = copy.deepcopy(agent)
        if (split is None and split_target is not None and record.feature_added >= 0
                and record.goal_target == split_target):
            before = snapshot                 # forward to the trial before the split
            while before.trial < agent.trial - 1:
                before.run_trial()
            split = {"trial": agent.trial, "feature": record.feature_added,
                     "phi": np.array([int(c) for c in record.context], np.uint8), "before": before,
                     "hit_px": record.hit_px}
    if split_target is not None and split is None:
        raise ReplayInputError(f"--split {split_target + 1}: {goal_name(split_target)} never "
                               f"split in {system} seed {seed} within its {exp.trials:,} trials")
    checked = agent.trial == exp.trials
    if checked:
        final = ex.read_json_or_refuse(ex.final_path(folder, system, seed))
        held = {"trial": agent.trial, "log_sha256": hashlib.sha256(ex.log_text(log)).hexdigest(),
                "goals": ex.goal_summaries(agent)}
        found = ex.first_difference(held, {"trial": exp.trials, "log_sha256": final.get("log_sha256"),
                                           "goals": final.get("goals")})
        if found:
            raise ResultsError(f"{system} seed {seed}: the rerun differs from "
                               f"{ex.final_path(folder, system, seed)} in "
                               + ex.difference_text(found, "rerun", "final.json"))
        agents.setdefault(agent.trial, agent)
    return {"agents": agents, "checked": checked, "split": split, "trials": exp.trials}


def attempt(agent, target: int, phi: np.ndarray, noise_seed, expert=None):
    """One held-out attempt (learning off, the agent untouched) at goal ``target`` in context
    ``phi``, with the expert the selector values most (or ``expert``), the exploration noise
    from ``noise_seed``: a ReplayedTrial, or None if the agent does not know that goal."""
    goal = next((g for g in agent.known_goals if g.target == target), None)
    if goal is None:
        return None
    rng = np.random.default_rng(noise_seed)
    acting = expert or agent.best_expert(goal, phi, rng)
    done = agent.act(acting, phi, learn=False, rng=rng)
    gm = GM(agent.camera_event(done), goal.goal_map)
    return ReplayedTrial(target, phi.copy(), done.arm, outcome_words(done.label(gm)),
                         done.touched, done.q_trajectory)


def outcome_words(label: str) -> str:
    """A log's outcome label in words: "stopped by the left box of goal 1", ..."""
    kind, _, k = label.partition(":")
    if kind == "goal":
        return "goal reached"
    if kind == "obstacle":
        return f"stopped by the {box_name(int(k))}"
    if kind == "target":
        return f"touched {goal_name(int(k))}'s sphere instead"
    return "no contact before the trial's time ran out" if kind == "timeout" else label


def _context_words(goal, phi) -> str:
    """A goal's context as the agent sees it (its ucf's boxes, in words)."""
    if not goal.ucf:
        return "one context for every box (blank)"
    bits = dict(CM(phi, goal.ucf))
    return ", ".join(f"{box_name(k)} {'present' if bits[k] else 'absent'}"
                     for k in goal.ucf)


# --------------------------------------------------------------------------- the three scenes
def comparison(agents: dict, replay_seed: int, per_goal: int, final_rates: dict) -> tuple:
    """The systems' final agents ({system: agent}) in the same contexts, chosen where their
    held-out outcomes differ: per goal ``CANDIDATES_PER_GOAL`` contexts drawn from
    ``replay_seed``, each system's attempt with the same noise, and the first ``per_goal``
    whose outcomes differ (those where the first system fails first). Returns (trials, the
    legend's header lines)."""
    systems = list(agents)
    first = agents[systems[0]]
    rng = np.random.default_rng(replay_seed)
    targets = sorted(set.intersection(*({g.target for g in a.known_goals} for a in agents.values())))
    trials, drawn, differ, per_target = [], 0, 0, []
    for target in targets:
        chosen = []
        for k in range(CANDIDATES_PER_GOAL):
            phi = first.scene.sample_context(rng)
            drawn += 1
            shown = {s: attempt(a, target, phi, [replay_seed, target, k]) for s, a in agents.items()}
            outcomes = [t.outcome == "goal reached" for t in shown.values()]
            if len(set(outcomes)) > 1:
                differ += 1
                chosen.append((outcomes[0], k, shown))
        per_target.append(f"goal {target + 1}: {len(chosen)}")
        chosen.sort(key=lambda c: (c[0], c[1]))             # the first system failing first
        for _, _, shown in chosen[:per_goal]:
            for system, trial in shown.items():
                trial.system = system_name(system)
                trial.detail = held_out_rate(final_rates.get(system, {}), target, trial.phi)
                trials.append(trial)
    header = [f"{' vs '.join(system_name(s) for s in systems)}: their final agents, one after "
              "the other in the same contexts (learning off, the same noise)",
              f"contexts chosen where their held-out outcomes differ: {differ} of {drawn} drawn "
              f"({CANDIDATES_PER_GOAL} per goal; {', '.join(per_target)}), showing up to "
              f"{per_goal} per goal, {len(trials) // len(systems)} in all"]
    return trials, header


def stages(run: dict, system: str, stages_at: list[int], replay_seed: int, per_goal: int,
           rates: dict | None = None) -> tuple:
    """The run's agent after each stage's trials in the same contexts (``per_goal`` drawn
    per goal the last stage knows, from ``replay_seed``), the stages of a context one after
    the other. Returns (trials, header lines)."""
    agents = [(s, run["agents"][s]) for s in stages_at]
    last = agents[-1][1]
    rng = np.random.default_rng(replay_seed)
    contexts = [(g.target, last.scene.sample_context(rng), k)
                for g in sorted(last.known_goals, key=lambda g: g.target) for k in range(per_goal)]
    trials = []
    for target, phi, k in contexts:
        for at, agent in agents:
            trial = attempt(agent, target, phi, [replay_seed, target, k])
            if trial is None:
                continue                      # that goal not yet discovered at that stage
            trial.system, trial.stage = system_name(system), stage_words(at, run)
            if at == run["trials"]:
                trial.detail = held_out_rate(rates or {}, target, phi)
            trials.append(trial)
    return trials, [f"{system_name(system)}: the same agent after "
                    f"{', '.join(f'{s:,}' for s in stages_at)} trials, in the same contexts "
                    "(learning off, the same noise)", checked_words(stages_at, run)]


def stage_words(at: int, run: dict) -> str:
    end = " (the run's end)" if at == run["trials"] else ""
    return f"after {at:,} trials{end}"


def checked_words(stages_at: list[int], run: dict) -> str:
    if run["checked"]:
        early = [s for s in stages_at if s < run["trials"]]
        return ("states rebuilt by rerunning the seed; the run's end checked against final.json"
                + (" (the earlier stages are on that same checked rerun)" if early else ""))
    return (f"states rebuilt by rerunning the seed to trial {max(stages_at):,}, before the "
            f"run's end ({run['trials']:,}): not checked against final.json")


def held_out_rate(rates: dict, target: int, phi) -> str:
    """What final.json says of the goal's held-out attempts with the boxes of ``phi``."""
    own = "".join(str(int(b)) for b in phi[3 * target:3 * target + 3])
    n, wins = rates.get(target, {}).get(own, (0, 0))
    return (f"final.json: {wins} of {n} of the final agent's held-out attempts at this goal "
            "with these boxes of the goal reached it") if n else ""


def split(run: dict, system: str, target: int, after_at: int, replay_seed: int,
          rates: dict | None = None) -> tuple:
    """The first split of goal ``target``: its trial's context replayed with the parent
    context's expert (the agent before that trial) and with the new context's expert (the
    agent after ``after_at`` trials). Returns (trials, header lines)."""
    found = run["split"]
    if found["trial"] > after_at:
        raise ReplayInputError(f"--split {target + 1}: {goal_name(target)} first split at trial "
                               f"{found['trial']:,}, after the last stage ({after_at:,}): give "
                               "--at a stage after the split, to replay its new context's expert")
    phi, feature = found["phi"], found["feature"]
    box = box_name(feature)
    trials = []
    for label, agent in (("before", found["before"]), ("after", run["agents"][after_at])):
        goal = next(g for g in agent.known_goals if g.target == target)
        trial = attempt(agent, target, phi, [replay_seed, target, 1_000_000])
        trial.system = system_name(system)
        trial.stage = f"after {agent.trial:,} trials"
        trial.note = (f"{label} the split at trial {found['trial']:,}: "
                      + ("the parent context's expert" if label == "before" else
                         "the new context's expert")
                      + f" (its context: {_context_words(goal, phi)})")
        if label == "after" and agent.trial == run["trials"]:
            trial.detail = held_out_rate(rates or {}, target, phi)
        trials.append(trial)
    header = [f"the first split of {goal_name(target)}: at trial {found['trial']:,} the smart "
              f"context detector added the {box} to the goal's context, hit "
              f"{found['hit_px']:.1f} px from the goal; that trial's context replayed before and "
              "after"]
    return trials, header


def final_rates(folder: str, system: str, seed: int, agent) -> dict:
    """{target: {own boxes "010": (attempts, successes)}} of a run's final.json, its
    final_evaluation first verified against the final ``agent``'s, recomputed
    (experiment.verify_final_evaluation): what a caption says of it is what was measured."""
    final = ex.read_json_or_refuse(ex.final_path(folder, system, seed))
    evaluation = ex.verify_final_evaluation(folder, system, seed, final, agent)
    return {t: g["by_own_boxes"] for t, g in zip(evaluation["targets"], evaluation["goals"])}

