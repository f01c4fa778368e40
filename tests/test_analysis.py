"""The experiment's numbers: hand-made runs with known answers."""
import json

import numpy as np
import pytest

from harness import analysis


def fake_run(target, gm, feature_added, final=None):
    n = len(gm)
    return {"trial": np.arange(1, n + 1), "target": np.full(n, target), "gm": np.array(gm),
            "feature_added": np.array(feature_added), "final": final or {}}


def test_split_effect_compares_the_attempts_before_and_after_each_split():
    w = analysis.SPLIT_WINDOW
    gm = [1] * w + [0] + [0] * (w // 2) + [1] * (w // 2)        # 100% before, 50% after
    added = [-1] * w + [4] + [-1] * w
    early = [-1] * 10 + [3] + [-1] * (2 * w - 10)               # too early: no full window
    runs = [fake_run(0, gm, added), fake_run(0, gm, early)]
    assert analysis.split_effect(runs, 0) == {"splits": 1, "before": 1.0, "after": 0.5}
    assert analysis.split_effect(runs, 1)["splits"] == 0


def test_a_performance_curve_read_from_its_first_full_window_has_no_early_100_percent():
    w = analysis.ATTEMPTS_WINDOW
    gm = [1] * 10 + [0] * (w - 10) + [1] * w         # 10 early successes, then 50 of 50
    run = fake_run(0, gm, [-1] * len(gm))
    trials = len(gm)
    every = analysis.performance_curve(run, 0, trials)
    full = analysis.performance_curve(run, 0, trials, full_windows_only=True)
    ends = analysis.reading_trials(trials)
    early = ends < w
    assert early.any() and every[0] == 1.0         # 10 of 10 so far: it read 100%
    assert np.isnan(full[early]).all()
    np.testing.assert_array_equal(full[~early], every[~early])
    assert full[-1] == 1.0


def test_held_out_final_averages_seeds_and_pools_contexts():
    def final(rate, counts):
        return {"final_evaluation": {"trials_per_goal": 10, "targets": [2, 0],
                                     "goals": [{"success": 0.0, "by_own_boxes": {}},
                                               {"success": rate, "by_own_boxes": counts}]}}
    runs = [fake_run(0, [], [], final(0.8, {"000": [8, 8], "111": [2, 0]})),
            fake_run(0, [], [], final(0.6, {"000": [7, 6], "010": [3, 0]}))]
    held = analysis.held_out_final(runs, 0)
    assert held["mean"] == pytest.approx(0.7) and held["per_seed"] == [0.8, 0.6]
    assert 0.6 <= held["ci95"][0] <= 0.7 <= held["ci95"][1] <= 0.8
    assert held["by_own_boxes"] == {"000": {"attempts": 15, "success": round(14 / 15, 4)},
                                    "010": {"attempts": 3, "success": 0.0},
                                    "111": {"attempts": 2, "success": 0.0}}
    assert analysis.held_out_final(runs, 1)["mean"] == 0.0        # never discovered


def test_the_per_context_figure_draws_each_system_of_a_committed_folder(tmp_path):
    """docs/diagnosis_contexts.png's command: one bar per system and own-box combination."""
    import matplotlib.image as mpimg

    from harness import ROOT, diagnosis
    path = diagnosis.contexts_figure(f"{ROOT}/results/sealed", str(tmp_path / "c.png"))
    image = mpimg.imread(path)[..., :3]
    # SYSTEM_COLOURS' brown (C-GRAIL) and cyan (Smart C-Bandit) bars are there
    brown = np.all(np.abs(image - np.array([140, 86, 75]) / 255) < 0.02, axis=-1)
    cyan = np.all(np.abs(image - np.array([23, 190, 207]) / 255) < 0.02, axis=-1)
    assert brown.sum() > 2000 and cyan.sum() > 2000


def test_the_diagnosis_takes_the_papers_goal_numbers(capsys):
    """Goals are numbered 1-3 as in the paper wherever a person types them; others exit 2."""
    from harness import diagnosis
    for bad in ("0", "1,4", "left"):
        with pytest.raises(SystemExit) as stop:
            diagnosis.main(["capacity", "--goals", bad])
        assert stop.value.code == 2
        assert "give goal numbers 1-3" in capsys.readouterr().err
    import argparse
    assert diagnosis.goal_targets(argparse.ArgumentParser(), "1,3") == [0, 2]


def _summary(trials, c_grail, bandit, total=None):
    """A summary of C-GRAIL and the Bandit with the same held-out curve on every goal."""
    curve = lambda values: {"trials": trials, **{g: list(values) for g in analysis.PAPER_GOAL_NAMES}}  # noqa: E731
    return {"trials": total or trials[-1], "seeds": [0, 1], "scene": "sealed",
            "systems": {"c_grail": {"held_out": curve(c_grail)}, "bandit": {"held_out": curve(bandit)}}}


def test_the_lead_is_read_where_the_windowed_means_stay_above_to_the_end():
    trials = list(range(1000, 11000, 1000))
    # C-GRAIL above from the 4th evaluation, with one dip at the 8th that a 3-window mean absorbs
    c = [0.5, 0.6, 0.7, 0.9, 0.9, 0.95, 0.95, 0.8, 0.97, 0.97]
    b = [0.85] * 10
    assert analysis.lead_from(_summary(trials, c, b), window=1) == 9000
    # at 5,000: (0.7 + 0.9 + 0.9) / 3 = 0.83; at 6,000: 0.92; over the dip at 8,000: 0.90
    assert analysis.lead_from(_summary(trials, c, b), window=3) == 6000
    assert analysis.lead_from(_summary(trials, b, c), window=3) is None    # never above at the end
    one_goal_behind = _summary(trials, c, b)
    one_goal_behind["systems"]["bandit"]["held_out"]["goal 2 (centre)"] = [0.99] * 10
    assert analysis.lead_from(one_goal_behind, window=3) is None


def test_a_short_run_of_a_named_scene_says_it_is_too_short(tmp_path):
    trials = list(range(1000, 11000, 1000))
    results = tmp_path / "results"
    (results / "sealed").mkdir(parents=True)
    (results / "sealed" / "summary.json").write_text(json.dumps(
        _summary(trials, [0.5] * 5 + [0.95] * 5, [0.85] * 10)))
    out = tmp_path / "short"
    out.mkdir()
    short = _summary([500, 1000], [0.6, 0.7], [0.85, 0.85])
    note = analysis.short_run_note(short, str(out), str(results))
    # the 5-evaluation mean ending at 9,000 is (0.5 + 4 x 0.95) / 5 = 0.86 > 0.85; at 8,000, 0.77
    assert len(note) == 1 and "only from trial 9,000" in note[0] and "stopped at 1,000" in note[0]
    assert "2 seeds x 10,000 trials" in note[0]
    long_enough = _summary([10000], [0.95], [0.85], total=10000)
    assert analysis.short_run_note(long_enough, str(out), str(results)) == []
    # a scene changed on the command line is not the reference's scene: no note
    (out / "experiment.json").write_text(json.dumps({"overrides": [["scene.obstacle_prob", 0.2]]}))
    assert analysis.short_run_note(short, str(out), str(results)) == []
    (out / "experiment.json").write_text(json.dumps({"overrides": [["c_grail.goal_tau", 0.02]]}))
    assert len(analysis.short_run_note(short, str(out), str(results))) == 1
    # no reference for the scene, or no C-GRAIL in the run: no note
    assert analysis.short_run_note({**short, "scene": "pie"}, str(out), str(results)) == []
    del short["systems"]["c_grail"]
    assert analysis.short_run_note(short, str(out), str(results)) == []
