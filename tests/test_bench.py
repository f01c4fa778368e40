"""The benchmark's building blocks run and report consistent numbers (no timing asserted)."""
from harness import bench


def test_preset_run_times_every_trial_of_the_compiled_loop_and_puts_it_back():
    """The wrapper sees each timed trial's one call of the loop (so the loop's share is
    measured, not assumed), and the agent's loop is the compiled one again afterwards."""
    from compiled import engine
    kernel = engine._run_steps
    r = bench.preset_run("c_grail", trials=5, seed=1, skip=3)
    assert r["loop_calls"] == 5
    assert 0.0 < r["outside_share"] < 1.0 and r["loop_us_per_step"] > 0
    assert engine._run_steps is kernel


def test_the_reference_run_gives_the_realistic_trial_lengths():
    steps = bench.real_mean_steps()
    assert steps is not None and set(steps) == set(bench.SYSTEMS)
    assert all(1 <= s <= 700 for s in steps.values())
    assert bench.real_mean_steps("/nonexistent/summary.json") is None


def test_preset_run_measures_the_harness_costs_of_a_run():
    r = bench.preset_run("bandit", trials=5, seed=1, skip=3)
    for key in ("held_out_s", "checkpoint_agent_s", "checkpoint_row_s", "log_row_s",
                "progress_s", "log_row_in_memory_s"):
        assert r[key] >= 0.0, key
    assert r["checkpoint_agent_s"] > 0.0


def test_the_schedule_hands_each_task_to_the_first_free_core():
    assert bench.schedule([3, 3, 2, 2, 2], cores=2) == 7          # A 3+2+2, B 3+2
    assert bench.schedule([5, 1, 1, 1], cores=2) == 5              # B takes the three short
    assert bench.schedule([1, 1], cores=4) == 1


def test_the_projection_adds_up_and_counts_the_idle_tail():
    measured = {s: {"loop_us_per_step": 1.0, "outside_us_per_trial": 50.0, "held_out_s": 1e-3,
                    "checkpoint_agent_s": 0.01, "checkpoint_row_s": 1e-7, "log_row_s": 1e-6,
                    "progress_s": 5e-4, "log_row_in_memory_s": 1e-6}
                for s in bench.SYSTEMS}
    steps = {"bandit": 40, "c_transfer": 200, "smart_c_bandit": 180, "c_grail": 120}
    startup = {"main_s": 1.0, "worker_warm_s": 0.5, "worker_cold_s": 8.0}
    outputs = {"fixed_s": 5.0, "row_s": 1e-5}
    p = bench.projection(measured, steps, startup, outputs, cores=2)
    assert abs(sum(p["parts"].values()) - p["wall_s"]) < 1e-9
    assert p["parts"]["cores idle at the end"] >= -1e-9
    assert p["per_run_s"]["c_transfer"] > p["per_run_s"]["bandit"]
    # 50,000 trials x 200 steps x 1 us = 10 s of loop per C-Transfer run
    assert abs(p["per_run_s"]["c_transfer"] - p["per_run_s"]["bandit"] - 50_000 * 160e-6) < 1e-6


def test_the_trial_model_is_the_line_through_two_stretches():
    first = {"steps_per_trial": 300, "trials_per_s": 1 / (100e-6 + 300 * 1.2e-6),
             "loop_us_per_step": 1.3}
    later = {"steps_per_trial": 100, "trials_per_s": 1 / (100e-6 + 100 * 1.2e-6),
             "loop_us_per_step": 1.4}
    per_trial, per_step = bench.trial_model(first, later)
    assert abs(per_trial - 100e-6) < 1e-12 and abs(per_step - 1.2e-6) < 1e-15
    same = dict(later, steps_per_trial=105)          # too close to fit: the loop's own figure
    assert bench.trial_model(same, later)[1] == 1.4e-6
    steep = dict(first, trials_per_s=1 / (100e-6 + 300 * 3.0e-6))   # a noisy first stretch:
    per_trial, per_step = bench.trial_model(steep, later)            # the line's per-trial cost
    assert per_step == 1.4e-6 and per_trial > 0                      # would be negative


def test_the_account_of_a_measured_protocol_adds_up_to_its_wall_time(tmp_path):
    """Two workers, three runs: every second between the process's start and its last
    figure lands in one part."""
    import json
    runs = tmp_path / "runs"
    t0 = 1000.0
    top = {"process_started": t0, "sweep_started": t0 + 2, "sweep_ended": t0 + 32,
           "outputs_ended": t0 + 40, "workers": 2, "cores": 2}
    (tmp_path / "timing.json").write_text(json.dumps(top))
    for name, pid, start, end in (("c_grail-seed0", 1, t0 + 3, t0 + 20),
                                  ("bandit-seed0", 2, t0 + 3.5, t0 + 10),
                                  ("bandit-seed1", 2, t0 + 10.1, t0 + 31)):
        (runs / name).mkdir(parents=True)
        seconds = {"state": 0.1, "first trial": 1.0, "trials": (end - start) - 3.0,
                   "evaluations": 0.5, "checkpoints": 0.4, "final evaluation": 0.5,
                   "log and final.json": 0.2}
        (runs / name / "timing.json").write_text(json.dumps(
            {"started": start, "ended": end, "pid": pid, "seconds": seconds,
             "system": name.split("-")[0], "seed": 0, "trials": 100, "steps": 10_000}))
    a = bench.account(str(tmp_path), {"c_grail": 1.0, "bandit": 1.0})
    assert a["wall_s"] == 40 and a["runs"] == 3 and a["cores"] == 2
    assert abs(sum(a["parts"].values()) - 40) < 1e-9
    assert a["parts"]["analysis and figures"] == 8
    assert abs(a["parts"]["cores idle at the end"] - (12 + 1) / 2) < 1e-9   # pid 1 from 20, pid 2 from 31
    assert abs(a["parts"]["compiled loop"] - 3 * 10_000e-6 / 2) < 1e-12


def test_a_measurement_in_its_own_process_imports_the_benchmark():
    """The benchmark runs each timing in a fresh process, which must find harness.bench from
    the repository (it once imported a top-level ``bench`` that had moved into harness/)."""
    assert bench._call("real_mean_steps()") == bench.real_mean_steps()
    assert bench._call_together(["real_mean_steps()"]) == [bench.real_mean_steps()]
