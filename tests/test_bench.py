"""The benchmark's building blocks run and report consistent numbers (no timing asserted)."""
import bench


def test_preset_run_splits_a_trial_into_loop_and_outside_time():
    r = bench.preset_run("c_grail", trials=5, seed=1)
    assert r["steps_per_trial"] >= 1 and r["trials_per_s"] > 0
    assert 0.0 < r["outside_share"] < 1.0
    # The two parts add up to the whole trial time.
    whole = r["steps_per_trial"] * r["us_per_step"]
    parts = r["steps_per_trial"] * r["loop_us_per_step"] + r["outside_us_per_trial"]
    assert abs(whole - parts) <= 1e-6 * whole


def test_the_reference_run_gives_the_realistic_trial_lengths():
    steps = bench.real_mean_steps()
    assert steps is not None and set(steps) == set(bench.SYSTEMS)
    assert all(1 <= s <= 700 for s in steps.values())
    assert bench.real_mean_steps("/nonexistent/summary.json") is None
