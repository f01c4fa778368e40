"""The claims: written by code from the committed results, each verdict with its interval,
and the measures they rest on able to fail (harness/claims.py, harness/analysis.py)."""
import json
import os
import pickle

import numpy as np
import pytest

import compiled
from cgrail import Agent, Config
from harness import ROOT, analysis, claims, reading_path


def test_the_committed_claims_are_what_the_committed_results_give():
    """README.md's and docs/results.md's generated blocks, and each reference folder's
    comparison.md, are what `python -m harness.claims` writes from the folders."""
    assert claims.stale() == [], "run: python -m harness.claims"


def test_every_folder_a_block_reads_is_committed():
    for role, folder in claims.folders().items():
        assert os.path.exists(os.path.join(folder, "summary.json")), (role, folder)
    for role in ("main", "paper_text", "unseen"):
        assert os.path.exists(os.path.join(claims.folders()[role], analysis.MEASURES)), role


def test_a_verdict_says_above_only_where_its_interval_excludes_zero():
    high, low = [0.90, 0.92, 0.91, 0.93, 0.90], [0.80, 0.82, 0.81, 0.80, 0.83]
    assert analysis.compare(high, low)["word"] == "above"
    assert analysis.compare(low, high)["word"] == "below"
    spread = [0.70, 0.95, 0.80, 0.99, 0.75]
    level = analysis.compare(spread, [0.83, 0.84, 0.85, 0.86, 0.84])
    assert level["word"] == "level" and level["low"] < 0 < level["high"]
    assert analysis.compare(spread, low) == analysis.compare(spread, low)     # one seeded Generator
    assert analysis.compared(high, low).startswith("above (+10.0 points [")


def test_trials_to_95_is_not_met_by_one_lucky_window():
    trials = 1000                                   # readings every 10 trials: 100 of them
    curve = np.full(100, 0.90)
    curve[10] = 0.97                                # one lucky window
    assert analysis.trials_to_stay(curve, trials, 0.95) is None
    curve[60:] = 0.96                               # from the 61st reading on, it stays
    assert analysis.trials_to_stay(curve, trials, 0.95) == 610
    assert analysis.trials_to_stay(np.full(100, 0.99), trials, 0.95) == 10


def test_the_windowed_reading_weighs_sparse_practice_above_dense():
    """The mechanism behind the Bandit's windowed reading above its ceiling: failures
    practised densely (many attempts in few trials) are seen by fewer readings of the last
    50 attempts than successes practised sparsely, so the reading exceeds the share of
    attempts that succeeded."""
    trial, gm = [], []
    t = 0
    for block in range(40):                         # alternating stretches of 1,000 trials
        dense = block % 2 == 0
        for _ in range(500 if dense else 100):      # an attempt every 2 / every 10 trials
            t += 2 if dense else 10
            trial.append(t)
            gm.append(0 if dense and len(gm) % 4 == 0 else 1)
    run = {"trial": np.array(trial), "target": np.zeros(len(trial), int), "gm": np.array(gm)}
    windowed = analysis.performance_curve(run, 0, t)[-10:].mean()
    assert windowed > analysis.attempt_success(run, 0, t) + 0.02


def committed_with(system: str):
    """(folder, summary, measures) of each committed results folder that ran ``system``."""
    results = os.path.join(ROOT, "results")
    for name in sorted(os.listdir(results)):
        path = os.path.join(results, name, "summary.json")
        if os.path.exists(path):
            summary = json.load(open(path))
            m = os.path.join(results, name, analysis.MEASURES)
            if system in summary["systems"]:
                yield name, summary, (json.load(open(m)) if os.path.exists(m) else None)


