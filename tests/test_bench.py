"""The benchmark's building blocks run and report consistent numbers (no timing asserted)."""
import bench


def test_preset_run_times_every_trial_of_the_compiled_loop_and_puts_it_back():
    """The wrapper sees each timed trial's one call of the loop (so the loop's share is
    measured, not assumed), and the agent's loop is the compiled one again afterwards."""
    import cgrail
    compiled = cgrail._run_steps
    r = bench.preset_run("c_grail", trials=5, seed=1, skip=3)
    assert r["loop_calls"] == 5
    assert 0.0 < r["outside_share"] < 1.0 and r["loop_us_per_step"] > 0
    assert cgrail._run_steps is compiled


def test_the_reference_run_gives_the_realistic_trial_lengths():
    steps = bench.real_mean_steps()
    assert steps is not None and set(steps) == set(bench.SYSTEMS)
    assert all(1 <= s <= 700 for s in steps.values())
    assert bench.real_mean_steps("/nonexistent/summary.json") is None
