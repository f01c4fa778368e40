"""Numbers of the experiment: performance curves, summary.json, measures.json and the paper
comparison, each verdict between systems from a bootstrap interval over seeds.

"Performance" is as the paper's Fig. 3 plots it, with a window of ours (the paper gives
none): the success rate of the last 50 attempts at a goal, read at the end of each 1% of
the run (each 10 trials in a run under 1,000: :func:`window_size`). Goals are reported by their sphere (goal 1 = left, 2 = centre, 3 = right, as in
the paper), whatever order the agent discovered them in.
"""
from __future__ import annotations

import itertools
import os
import sys

import numpy as np

from cgrail import SYSTEM_TITLES, phi_to_str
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


RESAMPLES = 10_000         # bootstrap resamples of a verdict's interval
LEVEL_INTERVAL = 0.95      # its coverage


def _interval(samples: tuple, statistic) -> tuple[float, float]:
    """The 95% percentile bootstrap interval of ``statistic`` over ``samples`` (each
    resampled on its own, 10,000 times, from one seeded Generator)."""
    from scipy import stats      # here, not at import: 0.5 s that every run_paper.py process paid
    res = stats.bootstrap(samples, statistic, n_resamples=RESAMPLES,
                          confidence_level=LEVEL_INTERVAL, method="percentile",
                          vectorized=True, random_state=np.random.default_rng(0))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def difference_interval(a, b) -> tuple[float, float, float]:
    """mean(a) - mean(b) of two systems' per-seed values, with the 95% percentile bootstrap
    interval of that difference, each side's seeds resampled on their own: (difference,
    low, high)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = float(a.mean() - b.mean())
    if np.ptp(a) == 0 and np.ptp(b) == 0:          # no spread: scipy calls it degenerate
        return diff, diff, diff
    return (diff, *_interval((a, b), lambda x, y, axis: x.mean(axis) - y.mean(axis)))


def mean_interval(values) -> tuple[float, float, float]:
    """The mean of per-seed values with its 95% percentile bootstrap interval."""
    a = np.asarray(values, float)
    if np.ptp(a) == 0:
        return float(a.mean()), float(a.mean()), float(a.mean())
    return (float(a.mean()), *_interval((a,), lambda x, axis: x.mean(axis)))


def compare(a, b) -> dict:
    """The verdict of ``a`` against ``b`` (per-seed values): "above" or "below" only where
    the bootstrap interval of the difference excludes 0, else "level"."""
    diff, lo, hi = difference_interval(a, b)
    word = "above" if lo > 0 else "below" if hi < 0 else "level"
    return {"word": word, "diff": diff, "low": lo, "high": hi}


def interval_points(c: dict, unit: str = "") -> str:
    """A :func:`compare` verdict's difference and interval in points: "+4.6 [+1.0, +9.9]"."""
    return f"{c['diff'] * 100:+.1f}{unit} [{c['low'] * 100:+.1f}, {c['high'] * 100:+.1f}]"


def compared(a, b) -> str:
    """:func:`compare` in words: "above (+4.6 points [+1.0, +9.9])"."""
    c = compare(a, b)
    return f"{c['word']} ({interval_points(c, ' points')})"


def trials_to_stay(curve, trials: int, level: float):
    """The first reading of ``curve`` (one value per :func:`reading_trials`) after which it
    stays at or above ``level`` to the run's end (None: it ends below). A lucky window
    cannot meet it: every later reading must too."""
    below = np.flatnonzero(np.asarray(curve, float) < level)
    first = 0 if below.size == 0 else int(below[-1]) + 1
    ends = reading_trials(trials)
    return int(ends[first]) if first < ends.size else None