def test_a_context_blind_agent_stays_within_its_ceiling():
    """The Bandit's held-out success does not exceed the scene's context-blind ceiling
    beyond its 95% interval; nor, over the attempts counted once, beyond 3 binomial
    standard errors; no goal succeeds with its three boxes present (no path the flood fill
    misses)."""
    checked = 0
    for name, summary, measures in committed_with("bandit"):
        for t, goal in enumerate(analysis.PAPER_GOAL_NAMES):
            ceiling = summary["ceilings"][t]["context_blind"]
            held = summary["systems"]["bandit"]["goals"][goal]["held_out_final"]
            assert held["ci95"][0] <= ceiling, (name, goal, held["ci95"], ceiling)
            if measures:
                m = measures["systems"]["bandit"][goal]
                share = np.average(m["attempt_success_per_seed"], weights=m["attempts_per_seed"])
                error = np.sqrt(ceiling * (1 - ceiling) / np.sum(m["attempts_per_seed"]))
                assert share <= ceiling + 3 * error, (name, goal, share, ceiling)
            checked += 1
    assert checked >= 9          # sealed, open, seeds 10-19


def test_no_goal_succeeds_with_its_three_boxes_present_in_a_sealed_scene():
    for name, summary, measures in committed_with("c_grail"):
        if not measures or summary["ceilings"][0]["context_aware"] == 1.0:
            continue
        for system, goals in measures["systems"].items():
            for goal, m in goals.items():
                attempts, successes = np.sum(m["sealed_attempts_per_seed"], axis=0)
                assert attempts > 0 and successes == 0, (name, system, goal)


def splits_of(records, target):
    run = {"trial": np.array([r.trial for r in records]), "target": np.array([r.goal_target for r in records]),
           "gm": np.array([r.gm for r in records]), "phi_g": [r.phi_g for r in records],
           "context": [r.context for r in records],
           "feature_added": np.array([r.feature_added for r in records])}
    return analysis.context_splits(run, target)


@pytest.fixture(scope="module")
def split_runs(made_once):
    """Smart C-Bandit and C-GRAIL, seeds 0-1 x 2,000 trials, once for the session."""
    def make(folder):
        runs = {}
        for system in ("smart_c_bandit", "c_grail"):
            for seed in (0, 1):
                agent = Agent(Config.preset(system), np.random.default_rng(seed), engine=compiled.ENGINE)
                runs[system, seed] = [agent.run_trial() for _ in range(2000)]
        (folder / "runs.pkl").write_bytes(pickle.dumps(runs))
    return pickle.loads((made_once("split-runs", make) / "runs.pkl").read_bytes())


@pytest.mark.long(7)
def test_the_per_context_split_measure_separates_a_restart_from_a_copy(split_runs):
    """Smart C-Bandit's split contexts start from new experts and drop below their parent
    in the same contexts; C-GRAIL's start from their parent's experts and do not."""
    change = {}
    for system in ("smart_c_bandit", "c_grail"):
        pairs = [p for seed in (0, 1) for t in range(3) for p in splits_of(split_runs[system, seed], t)]
        assert len(pairs) >= 8, system
        change[system] = np.mean([p["after"] - p["before"] for p in pairs])
    assert change["smart_c_bandit"] < -0.15 and change["c_grail"] > -0.10, change


def test_the_committed_split_measure_separates_smart_c_bandit_from_c_grail():
    measures = json.load(open(os.path.join(claims.folders()["main"], analysis.MEASURES)))
    grail = analysis.split_verdict(measures, "c_grail", 0)
    smart = analysis.split_verdict(measures, "smart_c_bandit", 0)
    assert smart["high"] < 0 < grail["high"] and grail["low"] > smart["high"]


def split_log(after: int) -> dict:
    """Goal 0: 21 attempts in the blank context, box 1 added at the 21st, then ``after``
    attempts in the child without it; every attempt a success."""
    n = analysis.SPLIT_ATTEMPTS
    total = n + 1 + after
    return {"trial": np.arange(1, total + 1), "target": np.zeros(total, int),
            "gm": np.ones(total, int), "phi_g": [""] * (n + 1) + ["1:0"] * after,
            "context": ["000000000"] * total,
            "feature_added": np.array([-1] * n + [1] + [-1] * after)}


