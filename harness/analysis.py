"""Numbers of the experiment: performance curves, summary.json and the paper comparison.

"Performance" is the paper's: the success rate of the attempts at a goal, in consecutive
windows of trials (a window without attempts keeps the previous value). Goals are reported
by their sphere (goal 1 = left, 2 = centre, 3 = right, as in the paper), whatever order the
agent discovered them in.
"""
from __future__ import annotations

import os
import sys

import numpy as np

from cgrail import SYSTEM_TITLES
from harness import ROOT
from harness import experiment as ex
from harness import reachability
from harness.experiment import Experiment, load_run
from scene import MAIN_SCENE, N_TARGETS, TARGET_NAMES

PAPER_GOAL_NAMES = [f"goal {t + 1} ({TARGET_NAMES[t]})" for t in range(N_TARGETS)]
LOCAL = [0, 1, 2]          # the three obstacles around goal 1 (the left target)

COMPETENT = 0.4            # the smart detector's competence threshold (Config's default)


def window_size(trials: int) -> int:
    return max(10, trials // 100)


def reading_trials(trials: int) -> np.ndarray:
    """The trials at which :func:`performance_curve` reads the performance: the end of each
    window of :func:`window_size` trials."""
    w = window_size(trials)
    return np.arange(1, int(np.ceil(trials / w)) + 1) * w


ATTEMPTS_WINDOW = 50       # attempts in the moving window of "performance"


def performance_curve(run: dict, target: int, trials: int, mask=None,
                      full_windows_only: bool = False) -> np.ndarray:
    """Success rate of the last 50 attempts at ``target``, read at the end of each window of
    trials (fewer attempts so far: their mean; none: 0). ``full_windows_only``: NaN until
    there are 50 (a figure's left edge, where a single success would read 100%)."""
    ends = reading_trials(trials)
    sel = run["target"] == target if mask is None else (run["target"] == target) & mask
    cs = np.concatenate([[0.0], np.cumsum(run["gm"][sel])])
    k = np.searchsorted(run["trial"][sel], ends, side="right")
    n = np.minimum(k, ATTEMPTS_WINDOW)
    curve = np.divide(cs[k] - cs[k - n], n, out=np.zeros(ends.size), where=n > 0)
    return np.where(n < ATTEMPTS_WINDOW, np.nan, curve) if full_windows_only else curve


def moving_mean(values: np.ndarray, n: int) -> np.ndarray:
    """At each position, the mean of the last ``n`` values (of all of them, at the start)."""
    sums = np.concatenate([[0.0], np.cumsum(values, dtype=float)])
    end = np.arange(1, values.size + 1)
    start = np.maximum(0, end - n)
    return (sums[end] - sums[start]) / (end - start)


def first_full_window(success: np.ndarray, level: float, n: int = ATTEMPTS_WINDOW):
    """Index of the last attempt of the first ``n`` in a row whose success rate is >= level
    (None: never, or fewer than ``n`` attempts)."""
    if success.size < n:
        return None
    hit = np.nonzero(np.convolve(success, np.ones(n), "valid") / n >= level)[0]
    return int(hit[0] + n - 1) if hit.size else None


def trials_to_reach(run: dict, target: int, threshold: float):
    """First trial at which the last 50 attempts at ``target`` succeed >= threshold."""
    sel = run["target"] == target
    last = first_full_window(run["gm"][sel], threshold)
    return None if last is None else int(run["trial"][sel][last])


def bootstrap_band(curves: np.ndarray, n: int = 1000, seed: int = 0):
    """Mean over seeds (rows) and its 95% bootstrap confidence band."""
    rng = np.random.default_rng(seed)
    k = curves.shape[0]
    means = curves[rng.integers(k, size=(n, k))].mean(axis=1)
    return curves.mean(0), np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def summarise(out: str, exp) -> dict:
    """Per system and goal: curves, trials to 0.9 / 0.95, final performance, contexts."""
    w = window_size(exp.trials)
    summary = {"trials": exp.trials, "seeds": list(exp.seeds), "window": w, "systems": {},
               "evaluation": {"every": exp.eval_every, "attempts_per_goal": exp.eval_trials,
                              "final_attempts_per_goal": exp.final_eval_trials}}
    for system in exp.systems:
        runs = [load_run(out, system, seed) for seed in exp.seeds]
        per_goal = {}
        for t in range(N_TARGETS):
            curves = np.array([performance_curve(r, t, exp.trials) for r in runs])
            mean, lo, hi = bootstrap_band(curves)
            full = ~np.isnan([performance_curve(r, t, exp.trials, full_windows_only=True)
                              for r in runs]).any(axis=0)
            tail = max(1, curves.shape[1] // 10)
            reach = {str(th): [trials_to_reach(r, t, th) for r in runs] for th in (0.9, 0.95)}
            goals = [[g for g in r["final"]["goals"] if g["target"] == t] for r in runs]
            per_goal[PAPER_GOAL_NAMES[t]] = {
                "performance_mean": mean.round(4).tolist(),
                # the first reading at which every seed has 50 attempts: figures start there
                "performance_full_from": int(np.argmax(full)) if full.any() else len(full),
                "performance_ci95": [lo.round(4).tolist(), hi.round(4).tolist()],
                "final_performance": float(curves[:, -tail:].mean()),
                "final_performance_per_seed": curves[:, -tail:].mean(1).round(4).tolist(),
                "trials_to_reach": reach,
                "contexts_per_seed": [g[0]["contexts"] if g else 0 for g in goals],
                "live_contexts_per_seed": [g[0].get("live_contexts", g[0]["contexts"]) if g else 0
                                           for g in goals],
                "experts_per_seed": [g[0]["experts"] if g else 0 for g in goals],
                "ucf_per_seed": [g[0]["ucf"] if g else [] for g in goals],
                "transfers_per_seed": [int(((r["target"] == t) & r["transfer_done"]).sum())
                                       for r in runs],
                "discovered_in": sum(bool(g) for g in goals),
                "context_discoveries": discoveries(runs, t),
                "split": split_effect(runs, t),
                "held_out_final": held_out_final(runs, t),
            }
        evaluation = [r["final"]["evaluation"] for r in runs]
        summary["systems"][system] = {
            "goals": per_goal,
            "mean_steps_per_trial": float(np.mean([r["steps"].mean() for r in runs])),
            "held_out": held_out_curves(evaluation),
        }
    return summary


def held_out_final(runs: list, target: int) -> dict | None:
    """The final agents' held-out evaluation of the goal of ``target``: the mean success
    over seeds with its 95% bootstrap interval, per seed, and pooled over seeds by the
    combination of the target's own boxes present (a goal never discovered scores 0)."""
    finals = [r["final"].get("final_evaluation") for r in runs]
    if not all(finals) or not finals[0]["trials_per_goal"]:
        return None
    per_seed, by_boxes = [], {}
    for final in finals:
        rates = dict(zip(final["targets"], final["goals"]))
        goal = rates.get(target)
        per_seed.append(goal["success"] if goal else 0.0)
        for combo, (n, wins) in (goal["by_own_boxes"] if goal else {}).items():
            tally = by_boxes.setdefault(combo, [0, 0])
            tally[0] += n
            tally[1] += wins
    mean, lo, hi = bootstrap_band(np.array(per_seed)[:, None])
    return {"trials_per_goal": finals[0]["trials_per_goal"], "mean": float(mean[0]),
            "ci95": [float(lo[0]), float(hi[0])], "per_seed": [round(v, 4) for v in per_seed],
            "by_own_boxes": {c: {"attempts": n, "success": round(w / n, 4)}
                             for c, (n, w) in sorted(by_boxes.items())}}


SPLIT_WINDOW = 200         # attempts before and after a split in :func:`split_effect`


def split_effect(runs: list, target: int) -> dict:
    """Success of the goal's 200 attempts before and the 200 after each feature the smart
    detector added (a split of its contexts), pooled over splits and seeds: the paper's
    "no drop in performance when new contexts are identified"."""
    before, after = [], []
    for r in runs:
        sel = r["target"] == target
        gm, added = r["gm"][sel], r["feature_added"][sel]
        for i in np.nonzero(added >= 0)[0]:
            if i >= SPLIT_WINDOW and i + 1 + SPLIT_WINDOW <= gm.size:
                before.append(gm[i - SPLIT_WINDOW:i].mean())
                after.append(gm[i + 1:i + 1 + SPLIT_WINDOW].mean())
    return {"splits": len(before),
            "before": float(np.mean(before)) if before else None,
            "after": float(np.mean(after)) if after else None}


def discoveries(runs: list, target: int) -> dict:
    """When, how competent and on which obstacle the smart detector added features."""
    events = []
    for r in runs:
        sel = (r["target"] == target) & (r["feature_added"] >= 0)
        events.append([(int(tr), int(k), float(p)) for tr, k, p in
                       zip(r["trial"][sel], r["feature_added"][sel], r["prior"][sel])])
    flat = [e for run in events for e in run]
    own = [k // 3 == target for _, k, _ in flat]
    hits = {"own": [], "other": []}       # obstacle hits of competent attempts, by owner
    for r in runs:
        sel = (r["target"] == target) & (r["obstacle"] >= 0) & (r["prior"] > COMPETENT)
        for obstacle, px in zip(r["obstacle"][sel], r["hit_px"][sel]):
            hits["own" if obstacle // 3 == target else "other"].append(px)
    return {
        "median_hit_px": {k: float(np.median(v)) if v else None for k, v in hits.items()},
        "competent_hits": {k: len(v) for k, v in hits.items()},
        "features_per_seed": [len(run) for run in events],
        "own_obstacle_fraction": float(np.mean(own)) if flat else None,
        "median_prior_at_addition": float(np.median([p for _, _, p in flat])) if flat else None,
        "median_trial_of_first_addition": (float(np.median([run[0][0] for run in events if run]))
                                           if flat else None),
        "first_seed": [{"trial": tr, "feature": k, "prior": round(p, 3)} for tr, k, p in events[0]],
    }


def held_out_curves(evaluations: list) -> dict:
    """Mean held-out success per goal over seeds, at each evaluation point."""
    if not evaluations or not evaluations[0]:
        return {}
    trials = [e["trial"] for e in evaluations[0]]
    out = {"trials": trials}
    for t in range(N_TARGETS):
        rows = []
        for run in evaluations:
            row = []
            for e in run:
                rates = dict(zip(e["targets"], e["success"]))
                row.append(rates.get(t, 0.0))
            rows.append(row)
        out[PAPER_GOAL_NAMES[t]] = np.mean(rows, axis=0).round(4).tolist()
    return out


# --------------------------------------------------------------------------- comparison
SYSTEM_ORDER = ("c_grail", "c_transfer", "smart_c_bandit", "bandit")   # the paper's ranking


def _median(values):
    vals = [v for v in values if v is not None]
    return (float(np.median(vals)) if vals else None), len(vals), len(values)


# The tolerances of a "matches" (issue 18): a count of contexts only if equal, a percentage
# within 5 points, a trial count within a factor 1.5; "differs" says why otherwise.
PERCENT_TOLERANCE = 0.05
TRIALS_FACTOR = 1.5
PAPER_CONTEXTS_WHY = ("each target here has three boxes that each block one of its paths, so "
                      "all three are relevant: 2^3 contexts; the paper's goal 1 had two")


def percent_verdict(ours: float, low: float, high: float | None = None, label: str = "") -> str:
    """"matches" if ``ours`` lies within 5 points of the paper's value (or range)."""
    high = low if high is None else high
    paper = f"{low:.0%}" if high == low else f"{low:.0%}-{high:.0%}"
    gap = max(low - ours, ours - high, 0.0)
    if gap <= PERCENT_TOLERANCE:
        return f"matches ({label}{ours:.0%} vs {paper}, within 5 points)"
    return (f"differs ({label}{ours:.0%} vs {paper}: {gap * 100:.0f} points "
            f"{'below' if ours < low else 'above'})")


def trials_verdict(ours, paper: int) -> str:
    """"matches" if a trial count is within a factor 1.5 of the paper's."""
    if ours is None:
        return f"differs (never reached; paper ~{paper:,})"
    if paper / TRIALS_FACTOR <= ours <= paper * TRIALS_FACTOR:
        return f"matches ({ours:,.0f} vs ~{paper:,}, within 1.5x)"
    return f"differs ({ours:,.0f} vs ~{paper:,}: {ours / paper:.1f}x)"


def count_verdict(ours: float, paper: int, why: str) -> str:
    """"matches" only if a count of contexts equals the paper's."""
    if ours == paper:
        return f"matches ({ours:g} = {paper})"
    return f"differs ({ours:g} vs {paper}: {why})"


def _held(summary, system, t):
    return summary["systems"][system]["goals"][PAPER_GOAL_NAMES[t]]["held_out_final"]


def _held_mean(summary, system, t) -> float:
    held = _held(summary, system, t)
    return held["mean"] if held else float("nan")


def comparison_rows(summary: dict) -> list[tuple]:
    """(claim of the paper, ours, verdict) row by row, each verdict with its tolerance. The
    paper's claims are read on its own measure, training performance (the success of the
    last 50 attempts at a goal, final = the mean of the run's last 10%); the final agents'
    held-out evaluation (random contexts, learning off) is given beside it."""
    rows = []
    systems = summary["systems"]
    ceilings = summary.get("ceilings")

    def goal(system, t):
        return systems[system]["goals"][PAPER_GOAL_NAMES[t]]

    def final(system):
        return [goal(system, t)["final_performance"] for t in range(N_TARGETS)]

    def held(system):
        return [_held_mean(summary, system, t) for t in range(N_TARGETS)]

    fmt = lambda xs: ", ".join(f"{x:.0%}" for x in xs)  # noqa: E731
    has_held = all(_held(summary, s, 0) for s in systems)
    if "c_grail" in systems:
        f = final("c_grail")
        reach = [_median(goal("c_grail", t)["trials_to_reach"]["0.95"]) for t in range(N_TARGETS)]
        rows.append(("C-GRAIL reaches ~100% on all 3 goals", f"training, final: {fmt(f)}"
                     + (f"; held-out {fmt(held('c_grail'))}" if has_held else ""),
                     percent_verdict(min(f), 1.0, label="lowest ")))
        ours = ", ".join(f"{m:,.0f} ({k}/{n} seeds)" if m is not None else f"never ({k}/{n})"
                         for m, k, n in reach)
        rows.append(("C-GRAIL: ~100% after ~8,000 trials (the slowest goal)",
                     f"median trials to 95% training performance: {ours}",
                     trials_verdict(None if any(m is None for m, _, _ in reach) else
                                    max(m for m, _, _ in reach), 8000)))
        m, k, n = reach[0]
        rows.append(("C-GRAIL: goal 1 at ~100% by ~4,000 trials",
                     f"median {m:,.0f} trials to 95% ({k}/{n} seeds)" if m is not None else "never 95%",
                     trials_verdict(m, 4000)))
        ctx = goal("c_grail", 0)["live_contexts_per_seed"]
        rows.append(("C-GRAIL: 4 contexts for goal 1", f"mean {np.mean(ctx):.1f} (per seed {ctx})",
                     count_verdict(float(np.mean(ctx)), 4, PAPER_CONTEXTS_WHY)))
        found = [goal("c_grail", t)["context_discoveries"] for t in range(N_TARGETS)]
        own = [d["own_obstacle_fraction"] for d in found if d["own_obstacle_fraction"] is not None]
        per_goal = [np.mean(d["features_per_seed"]) for d in found]
        rows.append(("C-GRAIL discovers only task-related obstacles",
                     f"{np.mean(own):.0%} of its features are the goal's own; "
                     f"{', '.join(f'{x:.1f}' for x in per_goal)} features per goal" if own else "none",
                     percent_verdict(float(np.mean(own)), 1.0) if own else "differs (no features)"))
        split = goal("c_grail", 0)["split"]
        if split["splits"]:
            drop = split["before"] - split["after"]
            rows.append(("C-GRAIL: no drop in performance when new contexts are identified",
                         f"goal 1, {SPLIT_WINDOW} attempts before / after each of {split['splits']} "
                         f"splits: {split['before']:.0%} / {split['after']:.0%}",
                         f"matches (a change of {-drop:+.0%}, no drop beyond 5 points)"
                         if drop <= PERCENT_TOLERANCE else f"differs (a drop of {drop:.0%})"))

    def performance_and_contexts(system, claim, low, high, ctx_claim, ctx_paper, why):
        f = final(system)
        rows.append((claim, f"training, final: {fmt(f)}" + (f"; held-out {fmt(held(system))}"
                                                             if has_held else ""),
                     percent_verdict(float(np.mean(f)), low, high, label="mean ")))
        ctx = float(np.mean(goal(system, 0)["live_contexts_per_seed"]))
        rows.append((ctx_claim, f"mean {ctx:.1f}", count_verdict(round(ctx, 1), ctx_paper, why)))

    if "c_transfer" in systems:
        performance_and_contexts("c_transfer", "C-Transfer: ~80% on all goals only at the end",
                                 0.8, None, "C-Transfer: all 512 contexts for goal 1", 512,
                                 "only the contexts met in the run are counted")
    if "smart_c_bandit" in systems:
        performance_and_contexts("smart_c_bandit", "Smart C-Bandit: 45-75% (goal 2 ~75%, goal 3 ~45%)",
                                 0.45, 0.75, "Smart C-Bandit: 16 contexts for goal 1", 16,
                                 "its detector adds only the goal's own boxes here (the proximity "
                                 "rule), the paper's added two of other targets")
    if {"bandit", "c_grail"} <= set(systems):
        b, c = final("bandit"), final("c_grail")
        ours = f"training, final: Bandit {fmt(b)}, C-GRAIL {fmt(c)}"
        if ceilings:
            ours += " (context-blind ceilings " + ", ".join(f"{x['context_blind']:.0%}" for x in ceilings) + ")"
        if has_held:
            ours += "; held-out Bandit " + fmt(held("bandit"))
        below = [t for t in range(N_TARGETS) if c[t] - b[t] > PERCENT_TOLERANCE]
        rows.append(("Bandit fails (insufficient performance)", ours,
                     f"matches (more than 5 points below C-GRAIL on {len(below)} of 3 goals)"
                     if len(below) == N_TARGETS else
                     f"differs (more than 5 points below C-GRAIL on {len(below)} of 3 goals)"))
    if {"c_grail", "c_transfer", "smart_c_bandit"} <= set(systems):
        beaten = [all(final("c_grail")[t] > final(s)[t] for s in ("c_transfer", "smart_c_bandit"))
                  for t in range(N_TARGETS)]
        rows.append(("C-GRAIL above C-Transfer and Smart C-Bandit on every goal",
                     "training, final: " + "; ".join(
                         f"{PAPER_GOAL_NAMES[t]} " + " / ".join(
                             f"{goal(s, t)['final_performance']:.0%}" for s in ("c_grail", "c_transfer", "smart_c_bandit"))
                         for t in range(N_TARGETS)) + " (C-GRAIL / C-Transfer / Smart C-Bandit)",
                     f"{'matches' if all(beaten) else 'differs'} ({sum(beaten)} of 3 goals)"))
    if set(SYSTEM_ORDER) <= set(systems):
        mean = {s: float(np.mean(final(s))) for s in systems}
        order = sorted(systems, key=lambda s: -mean[s])
        same = order == list(SYSTEM_ORDER)
        held_mean = {s: float(np.mean(held(s))) for s in systems} if has_held else {}
        held_order = sorted(systems, key=lambda s: -held_mean[s]) if has_held else []
        ours = " > ".join(f"{SYSTEM_TITLES[s]} ({mean[s]:.0%})" for s in order) + \
            " by training performance, mean of the goals"
        if has_held:
            ours += "; held-out: " + " > ".join(f"{SYSTEM_TITLES[s]} ({held_mean[s]:.0%})" for s in held_order)
        rows.append(("Ranking: C-GRAIL > C-Transfer > Smart C-Bandit > Bandit", ours,
                     "matches (the same order by training performance)" if same else
                     f"differs (by training performance: {' > '.join(SYSTEM_TITLES[s] for s in order)})"))
    rows.append(("(protocol) 50,000 trials, 10 seeds", f"{summary['trials']:,} trials, {len(summary['seeds'])} seeds",
                 "matches" if summary["trials"] == 50000 and len(summary["seeds"]) == 10
                 else "differs: a shorter run"))
    return rows


LEAD_WINDOW = 5     # held-out evaluations averaged where C-GRAIL's lead over the Bandit is read


def lead_from(summary: dict, window: int = LEAD_WINDOW) -> int | None:
    """The trial from which C-GRAIL's held-out success, averaged over ``window`` evaluations
    (the one at that trial and those before it), stays above the Bandit's on every goal to
    the run's end; None if it never does, or if the run lacks either system or evaluations."""
    systems = summary["systems"]
    if not {"c_grail", "bandit"} <= set(systems):
        return None
    c, b = systems["c_grail"]["held_out"], systems["bandit"]["held_out"]
    if not c or len(c["trials"]) < window:
        return None
    kernel = np.ones(window) / window
    above = np.all([np.convolve(c[g], kernel, "valid") > np.convolve(b[g], kernel, "valid")
                    for g in PAPER_GOAL_NAMES], axis=0)
    ends = c["trials"][window - 1:]
    stays = np.flatnonzero(~above)
    first = 0 if stays.size == 0 else int(stays[-1]) + 1
    return ends[first] if first < len(ends) else None


def short_run_note(summary: dict, out: str, results: str = os.path.join(ROOT, "results")) -> list[str]:
    """A line for a run of a named scene too short to show the paper's result there: where
    the committed reference run of that scene (``results/<scene>``) has C-GRAIL's held-out
    success stay above the Bandit's. Nothing for a scene changed by --set, a scene without
    a reference, a reference in which the lead never comes, or a run long enough."""
    scene = summary.get("scene", MAIN_SCENE)
    reference = os.path.join(results, scene, "summary.json")
    setup = os.path.join(out, "experiment.json")
    if ("c_grail" not in summary["systems"] or not os.path.exists(reference)
            or os.path.abspath(reference) == os.path.abspath(os.path.join(out, "summary.json"))):
        return []
    if os.path.exists(setup) and any(k.startswith("scene.") for k, _ in ex.read_json(setup).get("overrides", [])):
        return []
    known = ex.read_json(reference)
    lead = lead_from(known)
    if lead is None or summary["trials"] >= lead:
        return []
    return [f"Too short to show the paper's result in this scene: in its reference run "
            f"({os.path.relpath(os.path.dirname(reference), ROOT)}, {len(known['seeds'])} seeds x "
            f"{known['trials']:,} trials) "
            f"C-GRAIL's held-out success, averaged over {LEAD_WINDOW} evaluations, stays above the "
            f"Bandit's on every goal only from trial {lead:,}; this run stopped at {summary['trials']:,}."]


def findings(summary: dict, out: str) -> list[str]:
    """What a finished run found, for the terminal: each system's held-out and training
    success per goal, the paper's claims with their verdicts, and the files to open first."""
    lines = [f"{summary['trials']:,} trials x {len(summary['seeds'])} seeds, scene "
             f"{summary.get('scene', MAIN_SCENE)!r}; per goal ({' / '.join(PAPER_GOAL_NAMES)}), "
             "held-out success of the final agents and training performance (the paper's, final "
             "10%):"]
    for system, result in summary["systems"].items():
        goals = list(result["goals"].values())
        held = " / ".join(f"{g['held_out_final']['mean']:.0%}" if g["held_out_final"] else "-"
                          for g in goals)
        train = " / ".join(f"{g['final_performance']:.0%}" for g in goals)
        lines.append(f"  {SYSTEM_TITLES.get(system, system):15s} held-out {held}   training {train}")
    lines.append("The paper's claims:")
    lines += [f"  {claim}: {verdict}" for claim, _, verdict in comparison_rows(summary)]
    lines += short_run_note(summary, out)
    lines.append("Open first: " + ", ".join(os.path.join(out, name) for name in (
        "comparison.md", "fig3_performance.png", "held_out_evaluation.png")))
    return lines


def systems_table(summary: dict) -> list[str]:
    """Markdown rows: per system and goal, the held-out success of the final agents (mean
    over seeds, 95% interval) and the attempt-weighted success at the end of training."""
    lines = ["| system | " + " | ".join(PAPER_GOAL_NAMES) + " |", "|---|---|---|---|"]
    ceilings = summary.get("ceilings")
    if ceilings:
        lines.append("| *ceiling: context-blind / context-aware* | " + " | ".join(
            f"*{c['context_blind']:.1%} / {c['context_aware']:.1%}*" for c in ceilings) + " |")
    for system, result in summary["systems"].items():
        cells = []
        for name in PAPER_GOAL_NAMES:
            g = result["goals"][name]
            held = g["held_out_final"]
            text = (f"**{held['mean']:.1%}** [{held['ci95'][0]:.1%}, {held['ci95'][1]:.1%}]"
                    if held else "-")
            cells.append(f"{text}; training {g['final_performance']:.0%}")
        lines.append(f"| {SYSTEM_TITLES.get(system, system)} | " + " | ".join(cells) + " |")
    return lines


def boxes_table(summary: dict, t: int) -> list[str]:
    """Markdown rows: held-out success of goal ``t`` by which of its own boxes are present."""
    combos = ["000", "100", "010", "001", "110", "101", "011", "111"]
    names = ["none", "L", "M", "R", "L+M", "L+R", "M+R", "L+M+R"]
    lines = ["| system | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for system in summary["systems"]:
        held = _held(summary, system, t)
        if not held:
            continue
        by = held["by_own_boxes"]
        lines.append(f"| {SYSTEM_TITLES.get(system, system)} | " + " | ".join(
            f"{by[c]['success']:.0%} ({by[c]['attempts']})" if c in by else "-" for c in combos) + " |")
    return lines


def comparison_markdown(summary: dict) -> str:
    held = next((g["held_out_final"] for s in summary["systems"].values()
                 for g in s["goals"].values() if g["held_out_final"]), None)
    lines = [f"# The paper's numbers beside ours: the {summary.get('scene', MAIN_SCENE)!r} scene", "",
             f"{summary['trials']} trials per run, seeds {summary['seeds']}. *Training* = the paper's "
             f"performance: success rate of the last {ATTEMPTS_WINDOW} attempts at a goal, read every "
             f"{summary['window']} trials; final = its mean over the last 10% of the run. *Held-out* "
             + (f"= the final agent's success in {held['trials_per_goal']} attempts per goal in contexts "
                "drawn at the scene's presence probability, learning off: mean over seeds [95% "
                "bootstrap interval]. " if held else "evaluation: not run. ")
             + "Contexts = those met through the final ucf_g. Ceilings from the scene's reachability "
             "analysis (`harness/reachability.py`).", "",
             "## The four systems", ""] + systems_table(summary)
    if held:
        for t in range(N_TARGETS):
            lines += ["", f"Held-out success on {PAPER_GOAL_NAMES[t]} by its own boxes present "
                      "(L, M, R = left, middle, right; pooled over seeds, attempts in brackets):", ""]
            lines += boxes_table(summary, t)
    lines += ["", "## The paper's claims", "", "| paper | ours | verdict |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in comparison_rows(summary)]
    return "\n".join(lines) + "\n"


def write_numbers(out: str, exp: Experiment, dest: str | None = None) -> tuple[dict, list[str]]:
    """summary.json (:func:`summarise`, with the scene's name and ceilings) and
    comparison.md of a finished folder ``out``, written into ``dest`` (default ``out``):
    (the summary, their paths)."""
    dest = dest or out
    summary = summarise(out, exp)
    summary["scene"] = exp.scene
    summary["ceilings"] = scene_ceilings(out, exp, dest)
    paths = [os.path.join(dest, "summary.json"), os.path.join(dest, "comparison.md")]
    ex.write_json(paths[0], summary)
    ex.save_atomically(paths[1], lambda f: f.write(comparison_markdown(summary).encode()))
    return summary, paths


def scene_ceilings(out: str, exp: Experiment, dest: str | None = None) -> list[dict]:
    """The scene's ceilings, kept in ``reachability.json`` beside the results: that file's
    when it holds this scene, else the committed store's (``reachability.scene_ceilings``),
    computed only for a scene that nobody has analysed (and then kept in ``dest``, default
    ``out``)."""
    path = os.path.join(out, "reachability.json")
    config = exp.scene_config()
    key = reachability.scene_key(config)
    if os.path.exists(path):
        held = cached_ceilings(path)
        if held and held["scene"] == key and held["grid_step"] == reachability.GRID_STEP:
            return held["ceilings"]
    found = reachability.scene_ceilings(config)
    ex.write_json(os.path.join(dest or out, "reachability.json"), {"scene": key, "grid_step": reachability.GRID_STEP, "ceilings": found})
    return found


def cached_ceilings(path: str) -> dict | None:
    """``reachability.json`` beside the results if it is one (its scene, grid step and a
    ceiling pair per target); None, with a note on stderr, for junk or a truncated file:
    a cache is recomputed, never a traceback."""
    try:
        held = ex.read_json(path)
        ok = (isinstance(held, dict) and {"scene", "grid_step", "ceilings"} <= set(held)
              and isinstance(held["ceilings"], list) and len(held["ceilings"]) == N_TARGETS
              and all(isinstance(c, dict) and all(isinstance(c.get(k), (int, float))
                                                  for k in ("context_blind", "context_aware"))
                      for c in held["ceilings"]))
    except (OSError, ValueError) as exc:
        held, ok = f"{type(exc).__name__}", False
    if ok:
        return held
    print(f"note: {path} is not a cache of the scene's ceilings ({str(held)[:40]}); "
          "recomputing it", file=sys.stderr)
    return None