def bootstrap_band(curves: np.ndarray, n: int = 1000, seed: int = 0):
    """Mean over seeds (rows) and its 95% bootstrap confidence band."""
    rng = np.random.default_rng(seed)
    k = curves.shape[0]
    means = curves[rng.integers(k, size=(n, k))].mean(axis=1)
    return curves.mean(0), np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def summarise(out: str, exp, each=None) -> dict:
    """Per system and goal: curves, trials to 0.9 / 0.95, final performance, contexts;
    ``each(system, runs)`` is called with each system's loaded runs (one load for both
    summary.json and measures.json)."""
    w = window_size(exp.trials)
    summary = {"trials": exp.trials, "seeds": list(exp.seeds), "window": w, "systems": {},
               "evaluation": {"every": exp.eval_every, "attempts_per_goal": exp.eval_trials,
                              "final_attempts_per_goal": exp.final_eval_trials}}
    for system in exp.systems:
        runs = [load_run(out, system, seed) for seed in exp.seeds]
        if each:
            each(system, runs)
        per_goal = {}
        for t in range(N_TARGETS):
            curves = np.array([performance_curve(r, t, exp.trials) for r in runs])
            mean, lo, hi = bootstrap_band(curves)
            full = ~np.isnan([performance_curve(r, t, exp.trials, full_windows_only=True)
                              for r in runs]).any(axis=0)
            tail = max(1, curves.shape[1] // 10)
            # the first window of 50 at the level: kept in summary.json, read by no claim (a
            # lucky window meets it; the claims read trials_to_stay on the mean curve)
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


SPLIT_ATTEMPTS = 20        # a child's first attempts and its parent's last, per context


def phi_of(text: str) -> dict:
    """A log's phi_g ("1:1,4:0") as {feature: bit}."""
    return dict(tuple(int(v) for v in pair.split(":")) for pair in text.split(",") if pair)


def context_splits(run: dict, target: int, n: int = SPLIT_ATTEMPTS) -> list[dict]:
    """Per split and per child context, the paper's "no drop" read where it happens: each
    feature k the detector added to the goal's ucf_g splits every context P of the goal
    met since the previous split into P + (k absent) and P + (k present). A child's first
    ``n`` attempts are set against its parent's last ``n`` attempts in the same contexts
    (P's attempts with box k absent, resp. present) before the split. A pair is kept only
    with ``n`` attempts on each side. A child that starts from scratch drops where its
    parent had learnt; a child that starts from its parent's experts does not."""
    sel = np.flatnonzero(run["target"] == target)
    gm = run["gm"][sel]
    phis = [phi_of(run["phi_g"][i]) for i in sel]
    box = [run["context"][i] for i in sel]
    added = run["feature_added"][sel]
    out, since = [], 0
    for i in np.flatnonzero(added >= 0):
        k = int(added[i])
        parents = {tuple(sorted(p.items())) for p in phis[since:i + 1]}
        for parent in parents:
            bits = dict(parent)
            if k in bits:
                continue
            for side in (0, 1):
                before = list(itertools.islice((gm[j] for j in range(i, since - 1, -1)
                                                if phis[j] == bits and box[j][k] == str(side)), n))
                child = {**bits, k: side}
                after = list(itertools.islice((gm[j] for j in range(i + 1, gm.size)
                                               if all(phis[j].get(f) == b for f, b in child.items())), n))
                if len(before) == n and len(after) == n:
                    out.append({"trial": int(run["trial"][sel][i]), "feature": k,
                                "parent": phi_to_str(parent),
                                "box_present": side, "before": float(np.mean(before)),
                                "after": float(np.mean(after))})
        since = i + 1
    return out


def last_tenth_start(trials: int) -> int:
    """The trial after which the run's last 10% begins (the attempts measures.json counts)."""
    return trials - max(1, trials // 10)


def attempt_success(run: dict, target: int, trials: int) -> float | None:
    """The share of the goal's attempts in the run's last 10% of trials that achieved it:
    every attempt counted once (the windowed reading weighs them unequally)."""
    sel = (run["target"] == target) & (run["trial"] > last_tenth_start(trials))
    return float(run["gm"][sel].mean()) if sel.any() else None


PRACTICE_BIN = 250         # trials per stretch in :func:`practice_correlation`


def practice_correlation(run: dict, target: int, trials: int) -> float | None:
    """Over the run's last 10%, cut into stretches of 250 trials: the correlation between
    how many attempts at the goal a stretch holds and their success. Negative: the goal is
    practised more where it fails (Q follows |Delta C|), so a reading of its last 50
    attempts spans fewer trials there, and fewer readings see those attempts."""
    start = last_tenth_start(trials)
    sel = (run["target"] == target) & (run["trial"] > start)
    if not sel.any():
        return None
    bins = (run["trial"][sel] - start - 1) // PRACTICE_BIN
    n = np.bincount(bins)
    wins = np.bincount(bins, weights=run["gm"][sel])
    held = n > 0
    rate = wins[held] / n[held]
    if held.sum() < 3 or np.ptp(rate) == 0 or np.ptp(n[held]) == 0:
        return None
    return float(np.corrcoef(n[held], rate)[0, 1])


def sealed_attempts(run: dict, target: int) -> list[int]:
    """[attempts, successes] of the goal in the trials with all three of its own boxes
    present, over the whole run: what the flood fill calls unreachable. A success there
    would be a path the flood fill misses."""
    sel = run["target"] == target
    own = [all(c[3 * target + s] == "1" for s in range(3)) for c in np.array(run["context"])[sel]]
    return [int(np.sum(own)), int(run["gm"][sel][np.array(own, bool)].sum())]


MEASURES = "measures.json"     # beside summary.json: the measures computed from the logs


def measures(out: str, exp) -> dict:
    """Per system and goal, per seed: the attempt-weighted training success
    (:func:`attempt_success`), the per-context splits (:func:`context_splits`), the
    practice's correlation with success (:func:`practice_correlation`) and the attempts
    with the goal's three boxes present (:func:`sealed_attempts`), from the folder's logs;
    written to measures.json by
    :func:`write_numbers`, or for a committed folder after ``run_paper.py --regenerate`` by
    ``python -m harness.claims --measure``."""
    result = measures_of_nothing(exp)
    for system in exp.systems:
        runs = [load_run(out, system, seed) for seed in exp.seeds]
        result["systems"][system] = system_measures(runs, exp.trials)
    return result


def measures_of_nothing(exp) -> dict:
    """measures.json before any system's part is added."""
    return {"trials": exp.trials, "seeds": list(exp.seeds), "split_attempts": SPLIT_ATTEMPTS,
            "systems": {}}


def system_measures(runs: list, trials: int) -> dict:
    """One system's part of :func:`measures`."""
    last = last_tenth_start(trials)
    return {PAPER_GOAL_NAMES[t]: {
        "attempt_success_per_seed": [attempt_success(r, t, trials) for r in runs],
        "attempts_per_seed": [int(((r["target"] == t) & (r["trial"] > last)).sum()) for r in runs],
        "context_splits_per_seed": [context_splits(r, t) for r in runs],
        "practice_correlation_per_seed": [practice_correlation(r, t, trials) for r in runs],
        "sealed_attempts_per_seed": [sealed_attempts(r, t) for r in runs],
    } for t in range(N_TARGETS)}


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


# The tolerances of a "matches" against one of the paper's numbers: a count of contexts only
# if equal, a percentage within 5 points, a trial count within a factor 1.5; "differs" says
# why otherwise. A verdict between two systems is :func:`compare`'s, from the seeds.
PERCENT_TOLERANCE = 0.05
TRIALS_FACTOR = 1.5
TRIALS_LEVEL = 0.95        # "trials to 95%": the mean curve stays at or above it from there
PAPER_CONTEXTS_WHY = ("each target here has three boxes that each block one of its paths, so "
                      "all three are relevant: 2^3 contexts; the paper's goal 1 had two")
C_TRANSFER_NOTE = ("C-Transfer here keeps our transfer_test and transfer_noise on "
                   "(cgrail.PRESETS)")
PAPER_TEXT_SUFFIX = "-paper-text"   # results/X-paper-text: X's C-GRAIL, our three additions off
PAPER_TEXT_SWITCHES = ("inherit_at_split", "transfer_test", "transfer_noise")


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
        return f"differs (never stays there; paper ~{paper:,})"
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


def per_seed(summary: dict, system: str, t: int, measure: str) -> list[float]:
    """A system's per-seed values of goal ``t``: "training" (the final windowed reading),
    "held-out" (the final agent's evaluation)."""
    goal = summary["systems"][system]["goals"][PAPER_GOAL_NAMES[t]]
    if measure == "training":
        return goal["final_performance_per_seed"]
    return goal["held_out_final"]["per_seed"]


def measures_of(summary: dict) -> list[str]:
    """The measures every seed of every system of ``summary`` has."""
    held = all(_held(summary, s, 0) for s in summary["systems"])
    return ["training", "held-out"] if held else ["training"]


def goal_verdicts(summary: dict, system: str, other: str, other_summary: dict | None = None) -> dict:
    """{measure: [compare() per goal]} of ``system`` against ``other`` (from
    ``other_summary``, default the same summary)."""
    theirs = other_summary or summary
    return {m: [compare(per_seed(summary, system, t, m), per_seed(theirs, other, t, m))
                for t in range(N_TARGETS)] for m in measures_of(summary) if m in measures_of(theirs)}


def verdict_words(verdicts: dict) -> str:
    """"training: goal 1 level (+0.9 points [-2.9, +4.6]), ...; held-out: ..."."""
    return "; ".join(f"{m}: " + ", ".join(
        f"goal {t + 1} {c['word']} ({interval_points(c)})" for t, c in enumerate(cs))
        for m, cs in verdicts.items())


def all_above(verdicts: dict) -> bool:
    return all(c["word"] == "above" for cs in verdicts.values() for c in cs)


def trials_to_95(summary: dict, system: str, t: int) -> tuple:
    """(trials after which the mean training curve over seeds stays >= 95%, trials after
    which it stays >= 95% of its final level): :func:`trials_to_stay`."""
    goal = summary["systems"][system]["goals"][PAPER_GOAL_NAMES[t]]
    curve = goal["performance_mean"]
    return (trials_to_stay(curve, summary["trials"], TRIALS_LEVEL),
            trials_to_stay(curve, summary["trials"], TRIALS_LEVEL * goal["final_performance"]))


def trials_text(trials) -> str:
    return "never" if trials is None else f"{trials:,}"


def split_verdict(measures: dict | None, system: str, t: int) -> dict | None:
    """The per-context "no drop" of ``system`` on goal ``t`` (:func:`context_splits`, from
    measures.json): per child side (new box absent, present) the mean success before and
    after over all pairs, and the interval of the per-seed mean change (after - before) of
    all pairs; None without measures, or with pairs in fewer than two seeds (no interval)."""
    if not measures or system not in measures["systems"]:
        return None
    seeds = measures["systems"][system][PAPER_GOAL_NAMES[t]]["context_splits_per_seed"]
    pairs = [p for s in seeds for p in s]
    changes = [np.mean([p["after"] - p["before"] for p in s]) for s in seeds if s]
    if len(changes) < 2:
        return None
    side = {}
    for present in (0, 1):
        ps = [p for p in pairs if p["box_present"] == present]
        side[present] = ((float(np.mean([p["before"] for p in ps])),
                          float(np.mean([p["after"] for p in ps])), len(ps)) if ps else None)
    diff, lo, hi = mean_interval(changes)
    return {"pairs": len(pairs), "seeds": len(changes), "side": side,
            "change": diff, "low": lo, "high": hi, "n": measures["split_attempts"]}


def split_text(s: dict) -> str:
    sides = "; ".join(f"new box {'present' if k else 'absent'} {v[0]:.0%} -> {v[1]:.0%} ({v[2]})"
                      for k, v in s["side"].items() if v)
    return (f"{sides}; change {s['change'] * 100:+.1f} points [{s['low'] * 100:+.1f}, "
            f"{s['high'] * 100:+.1f}] over {s['seeds']} seeds")


def split_claim(s: dict) -> str:
    """No drop: the interval of the change lies above -5 points; a drop: below 0."""
    if s["low"] >= -PERCENT_TOLERANCE:
        return "matches (no drop beyond 5 points: the interval's low end is above -5)"
    if s["high"] < 0:
        return "differs (a drop: the interval lies below 0)"
    return "undecided (a drop of more than 5 points lies within the interval)"


def comparison_rows(summary: dict, measures: dict | None = None) -> list[tuple]:
    """(claim of the paper, ours, verdict) row by row, each verdict with its tolerance or
    its bootstrap interval over seeds (:func:`compare`). Training: the final windowed
    reading of the paper's Fig. 3; held-out: the final agents' evaluation (random contexts,
    learning off); ``measures``: measures.json, for the per-context splits."""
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
    has_held = "held-out" in measures_of(summary)
    if "c_grail" in systems:
        f = final("c_grail")
        rows.append(("C-GRAIL reaches ~100% on all 3 goals", f"training, final: {fmt(f)}"
                     + (f"; held-out {fmt(held('c_grail'))}" if has_held else ""),
                     percent_verdict(min(f), 1.0, label="lowest ")))
        reach = [trials_to_95(summary, "c_grail", t) for t in range(N_TARGETS)]
        ours = ("trials after which the mean training curve stays at or above 95%: "
                + ", ".join(trials_text(a) for a, _ in reach)
                + "; at or above 95% of its final level: " + ", ".join(trials_text(b) for _, b in reach))
        slowest = None if any(a is None for a, _ in reach) else max(a for a, _ in reach)
        rows.append(("C-GRAIL: ~100% after ~8,000 trials (the slowest goal)", ours,
                     trials_verdict(slowest, 8000)))
        rows.append(("C-GRAIL: goal 1 at ~100% by ~4,000 trials",
                     f"goal 1's mean curve stays at or above 95% from {trials_text(reach[0][0])}, "
                     f"at or above 95% of its final level from {trials_text(reach[0][1])}",
                     trials_verdict(reach[0][0], 4000)))
        ctx = goal("c_grail", 0)["live_contexts_per_seed"]
        rows.append(("C-GRAIL: 4 contexts for goal 1", f"mean {np.mean(ctx):.1f} (per seed {ctx})",
                     count_verdict(float(np.mean(ctx)), 4, PAPER_CONTEXTS_WHY)))
        found = [goal("c_grail", t)["context_discoveries"] for t in range(N_TARGETS)]
        own = [d["own_obstacle_fraction"] for d in found if d["own_obstacle_fraction"] is not None]
        per_goal = [np.mean(d["features_per_seed"]) for d in found]
        rows.append(("C-GRAIL discovers only task-related obstacles",
                     f"{np.mean(own):.0%} of its features are the goal's own; "
                     f"{', '.join(f'{x:.1f}' for x in per_goal)} features per goal" if own else "none",
                     (percent_verdict(float(np.mean(own)), 1.0)
                      + ", with the detector's proximity rule (ours)") if own else "differs (no features)"))
        split = split_verdict(measures, "c_grail", 0)
        if split:
            ours = f"goal 1, per split context, first {split['n']} attempts of each child against " \
                   f"its parent's last {split['n']} in the same contexts: {split_text(split)}"
            smart = split_verdict(measures, "smart_c_bandit", 0)
            if smart:
                ours += f" (Smart C-Bandit, whose children start from scratch: {split_text(smart)})"
            rows.append(("C-GRAIL: no drop in performance when new contexts are identified",
                         ours, split_claim(split)))
        else:
            s = goal("c_grail", 0)["split"]
            if s["splits"]:
                rows.append(("C-GRAIL: no drop in performance when new contexts are identified",
                             f"goal 1, at the goal's level (every context), {SPLIT_WINDOW} attempts "
                             f"before / after each of {s['splits']} splits: {s['before']:.0%} / "
                             f"{s['after']:.0%}",
                             "not measured per context (no measures.json: it needs the logs)"))

    def performance_and_contexts(system, claim, low, high, ctx_claim, ctx_paper, why, note=""):
        f = final(system)
        rows.append((claim, f"training, final: {fmt(f)}" + (f"; held-out {fmt(held(system))}"
                                                             if has_held else "") + note,
                     percent_verdict(float(np.mean(f)), low, high, label="mean ")))
        ctx = float(np.mean(goal(system, 0)["live_contexts_per_seed"]))
        rows.append((ctx_claim, f"mean {ctx:.1f}", count_verdict(round(ctx, 1), ctx_paper, why)))

    if "c_transfer" in systems:
        performance_and_contexts("c_transfer", "C-Transfer: ~80% on all goals only at the end",
                                 0.8, None, "C-Transfer: all 512 contexts for goal 1", 512,
                                 "only the contexts met in the run are counted",
                                 f" ({C_TRANSFER_NOTE})")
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
        v = goal_verdicts(summary, "c_grail", "bandit")
        rows.append(("Bandit fails (insufficient performance)", ours,
                     f"{'matches' if all_above(v) else 'differs'} (C-GRAIL against the Bandit, "
                     f"{verdict_words(v)})"))
    if {"c_grail", "c_transfer", "smart_c_bandit"} <= set(systems):
        vs = {s: goal_verdicts(summary, "c_grail", s) for s in ("c_transfer", "smart_c_bandit")}
        rows.append(("C-GRAIL above C-Transfer and Smart C-Bandit on every goal",
                     "training, final: " + "; ".join(
                         f"{PAPER_GOAL_NAMES[t]} " + " / ".join(
                             f"{goal(s, t)['final_performance']:.0%}" for s in ("c_grail", "c_transfer", "smart_c_bandit"))
                         for t in range(N_TARGETS)) + f" (C-GRAIL / C-Transfer / Smart C-Bandit; {C_TRANSFER_NOTE})",
                     f"{'matches' if all(map(all_above, vs.values())) else 'differs'} ("
                     + "; ".join(f"against {SYSTEM_TITLES[s]}, {verdict_words(v)}" for s, v in vs.items()) + ")"))
    if set(SYSTEM_ORDER) <= set(systems):
        def mean_of_goals(system, m):
            return np.mean([per_seed(summary, system, t, m) for t in range(N_TARGETS)], axis=0)
        pairs = list(zip(SYSTEM_ORDER, SYSTEM_ORDER[1:]))
        words = {m: [(a, b, compare(mean_of_goals(a, m), mean_of_goals(b, m))) for a, b in pairs]
                 for m in measures_of(summary)}
        mean = {s: float(np.mean(final(s))) for s in systems}
        ours = " > ".join(f"{SYSTEM_TITLES[s]} ({mean[s]:.0%})" for s in sorted(systems, key=lambda s: -mean[s])) + \
            f" by training performance, mean of the goals ({C_TRANSFER_NOTE})"
        ok = all(c["word"] == "above" for _, _, c in words["training"])
        rows.append(("Ranking: C-GRAIL > C-Transfer > Smart C-Bandit > Bandit", ours,
                     f"{'matches' if ok else 'differs'} (each against the next, mean of the goals, "
                     + "; ".join(f"{m}: " + ", ".join(
                         f"{SYSTEM_TITLES[a]} {c['word']} {SYSTEM_TITLES[b]} ({interval_points(c)})"
                         for a, b, c in ws)
                         for m, ws in words.items()) + ")"))
    rows.append(("(protocol) 50,000 trials, 10 seeds", f"{summary['trials']:,} trials, {len(summary['seeds'])} seeds",
                 "matches" if summary["trials"] == 50000 and len(summary["seeds"]) == 10
                 else "differs: a shorter run"))
    return rows


def with_variant(summary: dict, variant: dict, measures=None, variant_measures=None):
    """``summary`` and ``measures`` with C-GRAIL's entries replaced by ``variant``'s: the
    claims re-read for a variant run of C-GRAIL alone, against the same other systems."""
    merged = {**summary, "systems": {**summary["systems"], "c_grail": variant["systems"]["c_grail"]}}
    if measures and variant_measures:
        measures = {**measures, "systems": {**measures["systems"],
                                            "c_grail": variant_measures["systems"]["c_grail"]}}
    else:
        measures = None
    return merged, measures


def claims_table(summary, measures=None, variant=None, variant_measures=None, variant_name="") -> list[str]:
    """The paper's claims, as markdown rows; with ``variant`` (a C-GRAIL-only summary) a
    column re-reads each claim on C-GRAIL with it in place."""
    rows = comparison_rows(summary, measures)
    if not variant:
        return ["| paper | ours | verdict |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows]
    other = {a: (b, c) for a, b, c in comparison_rows(*with_variant(summary, variant, measures,
                                                                   variant_measures))}
    lines = [f"| paper | ours | verdict | {variant_name} |", "|---|---|---|---|"]
    for a, b, c in rows:
        vb, vc = other.get(a, ("", ""))
        lines.append(f"| {a} | {b} | {c} | " + (f"{vc}: {vb}" if (vb, vc) != (b, c) else "the same") + " |")
    return lines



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


def folder_numbers(out: str, runs_in: str | None = None) -> dict:
    """What a folder's reports are made of, read from its files: its summary.json, its
    measures.json (or None) and, where ``<runs_in>-paper-text`` (``runs_in``: the folder of
    the runs, default ``out``) holds C-GRAIL's run with our three additions off, that
    folder's summary and measures (else None)."""
    def read(path):
        return ex.read_json(path) if os.path.exists(path) else None
    variant = os.path.normpath(runs_in or out) + PAPER_TEXT_SUFFIX
    return {"summary": ex.read_json(os.path.join(out, "summary.json")),
            "measures": read(os.path.join(out, MEASURES)),
            "variant": read(os.path.join(variant, "summary.json")),
            "variant_measures": read(os.path.join(variant, MEASURES)),
            "variant_name": os.path.basename(variant)}


def findings(numbers: dict, out: str) -> list[str]:
    """What a finished run found, for the terminal: each system's held-out and training
    success per goal, the paper's claims with their verdicts, and the files to open first
    (``numbers``: :func:`folder_numbers`)."""
    summary = numbers["summary"]
    lines = [f"{summary['trials']:,} trials x {len(summary['seeds'])} seeds, scene "
             f"{summary.get('scene', MAIN_SCENE)!r}; per goal ({' / '.join(PAPER_GOAL_NAMES)}), "
             "held-out success of the final agents and training performance (as the paper's "
             "Fig. 3 plots it, final 10%):"]
    for system, result in summary["systems"].items():
        goals = list(result["goals"].values())
        held = " / ".join(f"{g['held_out_final']['mean']:.0%}" if g["held_out_final"] else "-"
                          for g in goals)
        train = " / ".join(f"{g['final_performance']:.0%}" for g in goals)
        lines.append(f"  {SYSTEM_TITLES.get(system, system):15s} held-out {held}   training {train}")
    lines.append("The paper's claims (\"above\"/\"below\": the 95% bootstrap interval over seeds "
                 "of the difference excludes 0; else \"level\"):")
    lines += [f"  {claim}: {verdict}" for claim, _, verdict in
              comparison_rows(summary, numbers["measures"])]
    lines += short_run_note(summary, out)
    lines.append("Open first: " + ", ".join(os.path.join(out, name) for name in (
        "comparison.md", "fig3_performance.png", "held_out_evaluation.png")))
    return lines


def systems_table(summary: dict, measures: dict | None = None) -> list[str]:
    """Markdown rows: per system and goal, the held-out success of the final agents (mean
    over seeds, 95% interval), the final windowed training reading and, with ``measures``,
    the share of the last 10%'s attempts that succeeded."""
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
            text += f"; training {g['final_performance']:.0%}"
            share = attempt_share(measures, system, name)
            cells.append(text + (f" (attempts {share:.1%})" if share is not None else ""))
        lines.append(f"| {SYSTEM_TITLES.get(system, system)} | " + " | ".join(cells) + " |")
    return lines


def attempt_share(measures: dict | None, system: str, goal_name: str) -> float | None:
    """The mean over seeds of :func:`attempt_success`, from measures.json (None without); a
    seed with no attempt at the goal in its last 10% scores 0, as a goal never discovered
    does in the held-out evaluation."""
    if not measures or system not in measures["systems"]:
        return None
    values = measures["systems"][system][goal_name]["attempt_success_per_seed"]
    return float(np.mean([v or 0.0 for v in values]))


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


def comparison_markdown(numbers: dict) -> str:
    """comparison.md of a folder, from :func:`folder_numbers`: nothing but its files."""
    summary, measures = numbers["summary"], numbers["measures"]
    held = next((g["held_out_final"] for s in summary["systems"].values()
                 for g in s["goals"].values() if g["held_out_final"]), None)
    lines = [f"# The paper's numbers beside ours: the {summary.get('scene', MAIN_SCENE)!r} scene", "",
             f"{summary['trials']} trials per run, seeds {summary['seeds']}. *Training* = performance "
             f"as the paper's Fig. 3 plots it, read with a window of ours (the paper gives none): "
             f"success rate of the last {ATTEMPTS_WINDOW} attempts at a goal, read every "
             f"{summary['window']} trials; final = its mean over the last 10% of the run"
             + ("; *attempts* = the share of the goal's attempts in the last 10% that succeeded, "
                "each counted once (measures.json)" if measures else "")
             + ". *Held-out* "
             + (f"= the final agent's success in {held['trials_per_goal']} attempts per goal in contexts "
                "drawn at the scene's presence probability, learning off: mean over seeds [95% "
                "bootstrap interval]. " if held else "evaluation: not run. ")
             + "Contexts = those met through the final ucf_g. Ceilings from the scene's reachability "
             "analysis (`harness/reachability.py`). A verdict between two systems says \"above\" or "
             "\"below\" only where the 95% percentile bootstrap interval over seeds of the difference "
             f"({RESAMPLES:,} resamples) excludes 0, else \"level\"; differences in points.", "",
             "## The four systems", ""] + systems_table(summary, measures)
    if held:
        for t in range(N_TARGETS):
            lines += ["", f"Held-out success on {PAPER_GOAL_NAMES[t]} by its own boxes present "
                      "(L, M, R = left, middle, right; pooled over seeds, attempts in brackets):", ""]
            lines += boxes_table(summary, t)
    lines += ["", "## The paper's claims", ""]
    if numbers["variant"]:
        lines += [f"The last column re-reads each claim with C-GRAIL's run in `{numbers['variant_name']}` "
                  f"in its place: {paper_text_name(numbers['variant_name'])}.", ""]
    lines += claims_table(summary, measures, numbers["variant"], numbers["variant_measures"],
                          numbers["variant_name"])
    return "\n".join(lines) + "\n"


def paper_text_name(folder: str) -> str:
    """What a paper's-text run is, exactly: the switches it turns off and what it keeps."""
    return ("C-GRAIL with our " + ", ".join(f"`{s}`" for s in PAPER_TEXT_SWITCHES) + " off; it "
            "keeps the smart detector's proximity rule (`detector_proximity_px`) and Q's average "
            "of |Delta C| (`motivation_signal`), two more departures of docs/deviations.md")


def write_numbers(out: str, exp: Experiment, dest: str | None = None) -> tuple[dict, list[str]]:
    """summary.json (:func:`summarise`, with the scene's name and ceilings), measures.json
    (:func:`measures`) and comparison.md of a finished folder ``out``, written into ``dest``
    (default ``out``): (the summary, their paths)."""
    dest = dest or out
    found = measures_of_nothing(exp)
    summary = summarise(out, exp, lambda system, runs: found["systems"].__setitem__(
        system, system_measures(runs, exp.trials)))
    summary["scene"] = exp.scene
    summary["ceilings"] = scene_ceilings(out, exp, dest)
    paths = [os.path.join(dest, name) for name in ("summary.json", MEASURES, "comparison.md")]
    ex.write_json(paths[0], summary)
    ex.write_json(paths[1], found)
    ex.save_atomically(paths[2], lambda f: f.write(comparison_markdown(folder_numbers(dest, out)).encode()))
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