def test_a_split_pair_needs_its_attempts_on_both_sides():
    n = analysis.SPLIT_ATTEMPTS
    assert analysis.context_splits(split_log(n - 1), 0) == []
    pairs = analysis.context_splits(split_log(n), 0)
    assert [(p["feature"], p["box_present"], p["before"], p["after"]) for p in pairs] == [(1, 0, 1.0, 1.0)]


def test_measure_of_a_folder_without_an_experiment_says_so_in_one_line(tmp_path, capsys):
    assert claims.main(["--measure", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no experiment.json" in err


def test_an_unknown_generated_block_is_named():
    text = "<!-- generated: nonesuch (x) -->\nold\n<!-- end: nonesuch -->\n"
    with pytest.raises(SystemExit, match="nonesuch"):
        claims.rewritten(text, {"claims": ""}, "README.md")


def test_the_readme_and_design_quote_the_reading_paths_line_counts():
    """The line counts README.md and docs/design.md quote are harness.reading_path's."""
    for doc in ("README.md", os.path.join("docs", "design.md")):
        text = open(os.path.join(ROOT, doc)).read()
        for name in reading_path.ALGORITHM + reading_path.WORLD:
            assert f"`{name}` ({reading_path.lines_of_code(name)})" in text, (doc, name)
        total = sum(reading_path.lines_of_code(name) for name in reading_path.ALGORITHM)
        assert f"**{total} lines of code**" in text, doc


def test_a_main_folder_that_is_not_there_is_named_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(claims, "MAIN", "no-such-scene")
    assert claims.main(["--check"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "results/no-such-scene holds no summary.json" in err


def test_a_run_time_is_quoted_from_the_record_its_measurement_wrote(tmp_path, monkeypatch, capsys):
    """Run times in the docs are blocks generated from docs/timings.json, each record written by
    `python -m harness.timing record` as it measured the command; a failing command keeps none."""
    import sys
    from harness import timing
    path = tmp_path / "timings.json"
    monkeypatch.setattr(timing, "TIMINGS", str(path))
    burn = "import time; t = time.process_time() + 0.3\nwhile time.process_time() < t: pass"
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "f").write_bytes(b"x" * 2_000_000)
    assert timing.main(["record", "burn", "--note", "a test", "--cwd", str(tmp_path), "--size", "out",
                        "--", sys.executable, "-c", burn]) == 0
    record = timing.read(str(path))["burn"]
    assert record["cpu_s"] >= 0.25 and record["wall_s"] >= record["cpu_s"] - 0.1, record
    assert record["cores"] == os.cpu_count() and record["note"] == "a test"
    said = timing.quote("burn", str(path))
    assert said.startswith(f"{record['wall_s']:.0f} s wall, {record['cpu_s']:.0f} s of CPU") and "a test" in said
    assert record["size_mb"] == 2.0 and "writing 2 MB" in said
    assert timing.main(["record", "fails", "--", sys.executable, "-c", "raise SystemExit(3)"]) == 2
    assert "exited 3; nothing kept" in capsys.readouterr().err
    assert set(timing.read(str(path))) == {"burn"}
    with pytest.raises(SystemExit, match="holds no record 'other'"):
        timing.quote("other", str(path))


def test_a_wall_time_is_rounded_before_it_is_split_into_minutes():
    """119.6 s was quoted "1:60" and 59.6 s "60 s"."""
    from harness import timing
    assert [timing.minutes(s) for s in (41.8, 59.6, 60.0, 119.6, 178.8)] == \
        ["42 s", "1:00", "1:00", "2:00", "2:59"]


def test_every_run_time_block_of_the_docs_has_its_record():
    """A doc's timing-NAME block quotes its record of docs/timings.json, or says it is not
    measured yet: a quoted time cannot outlive its measurement, nor be typed."""
    from harness import timing
    quoted = set(claims.quoted_timings())
    assert quoted >= {"suite", "quick", "protocol"}
    made = claims.blocks(claims.numbers())
    records = timing.read()
    for name in quoted:
        said = made[f"timing-{name}"]
        assert said == (f"- {timing.quote(name)}\n" if name in records else
                        f"- {name}: not measured on this code yet (`python -m harness.timing record {name} -- COMMAND`)\n")
