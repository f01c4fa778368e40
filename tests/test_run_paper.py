"""The experiment harness: bad input, outputs, checkpoints, kill-and-resume, dask."""
import dataclasses
import functools
import glob
import gzip
import json
import math
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import compiled
import run_paper
from cgrail import SYSTEMS, Agent, Config
from harness import checkpoint, experiment

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A final evaluation of 4 attempts per goal: the default 1,000 took most of a tiny run.
TINY = ["--systems", "c_grail,bandit", "--seeds", "1", "--trials", "120",
        "--checkpoint-every", "40", "--eval-every", "60", "--eval-trials", "2",
        "--final-eval-trials", "4", "--jobs", "1", "--no-progress"]


def cli(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), *args],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def log_text(out, system, seed=0):
    with gzip.open(os.path.join(out, "runs", f"{system}-seed{seed}", "log.csv.gz"), "rt") as f:
        return f.read()


@pytest.mark.parametrize("args,message", [
    (["--systems", "c_grail,grail"], "unknown system"),
    (["--systems", "c_grail,bandit,c_grail"], "--systems: c_grail given more than once"),
    (["--trials", "0"], "--trials must be positive"),
    (["--seeds", "-2"], "--seeds must be positive"),
    (["--jobs", "0"], "--jobs"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be positive"),
    (["--jobs", "-3"], "--jobs must be a positive count or -1"),
    (["--scene", "moon"], "unknown scene 'moon'"),
    (["--set", "detector_proximty=3"], "no field 'detector_proximty' in Config"),
    (["--set", "c_grial.chi_window=3"], "neither a system"),
    (["--set", "scene.obstacle_prob=1.5"], "obstacle_prob must be a number in [0, 1], got 1.5"),
    (["--set", "chi_window=-1"], "chi_window must be a positive integer, got -1"),
    (["--set", "chi_window"], "expected FIELD=VALUE"),
    (["--set", "c_grail.system=bandit"], "a run's systems are chosen with --systems"),
    # switches: a stated set of words, nothing else
    (["--set", "transfer=maybe"], "--set transfer=maybe: transfer is a switch: write one of "
                                  "true/yes/on/1/false/no/off/0"),
    (["--set", "c_grail.inherit_at_split=2"], "inherit_at_split is a switch"),
    # a switch read right, then refused where it would make the label lie
    (["--systems", "c_grail", "--set", "transfer=no"],
     "system 'c_grail' is context_detection='smart' with transfer=True, got context_detection="
     "'smart' with transfer=False: those are the switches of 'smart_c_bandit'"),
    (["--set", "transfer=off"], "no compared system has these switches"),
    # numbers: words too, then the field's own range
    (["--set", "goal_tau=abc"], "--set goal_tau=abc: goal_tau takes a number"),
    (["--set", "gamma=nan"], "gamma must be a number in [0, 1], got nan"),
    (["--set", "noise_sd=inf"], "noise_sd must be a finite number >= 0, got inf"),
    (["--set", "lr_actor=Infinity"], "lr_actor must be a finite number >= 0, got inf"),
    (["--set", "detector_proximity_px=nan"], "detector_proximity_px must be a number > 0, or inf"),
    (["--set", "delta_c_window=2.5"], "delta_c_window must be a positive integer, got 2.5"),
    (["--set", "scene.obstacle_prob=abc"], "--set scene.obstacle_prob=abc: obstacle_prob takes "
                                           "a number"),
    (["--set", "scene.camera_x_range=(0.1, 0.1)"], "camera_x_range must be (low, high) with "
                                                   "low < high"),
    (["--set", "scene.boxes=[1, 2"], "boxes takes a Python tuple literal"),
    # folders and clusters
    (["--out", ""], "--out must name a folder, got an empty string"),
    (["--scheduler", "localhost:8786"], "--scheduler localhost:8786: a scheduler needs "
                                        "--backend dask (--backend loky runs on this machine)"),
    (["--backend", "dask", "--scheduler", "localhost:nonsense"],
     "--scheduler localhost:nonsense: expected tcp://HOST:PORT or HOST:PORT"),
    (["--backend", "dask", "--scheduler", "http://127.0.0.1:8787"],
     "expected tcp://HOST:PORT or HOST:PORT (http:// is the dashboard's address"),
])
def test_bad_input_exits_2_with_a_clear_message(tmp_path, capsys, args, message):
    out = [] if "--out" in args else ["--out", str(tmp_path / "x")]
    assert run_paper.main([*args, *out]) == 2
    err = capsys.readouterr().err
    assert err.startswith("run_paper.py: error: ") and err.count("\n") == 1
    assert message in err
    assert not (tmp_path / "x").exists()


def test_the_untested_ray_backend_is_no_longer_offered(capsys):
    """--backend ray was offered untested (issue 42): a local ray cluster failed to start
    here (its GCS unreachable after 60 s), so the option went, with its extra."""
    with pytest.raises(SystemExit) as stop:
        run_paper.build_parser().parse_args(["--backend", "ray"])
    assert stop.value.code == 2
    assert "argument --backend: invalid choice: 'ray' (choose from 'loky', 'dask')" in capsys.readouterr().err
    assert "ray" not in open(os.path.join(ROOT, "pyproject.toml")).read().replace("cosmic-ray", "")


def test_bad_input_from_the_command_line_gets_no_traceback(tmp_path):
    result = cli("--set", "goal_tau=abc", "--out", str(tmp_path / "x"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "goal_tau takes a number" in result.stderr


def test_switch_words_and_number_words_are_read_by_the_fields_kind():
    words = {"true": True, "Yes": True, "ON": True, "1": True,
             "false": False, "no": False, "Off": False, "0": False}
    for word, value in words.items():
        assert run_paper.parse_override(f"c_grail.inherit_at_split={word}") == (
            "c_grail.inherit_at_split", value)
    assert run_paper.parse_override("detector_proximity_px=inf") == ("detector_proximity_px", math.inf)
    assert run_paper.parse_override("detector_proximity_px=Infinity")[1] == math.inf
    assert math.isnan(run_paper.parse_override("gamma=NaN")[1])
    assert run_paper.parse_override("chi_window=10") == ("chi_window", 10)          # an int for an int field
    assert run_paper.parse_override("goal_tau=1e-3") == ("goal_tau", 0.001)
    assert run_paper.parse_override("motivation_signal=signed") == ("motivation_signal", "signed")
    assert run_paper.parse_override("scene.camera_y_range=(-0.3, 0.3)") == (
        "scene.camera_y_range", (-0.3, 0.3))
    help_text = run_paper.build_parser().format_help().replace("\n", " ")
    assert "true/yes/on/1/false/no/off/0" in " ".join(help_text.split())


def test_quick_is_c_grail_against_the_bandit_and_the_paper_protocol_every_system():
    parse = lambda *a: run_paper.experiment_from_args(run_paper.build_parser().parse_args(list(a)))  # noqa: E731
    out, quick = parse("--quick")
    assert out == os.path.join("results", "run-quick")
    assert quick.systems == ("c_grail", "bandit") and quick.seeds == (0, 1, 2, 3)
    assert quick.trials == 30_000 and quick.final_eval_trials == 500
    assert parse("--quick", "--systems", "smart_c_bandit")[1].systems == ("smart_c_bandit",)
    _, paper = parse()
    assert paper.systems == tuple(SYSTEMS) and paper.seeds == tuple(range(10)) and paper.trials == 50_000


def test_a_switch_given_as_no_reaches_the_run_as_false(tmp_path):
    out = str(tmp_path / "res")
    args = ["--systems", "c_grail", "--seeds", "1", "--trials", "5", "--eval-every", "0",
            "--final-eval-trials", "0", "--set", "c_grail.inherit_at_split=no", "--out", out]
    _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(args))
    assert exp.config("c_grail").inherit_at_split is False
    experiment.prepare(out, exp)
    held = json.load(open(os.path.join(out, "experiment.json")))
    assert held["configs"]["c_grail"]["inherit_at_split"] is False


@pytest.mark.long(12)
def test_tiny_sweep_writes_every_output_and_refuses_another_experiment(tmp_path):
    out = str(tmp_path / "res")
    result = cli(*TINY, "--out", out)
    assert result.returncode == 0, result.stderr
    for name in ("experiment.json", "summary.json", "comparison.md", "fig3_performance.png",
                 "contexts_per_goal.png", "held_out_evaluation.png", "goal1_c_grail.png"):
        assert os.path.exists(os.path.join(out, name)), name
    summary = json.load(open(os.path.join(out, "summary.json")))
    goal1 = summary["systems"]["c_grail"]["goals"]["goal 1 (left)"]
    assert {"performance_mean", "performance_ci95", "trials_to_reach", "final_performance",
            "contexts_per_seed", "experts_per_seed", "transfers_per_seed"} <= set(goal1)
    assert len(goal1["performance_mean"]) == 12          # one reading per 10 trials
    assert summary["systems"]["bandit"]["held_out"]["trials"] == [60, 120]
    rows = log_text(out, "c_grail").splitlines()
    assert len(rows) == 121 and rows[0].startswith("trial,goal,goal_target,context,phi_g")
    assert "| paper | ours | verdict |" in open(os.path.join(out, "comparison.md")).read()
    # The printed findings name the goals as the paper does.
    assert "per goal (goal 1 (left) / goal 2 (centre) / goal 3 (right))" in result.stdout
    # ... and say that 120 trials are too short to show the paper's result in this scene.
    assert "Too short to show the paper's result in this scene" in result.stdout
    # The same folder, another experiment: refused, nothing touched.
    before = open(os.path.join(out, "experiment.json")).read()
    result = cli(*TINY[:-1], "--trials", "200", "--out", out)
    assert result.returncode == 2 and "holds a different experiment" in result.stderr
    assert "trials" in result.stderr
    assert open(os.path.join(out, "experiment.json")).read() == before
    # A non-empty folder without experiment.json is refused too.
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine")
    assert cli(*TINY, "--out", str(stray)).returncode == 2
    assert (stray / "notes.txt").read_text() == "mine"


@pytest.mark.long(4)
def test_scene_and_numbers_chosen_on_the_command_line_reach_the_runs(tmp_path):
    out = str(tmp_path / "pie")
    args = ["--systems", "c_grail,smart_c_bandit", "--seeds", "1", "--trials", "60",
            "--eval-every", "0", "--final-eval-trials", "5", "--jobs", "1", "--no-progress",
            "--scene", "pie", "--set", "scene.obstacle_prob=0.2", "--set", "detector_proximity_px=inf",
            "--set", "c_grail.inherit_at_split=false", "--no-figures", "--out", out]
    result = cli(*args)
    assert result.returncode == 0, result.stderr
    assert f"python -m harness.plots results {out} draws them" in result.stdout
    assert not glob.glob(os.path.join(out, "*.png"))                      # --no-figures
    held = json.load(open(os.path.join(out, "experiment.json")))
    assert held["scene_name"] == "pie" and held["scene"]["obstacle_prob"] == 0.2
    assert held["scene"]["target_centres"][0] == [-0.392, -0.12, 0.208]
    assert held["configs"]["c_grail"]["inherit_at_split"] is False
    assert held["configs"]["smart_c_bandit"]["detector_proximity_px"] == float("inf")
    assert held["configs"]["c_grail"]["detector_proximity_px"] == float("inf")
    final = json.load(open(os.path.join(out, "runs", "c_grail-seed0", "final.json")))
    evaluation = final["final_evaluation"]
    assert evaluation["trials_per_goal"] == 5 and len(evaluation["goals"]) == len(final["goals"])
    for goal in evaluation["goals"]:
        assert sum(n for n, _ in goal["by_own_boxes"].values()) == 5
        assert goal["success"] == sum(w for _, w in goal["by_own_boxes"].values()) / 5
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert summary["scene"] == "pie" and len(summary["ceilings"]) == 3
    assert "the 'pie' scene" in open(os.path.join(out, "comparison.md")).read()


def prepared(out, args=TINY):
    """The folder of the experiment ``args`` describe, created as run_paper would."""
    _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(args))
    experiment.prepare(out, exp)
    return exp


@pytest.mark.long(6)
def test_an_output_folder_that_cannot_be_created_is_named(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    for out in (str(blocker / "res"), "/proc/cgrail-results"):
        result = cli(*TINY, "--out", out)
        assert result.returncode == 2, result.stderr
        assert out in result.stderr and "Traceback" not in result.stderr
    assert f"{blocker} is a file, not a folder" in cli(*TINY, "--out", str(blocker / "res")).stderr
    assert not os.path.exists("/proc/cgrail-results")
    assert run_paper.main([*TINY, "--out", str(blocker)]) == 2         # --out is the file
    assert f"--out {blocker} exists and is not a folder" in capsys.readouterr().err


def test_a_write_failing_mid_run_is_named_and_leaves_no_half_file(tmp_path):
    out = str(tmp_path / "res")
    prepared(out)
    (tmp_path / "res" / "runs").write_text("a file where the runs' folder should be")
    result = cli(*TINY, "--out", out)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert os.path.join(out, "runs") in result.stderr
    assert sorted(os.listdir(out)) == [".lock", "experiment.json", "runs"]


def test_a_second_invocation_on_the_same_folder_refuses(tmp_path):
    out = str(tmp_path / "res")
    prepared(out)
    with experiment.FolderLock(out):                        # as a first run_paper.py would
        result = cli(*TINY, "--out", out)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert os.path.join(out, ".lock") in result.stderr and "in use" in result.stderr
    assert not os.path.exists(os.path.join(out, "runs"))     # nothing computed


@pytest.mark.long(12)
def test_an_unreachable_dask_scheduler_is_named_quickly_and_nothing_is_written(tmp_path):
    pytest.importorskip("dask.distributed")
    out = str(tmp_path / "res")
    start = time.time()
    result = cli(*TINY, "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9", "--out", out)
    assert time.time() - start < 30
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "tcp://127.0.0.1:9" in result.stderr
    assert not os.path.exists(out)


def test_the_progress_of_a_killed_run_restarts_from_its_checkpoint(tmp_path):
    out = str(tmp_path / "res")
    exp = prepared(out)
    state = experiment.fresh_state(exp, "c_grail", 0)
    for _ in range(60):
        state["log"].append(experiment.log_row(state["agent"].run_trial()))
    experiment.make_run_dir(out, "c_grail", 0)
    experiment.save_checkpoint(out, state)
    experiment.write_progress(out, "c_grail", 0, 90)       # it ran on to 90, then was killed
    run_paper.reset_progress(out, [("c_grail", 0), ("bandit", 0)])
    assert experiment.read_progress(out, "c_grail", 0) == 60
    assert experiment.read_progress(out, "bandit", 0) == 0
    # A run never started gets no folder before its task: --seeds 100000 made 25,154 of
    # them in 120 s of silence before the progress bar.
    assert not os.path.exists(experiment.run_dir(out, "bandit", 0))


# A sweep of two runs on two workers, long enough to be stopped in its middle: its runs end
# about a second after their first checkpoint here (at 700 trials, 0.4 s: the kill 0.3 s
# after that checkpoint came too late once the step loop got faster).
SWEEP_TRIALS = 2000
SWEEP = ["--systems", "c_grail,smart_c_bandit", "--seeds", "1", "--trials", str(SWEEP_TRIALS),
         "--checkpoint-every", "100", "--eval-every", "350", "--eval-trials", "2",
         "--final-eval-trials", "5", "--jobs", "2", "--no-progress", "--no-figures"]
SWEEP_SYSTEMS = ("c_grail", "smart_c_bandit")


@pytest.fixture(scope="module")
def uninterrupted_sweep(made_once):
    def make(folder):
        result = cli(*SWEEP, "--out", str(folder / "res"))
        assert result.returncode == 0, result.stderr
    return str(made_once("uninterrupted-sweep", make) / "res")


def folder_state(out):
    """Every file below ``out`` (hidden ones too) with its size and modification time."""
    files = glob.glob(os.path.join(out, "**"), recursive=True) + \
        glob.glob(os.path.join(out, "**", ".*"), recursive=True)
    return {f: (os.stat(f).st_size, os.stat(f).st_mtime_ns) for f in files if os.path.isfile(f)}


def child_processes(pid):
    """The pids of a process's children (Linux's /proc)."""
    return [int(k) for path in glob.glob(f"/proc/{pid}/task/*/children")
            for k in open(path).read().split()]


def alive(pid):
    """The process exists and is not a zombie (ended, not yet reaped)."""
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def stopped_mid_sweep(out, how, to_group):
    """Start the sweep, wait for its first checkpoint and a little more, stop its main
    process with ``how`` (to it alone, or to its process group as a terminal does), then
    check that no process of the run lives on and that nothing in the folder changes."""
    stderr = open(f"{out}.stderr", "w+")         # a file: a pipe would wait for the helpers
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "run_paper.py"), *SWEEP,
                             "--out", out], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=stderr, start_new_session=True)
    deadline = time.time() + 300
    while not glob.glob(os.path.join(out, "runs", "*", "checkpoint.npz")) and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(0.3)
    helpers = child_processes(proc.pid)            # the workers and loky's helpers
    assert len(helpers) >= 2
    (os.killpg if to_group else os.kill)(proc.pid, how)
    proc.wait(timeout=60)
    after_kill = folder_state(out)
    deadline = time.time() + 5                   # issue 36: 5 s at most, every helper
    while any(alive(pid) for pid in helpers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(alive(pid) for pid in helpers), "a process of the run outlived its main"
    time.sleep(1)         # a writer left alive would checkpoint within it (every 0.1-0.3 s)
    assert folder_state(out) == after_kill, "something wrote into the folder after the kill"
    assert not any(experiment.run_finished(out, system, 0) for system in SWEEP_SYSTEMS), \
        "the sweep ended before the kill"
    stderr.seek(0)
    return proc.returncode, stderr.read()


@pytest.mark.long(16)
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_main_leaves_no_writer_and_the_rerun_resumes_to_identical_logs(
        tmp_path, uninterrupted_sweep, how):
    out = str(tmp_path / "res")
    code, stderr = stopped_mid_sweep(out, how, to_group=False)
    assert code == (-9 if how == signal.SIGKILL else 143)
    if how == signal.SIGTERM:                       # stopped cleanly: one line, no leftovers
        assert stderr.startswith("run_paper.py: stopped by SIGTERM at ") and stderr.count("\n") == 1
        assert not glob.glob(os.path.join(out, "**", "*.cgrail-tmp*"), recursive=True)
    saved = {system: experiment.load_checkpoint(out, system, 0)["agent"].trial
             for system in SWEEP_SYSTEMS if os.path.exists(experiment.checkpoint_path(out, system, 0))}
    assert saved and all(0 < trial < SWEEP_TRIALS for trial in saved.values())
    result = cli(*SWEEP, "--out", out)               # the same command resumes
    assert result.returncode == 0, result.stderr
    assert not glob.glob(os.path.join(out, "**", "*.cgrail-tmp*"), recursive=True)
    for system in SWEEP_SYSTEMS:
        assert log_text(out, system) == log_text(uninterrupted_sweep, system)
        a = json.load(open(experiment.final_path(uninterrupted_sweep, system, 0)))
        b = json.load(open(experiment.final_path(out, system, 0)))
        # Resumed, not restarted, by this invocation alone: from the checkpoint the kill left.
        assert a.pop("started_at") == [0]
        assert b.pop("started_at") == [0] + ([saved[system]] if system in saved else [])
        assert a == b


@pytest.mark.long(6)
@pytest.mark.parametrize("how,code", [(signal.SIGINT, 130), (signal.SIGHUP, 129)],
                         ids=["SIGINT", "SIGHUP"])
def test_ctrl_c_or_a_closed_terminal_stops_the_run_with_one_line_and_no_leftovers(
        tmp_path, how, code):
    """Ctrl-C and a closed terminal signal the whole foreground process group."""
    out = str(tmp_path / "res")
    returncode, stderr = stopped_mid_sweep(out, how, to_group=True)
    assert returncode == code
    name = signal.Signals(how).name
    assert stderr.startswith(f"run_paper.py: stopped by {name} at ") and stderr.count("\n") == 1
    assert f"runs finished) in {out}; run the same command again to resume" in stderr
    assert not glob.glob(os.path.join(out, "**", "*.cgrail-tmp*"), recursive=True)
    assert glob.glob(os.path.join(out, "runs", "*", "checkpoint.npz"))


@pytest.mark.long(6)
def test_corrupt_checkpoint_is_reported_and_kept(tmp_path, capsys):
    out = str(tmp_path / "res")
    exp_args = TINY[:]
    assert cli(*exp_args, "--no-figures", "--out", out).returncode == 0
    folder = os.path.join(out, "runs", "bandit-seed0")
    os.remove(os.path.join(folder, "final.json"))            # pretend it was unfinished
    ckpt = os.path.join(folder, "checkpoint.npz")
    with open(ckpt, "wb") as f:
        f.write(b"not a pickle")
    result = cli(*exp_args, "--out", out)
    assert result.returncode == 2                            # a bad file given: input error
    assert ckpt in result.stderr and "corrupt" in result.stderr
    assert open(ckpt, "rb").read() == b"not a pickle"       # never silently overwritten
    whole = open(os.path.join(out, "runs", "c_grail-seed0", "checkpoint.npz"), "rb").read()
    with open(ckpt, "wb") as f:                              # a truncated one
        f.write(whole[:len(whole) // 2])
    assert run_paper.main([*exp_args, "--out", out]) == 2
    assert ckpt in capsys.readouterr().err


def test_held_out_evaluation_leaves_the_agent_untouched():
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(1), engine=compiled.ENGINE)
    for _ in range(150):
        agent.run_trial()
    assert agent.known_goals
    before = pickle.dumps(agent)
    rates = experiment.held_out_evaluation(agent, np.random.default_rng(9), 3)
    assert len(rates) == len(agent.known_goals) and all(0 <= r <= 1 for r in rates)
    assert pickle.dumps(agent) == before


@pytest.mark.long(12)
def test_dask_backend_gives_results_identical_to_loky(tmp_path):
    pytest.importorskip("dask.distributed")
    args = ["--systems", "bandit,smart_c_bandit", "--seeds", "1", "--trials", "80",
            "--checkpoint-every", "40", "--eval-every", "0", "--final-eval-trials", "4",
            "--jobs", "2", "--no-progress", "--no-figures"]
    loky, dask = str(tmp_path / "loky"), str(tmp_path / "dask")
    assert cli(*args, "--out", loky).returncode == 0
    result = cli(*args, "--backend", "dask", "--out", dask)
    assert result.returncode == 0, result.stderr
    for system in ("bandit", "smart_c_bandit"):
        assert log_text(dask, system) == log_text(loky, system)


def test_the_scheduling_order_names_every_system_once():
    from cgrail import SYSTEMS
    assert sorted(run_paper.LONGEST_FIRST) == sorted(SYSTEMS)


def test_a_log_row_is_the_record_as_a_tuple():
    agent = Agent(Config.preset("c_grail"), np.random.default_rng(2), engine=compiled.ENGINE)
    for _ in range(30):
        record = agent.run_trial()
        assert experiment.log_row(record) == dataclasses.astuple(record)


def test_the_code_hash_ignores_docstrings_and_comments_but_not_code(tmp_path):
    import shutil
    here = experiment.ROOT
    for name in (*experiment.CODE_FILES, *experiment.CODE_FUNCTIONS):
        os.makedirs(os.path.dirname(tmp_path / name), exist_ok=True)
        shutil.copy(os.path.join(here, name), tmp_path / name)
    original = experiment.code_hash(str(tmp_path))
    assert original == experiment.code_hash()
    source = (tmp_path / "actor_critic.py").read_text()
    edited = source.replace('"""An expert\'s equations', '"""Edited. An expert\'s equations', 1)
    edited = edited.replace("\nRBF_PER_DIM = 5 ", "\n# a comment\nRBF_PER_DIM = 5 ", 1)
    assert edited != source
    (tmp_path / "actor_critic.py").write_text(edited)
    assert experiment.code_hash(str(tmp_path)) == original
    (tmp_path / "actor_critic.py").write_text(source.replace("RBF_PER_DIM = 5 ", "RBF_PER_DIM = 6 ", 1))
    assert experiment.code_hash(str(tmp_path)) != original
    (tmp_path / "actor_critic.py").write_text(source)
    # the held-out trials (issue 42: a resume mixed two versions of them), and of run_paper.py
    # the loop of a run's trials, not its command line
    held_out = (tmp_path / "harness" / "experiment.py").read_text()
    (tmp_path / "harness" / "experiment.py").write_text(held_out.replace(
        "            phi = agent.scene.sample_context(rng)\n",
        "            rng.random()\n            phi = agent.scene.sample_context(rng)\n", 1))
    assert experiment.code_hash(str(tmp_path)) != original
    (tmp_path / "harness" / "experiment.py").write_text(held_out)
    cli_source = (tmp_path / "run_paper.py").read_text()
    (tmp_path / "run_paper.py").write_text(cli_source.replace("PROGRESS_EVERY = ", "UNUSED = 1\nPROGRESS_EVERY = ", 1))
    assert experiment.code_hash(str(tmp_path)) == original
    (tmp_path / "run_paper.py").write_text(cli_source.replace("                log.append(ex.log_row(record))",
                                                              "                log.append(ex.log_row(record))\n                agent.rng.random()", 1))
    assert experiment.code_hash(str(tmp_path)) != original


def test_the_same_log_is_the_same_bytes(tmp_path):
    """No file name nor time in the gzip header: a rerun's identical log is an identical file."""
    rows = [(1, "goal", 0.5), (2, "timeout", 0.25)]
    a, b = str(tmp_path / "a.csv.gz"), str(tmp_path / "sub-b.csv.gz")
    experiment.write_log(a, rows)
    experiment.write_log(b, rows)
    assert open(a, "rb").read() == open(b, "rb").read()
    assert [r["trial"] for r in experiment.read_log(a)] == ["1", "2"]


def ended_process_pid():
    """The pid of a process that has ended (and been reaped)."""
    done = subprocess.Popen(["true"])
    done.wait()
    return done.pid


def test_a_task_whose_main_has_ended_writes_nothing(tmp_path):
    out = str(tmp_path / "res")
    exp = prepared(out)
    gone = run_paper.MainProcess(socket.gethostname(), ended_process_pid())
    with pytest.raises(run_paper.MainProcessGone, match=f"pid {gone.pid}"):
        run_paper.advance_run(out, "bandit", 0, exp, gone)
    assert not os.path.exists(experiment.run_dir(out, "bandit", 0))     # not even its folder
    run_paper.MainProcess.this().check_alive()                         # the main itself
    run_paper.MainProcess("another-machine", gone.pid).check_alive()   # cannot tell: goes on


def test_a_run_has_one_writer_at_a_time(tmp_path):
    out = str(tmp_path / "res")
    experiment.make_run_dir(out, "c_grail", 0)
    with experiment.RunLock(out, "c_grail", 0):                 # a writer still alive
        start = time.time()
        with pytest.raises(experiment.ResultsError, match="c_grail-seed0 is still being written"):
            with experiment.RunLock(out, "c_grail", 0, wait=0.3):
                pass
        assert time.time() - start >= 0.3                       # it waited for it first
    with experiment.RunLock(out, "c_grail", 0, wait=0):         # gone: the lock is free
        pass


def test_temporary_files_go_with_an_interrupted_write_and_a_killed_writers_are_removed(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    dead = ended_process_pid()
    for name in (f"checkpoint.npz.cgrail-tmp{dead}", f"progress.txt.cgrail-tmp{os.getpid()}",
                 "notes.tmp", "log.csv.gz"):
        (folder / name).write_text("x")
    experiment.remove_temporary_files(str(folder))
    assert sorted(os.listdir(folder)) == ["log.csv.gz", "notes.tmp"]

    def interrupted(f):
        f.write(b"half")
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        experiment.save_atomically(str(folder / "final.json"), interrupted)
    assert sorted(os.listdir(folder)) == ["log.csv.gz", "notes.tmp"]


# --------------------------------------------------------------------------- doors of issue 27
# A finished folder of two tiny runs, made in this process (--jobs 1 runs the tasks here).
FINISHED = ["--systems", "c_grail", "--seeds", "2", "--trials", "40", "--checkpoint-every", "40",
            "--eval-every", "0", "--final-eval-trials", "5", "--jobs", "1", "--no-progress"]


@pytest.fixture(scope="module")
def finished_folder(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("finished") / "res")
    _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(FINISHED))
    experiment.prepare(out, exp)
    for system, seed in exp.runs():
        run_paper.advance_run(out, system, seed, exp)
    return out


def copy_of_folder(folder, to, leave_out=()):
    import shutil
    shutil.copytree(folder, to, ignore=shutil.ignore_patterns(".lock", *leave_out))
    return str(to)


def edit_final(folder, seed, edit):
    path = experiment.final_path(folder, "c_grail", seed)
    final = json.load(open(path))
    edit(final)
    json.dump(final, open(path, "w"))


def regenerate(folder, *args):
    return run_paper.main(["--regenerate", folder, "--jobs", "1", "--no-progress", *args])


def test_regenerate_verifies_the_runs_present_against_their_final_json(finished_folder, tmp_path, capsys):
    """Runs present were reported present without a look: a junk log, a final.json edited."""
    junk_log = copy_of_folder(finished_folder, tmp_path / "junk-log")
    experiment.write_log(experiment.log_path(junk_log, "c_grail", 1), [(1, "junk")])
    assert regenerate(junk_log) == 2
    err = capsys.readouterr().err
    assert "c_grail seed 1" in err and "log.csv.gz does not match final.json: log_sha256: " in err
    assert "present" not in err and "Traceback" not in err
    edited = copy_of_folder(finished_folder, tmp_path / "edited")
    edit_final(edited, 0, lambda f: f["goals"][0].update(contexts=99))
    assert regenerate(edited) == 2
    err = capsys.readouterr().err
    assert "c_grail seed 0" in err and "checkpoint.npz is not the final state" in err
    assert "goals[0].contexts: " in err and " (checkpoint) vs 99 (final.json)" in err
    assert regenerate(finished_folder) == 0                  # the genuine ones pass
    assert capsys.readouterr().out.count("both match its final.json") == 2


def test_a_rerun_that_differs_names_the_first_differing_field(finished_folder, tmp_path, capsys):
    """Not two equal hashes printed as "a difference": the field that differs, both values."""
    clone = copy_of_folder(finished_folder, tmp_path / "clone", ("log.csv.gz", "checkpoint.npz"))
    edit_final(clone, 0, lambda f: f["final_evaluation"].update(trials_per_goal=4))
    assert regenerate(clone, "--seeds", "1") == 2
    err = capsys.readouterr().err
    assert "c_grail seed 0 rerun differs" in err
    assert "final_evaluation.trials_per_goal: 5 (rerun) vs 4 (committed)" in err
    assert "sha256" not in err
    assert experiment.first_difference({"a": [1, {"b": 2}]}, {"a": [1, {"b": 2}]}) is None
    assert experiment.first_difference({"a": [1, 2]}, {"a": [1, 2, 3]}) == ("a (its length)", 2, 3)
    assert experiment.first_difference({"a": True}, {"a": 1}) == ("a", True, 1)


def test_a_folder_whose_finished_runs_lack_their_logs_is_refused_naming_regenerate(
        finished_folder, tmp_path, capsys):
    """run_paper.py --out on a committed folder (final.json, no logs) took the runs as
    finished and failed in the analysis: FileNotFoundError."""
    clone = copy_of_folder(finished_folder, tmp_path / "clone", ("log.csv.gz", "checkpoint.npz"))
    before = folder_state(clone)
    assert run_paper.main([*FINISHED, "--out", clone]) == 2
    err = capsys.readouterr().err
    assert "2 of the 2 finished runs" in err and "c_grail seed 0, c_grail seed 1" in err
    assert f"python run_paper.py --regenerate {clone}" in err and err.count("\n") == 1
    assert {f: v for f, v in folder_state(clone).items() if not f.endswith(".lock")} == before
    junk = copy_of_folder(finished_folder, tmp_path / "junk")      # a resume checks them too
    experiment.write_log(experiment.log_path(junk, "c_grail", 0), [(1, "junk")])
    assert run_paper.main([*FINISHED, "--out", junk]) == 2
    assert "c_grail seed 0" in capsys.readouterr().err


@pytest.mark.parametrize("make,message", [
    (lambda p: p / "missing", "no such folder (a results folder of run_paper.py)"),
    (lambda p: (p / "a-file").write_text("x") and p / "a-file", "is a file, not a results folder"),
    (lambda p: (p / "empty").mkdir() or p / "empty", "is not a results folder of run_paper.py "
                                                     "(it holds no experiment.json)"),
    (lambda p: (p / "bad").mkdir() or (p / "bad" / "experiment.json").write_text("{}") and p / "bad",
     "is not an experiment.json of run_paper.py (KeyError"),
], ids=["missing", "file", "empty", "bad-experiment-json"])
def test_regenerate_refuses_a_path_that_is_not_a_results_folder(tmp_path, capsys, make, message):
    folder = str(make(tmp_path))
    assert regenerate(folder) == 2
    err = capsys.readouterr().err
    assert err.startswith("run_paper.py: error: ") and message in err and err.count("\n") == 1


def test_regenerate_honours_seeds_and_first_seed_and_refuses_other_options(
        finished_folder, tmp_path, capsys):
    clone = copy_of_folder(finished_folder, tmp_path / "clone", ("log.csv.gz", "checkpoint.npz"))
    assert regenerate(clone, "--first-seed", "1") == 0
    assert "c_grail seed 1: regenerated" in capsys.readouterr().out
    assert not os.path.exists(experiment.log_path(clone, "c_grail", 0))     # seed 0 left alone
    assert os.path.exists(experiment.log_path(clone, "c_grail", 1))
    for args, message in ((["--seeds", "4"], "seed 2, seed 3: not in"),
                          (["--first-seed", "5"], "--first-seed 5: not in"),
                          (["--systems", "bandit"], "bandit: not in"),
                          (["--trials", "10", "--set", "gamma=0.5"], "--trials, --set: not with "
                                                                     "--regenerate"),
                          # issue 36: zeros read as absent, and --jobs unchecked
                          (["--eval-every", "0", "--final-eval-trials", "0"],
                           "--eval-every, --final-eval-trials: not with --regenerate"),
                          (["--jobs", "0"], "--jobs must be a positive count or -1 (all cores), got 0"),
                          (["--jobs", "-5"], "--jobs must be a positive count or -1 (all cores), got -5")):
        assert regenerate(clone, *args) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
        if "not in" in message:                          # what the folder holds, listed
            assert f"{clone} holds c_grail with seeds 0, 1" in err


def test_regenerate_holds_the_folders_lock_and_removes_a_killed_ones_temporary_folder(
        finished_folder, tmp_path, capsys, monkeypatch):
    """Two --regenerate of one folder both computed; a killed one left .regenerate-XXXX
    (1.7 MB) beside the folder for good; an unwritable parent gave an OSError traceback."""
    clone = copy_of_folder(finished_folder, tmp_path / "clone", ("log.csv.gz", "checkpoint.npz"))
    with experiment.FolderLock(clone):                      # another run_paper.py computes
        assert regenerate(clone, "--first-seed", "1") == 2
    err = capsys.readouterr().err
    assert "in use by another run_paper.py" in err and err.count("\n") == 1
    assert not os.path.exists(experiment.log_path(clone, "c_grail", 1))
    stale = tmp_path / f".regenerate-clone.{ended_process_pid()}"     # a killed one's
    (stale / "c_grail" / "runs").mkdir(parents=True)
    other = tmp_path / ".regenerate-clone-2.12"             # another folder's: kept
    other.mkdir()
    real_mkdir = os.mkdir

    def unwritable_parent(path, *args):
        if os.path.basename(path).startswith(".regenerate-"):
            raise PermissionError(13, "Permission denied", path)
        return real_mkdir(path, *args)
    monkeypatch.setattr(os, "mkdir", unwritable_parent)
    assert regenerate(clone, "--first-seed", "1") == 2
    err = capsys.readouterr().err
    assert f"cannot regenerate {clone}: its reruns are computed in a temporary folder beside it, " \
           f"and {tmp_path} does not take one (Permission denied)" in err
    assert "Traceback" not in err and err.count("\n") == 1
    monkeypatch.undo()
    assert regenerate(clone, "--first-seed", "1") == 0
    assert sorted(p.name for p in tmp_path.glob(".regenerate-*")) == [other.name]


def test_checkpoint_errors_exit_2_naming_every_bad_file(finished_folder, tmp_path, capsys):
    """A checkpoint with the right header and no agent gave KeyError: 'agent'; a bad checkpoint
    exited 1, naming the first bad file only."""
    out = copy_of_folder(finished_folder, tmp_path / "res")
    crafted = experiment.checkpoint_path(out, "c_grail", 0)
    junk = experiment.checkpoint_path(out, "c_grail", 1)
    for seed in (0, 1):
        os.remove(experiment.final_path(out, "c_grail", seed))       # unfinished: resumed
    open(crafted, "wb").write(checkpoint.dumps(
        {"format_version": experiment.FORMAT_VERSION, "system": "c_grail", "seed": 0, "log": []}))
    open(junk, "wb").write(b"not a pickle")
    assert run_paper.main([*FINISHED, "--out", out]) == 2
    err = capsys.readouterr().err
    assert "2 bad checkpoints" in err and crafted in err and junk in err
    assert "is not a run's state (its agent, evaluation, started_at missing" in err
    assert "Traceback" not in err and err.count("\n") == 1


def silent_or_garbage_server(garbage: bytes):
    """A TCP server on 127.0.0.1 that accepts, sends ``garbage`` (maybe nothing) and then
    says nothing more; each connection is closed after 20 s. Returns (port, stop)."""
    import threading
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.2)
    stop = threading.Event()

    def serve():
        held = []
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            conn.sendall(garbage)
            held.append((time.time(), conn))
            for opened, c in [h for h in held if time.time() - h[0] > 20]:
                c.close()
        for _, c in held:
            c.close()
        server.close()
    threading.Thread(target=serve, daemon=True).start()
    return server.getsockname()[1], stop


@pytest.mark.parametrize("garbage", [b"", b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\nhello"],
                         ids=["silent", "garbage"])
def test_a_scheduler_address_where_something_else_answers_is_refused_within_the_limit(
        tmp_path, capsys, monkeypatch, garbage):
    pytest.importorskip("dask.distributed")
    monkeypatch.setattr(run_paper, "SCHEDULER_TIMEOUT", 1.5)
    port, stop = silent_or_garbage_server(garbage)
    out = str(tmp_path / "res")
    start = time.time()
    try:
        code = run_paper.main([*FINISHED, "--backend", "dask", "--scheduler",
                               f"tcp://127.0.0.1:{port}", "--out", out])
    finally:
        stop.set()
    assert time.time() - start < 5
    err = capsys.readouterr().err
    assert code == 2 and f"--scheduler tcp://127.0.0.1:{port}: " in err and "Traceback" not in err
    assert ("no dask scheduler answered within 1.5 s" in err if not garbage
            else "not a dask scheduler" in err or "within 1.5 s" in err)
    assert not os.path.exists(out)


def test_a_cluster_call_is_given_the_limit_and_its_error_is_named():
    """A call that may wait without end (replay.py --live's meshcat server) is bounded so."""
    start = time.time()
    with pytest.raises(run_paper.UsageError, match=r"^--live: no server answered within 0.2 s$"):
        run_paper.within(0.2, lambda: time.sleep(5), "--live", "no server answered")
    assert time.time() - start < 1

    def refused():
        raise ConnectionError("refused")
    with pytest.raises(run_paper.UsageError, match=r"^--live: ConnectionError: refused$"):
        run_paper.within(1, refused, "--live", "no server answered")
    assert run_paper.within(1, lambda: 7, "x", "y") == 7


# --------------------------------------------------------------------------- issue 36
def test_a_diverged_learning_is_named_with_its_trial_and_the_settings_changed(tmp_path, capsys):
    """--set lr_critic=1e6 ended in a worker's ValueError "q must be finite" from checks.py."""
    out = str(tmp_path / "res")
    args = ["--systems", "c_grail", "--seeds", "1", "--trials", "40", "--eval-every", "0",
            "--final-eval-trials", "0", "--jobs", "1", "--no-progress", "--set", "lr_critic=1e6",
            "--set", "scene.obstacle_prob=0.5", "--out", out]
    assert run_paper.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("run_paper.py: error: c_grail seed 0: the learning diverged by trial ")
    assert "weights not finite: " in err and err.count("\n") == 1 and "Traceback" not in err
    assert "under --set lr_critic=1000000.0 (the paper's 0.02), scene.obstacle_prob=0.5 " \
           "(the paper's 0.15); choose values nearer the paper's" in err
    assert not os.path.exists(experiment.checkpoint_path(out, "c_grail", 0))   # no NaN saved


def test_a_divergence_is_found_by_the_weights_not_by_the_error_it_ends_in(tmp_path, monkeypatch):
    out = str(tmp_path / "res")
    exp = prepared(out, FINISHED)

    def poisoned(error):
        def run_trial(agent):
            agent.explorers[1].critic_b[0] = np.inf
            if error:
                raise error
            return Agent.run_trial.__wrapped__(agent)
        return run_trial
    real = Agent.run_trial
    monkeypatch.setattr(Agent.run_trial, "__wrapped__", real, raising=False)
    monkeypatch.setattr(Agent, "run_trial", poisoned(ZeroDivisionError("any other text")))
    with pytest.raises(experiment.Diverged, match=r"c_grail seed 0: the learning diverged by "
                       r"trial 0 \(weights not finite: explorer arm 1 critic_b\) with the paper's "
                       r"settings: a bug"):
        run_paper.advance_run(out, "c_grail", 0, exp)
    monkeypatch.setattr(Agent, "run_trial", poisoned(None))     # no error at all: the checkpoint
    with pytest.raises(experiment.Diverged, match="explorer arm 1 critic_b"):
        run_paper.advance_run(out, "c_grail", 1, exp)
    assert not os.path.exists(experiment.checkpoint_path(out, "c_grail", 1))

    def failing(agent):
        raise ZeroDivisionError("a bug with finite weights")
    monkeypatch.setattr(Agent, "run_trial", failing)             # not a divergence: as it is
    with pytest.raises(ZeroDivisionError, match="a bug with finite weights"):
        run_paper.advance_run(out, "c_grail", 0, exp)


def test_an_out_through_a_dangling_symlink_or_a_loop_is_named(tmp_path, capsys):
    """Both said "cannot create ...: File exists"."""
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    os.symlink(tmp_path / "b", tmp_path / "a")
    os.symlink(tmp_path / "a", tmp_path / "b")
    for out, message in ((tmp_path / "dangling", f"{tmp_path / 'dangling'} is a symlink to "
                                                 f"{tmp_path / 'nowhere'}, which does not exist"),
                         (tmp_path / "dangling" / "res", "dangling is a symlink to"),
                         (tmp_path / "a", f"{tmp_path / 'a'} is a symlink loop")):
        assert run_paper.main([*TINY, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"cannot create {out}: " in err and message in err and "File exists" not in err
        assert err.count("\n") == 1
    assert regenerate(str(tmp_path / "a")) == 2
    assert "is a symlink loop" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "nowhere")


@pytest.mark.long(8)
def test_a_resume_removes_a_killed_mains_leftovers_caps_the_workers_and_recomputes_a_bad_cache(
        finished_folder, tmp_path, capsys):
    """A kill during figure writing left fig3_performance.png.tmpNNNN for good; --jobs 1000
    started 1,000 workers for one run; a junk reachability.json gave JSONDecodeError (and
    [] an AttributeError)."""
    from harness import plots
    out = copy_of_folder(finished_folder, tmp_path / "res")
    dead = ended_process_pid()
    leftovers = [os.path.join(out, f"fig3_performance.png.cgrail-tmp{dead}"),
                 os.path.join(experiment.run_dir(out, "c_grail", 1), f"progress.txt.cgrail-tmp{dead}")]
    for path in leftovers:
        open(path, "wb").close()
    cache = os.path.join(out, "reachability.json")
    open(cache, "w").write("{junk")
    assert run_paper.main([*FINISHED, "--jobs", "1000", "--no-figures", "--out", out]) == 0
    err = capsys.readouterr().err
    assert "run_paper.py: note: --jobs 1000: 1 worker, as many as the runs to compute" in err
    assert f"note: {cache} is not a cache of the scene's ceilings" in err and "Traceback" not in err
    assert not any(os.path.exists(path) for path in leftovers)
    assert json.load(open(os.path.join(out, "timing.json")))["workers"] == 1
    assert len(json.load(open(cache))["ceilings"]) == 3            # rewritten, whole
    open(cache, "w").write("[]")
    assert plots.main(["results", out]) == 0
    assert "is not a cache" in capsys.readouterr().err and len(json.load(open(cache))["ceilings"]) == 3


def test_plots_of_a_folder_without_logs_name_regenerate(finished_folder, tmp_path, capsys):
    """python -m harness.plots results results/sealed, the README's command, in a fresh
    clone: FileNotFoundError on a log."""
    from harness import plots
    clone = copy_of_folder(finished_folder, tmp_path / "clone", ("log.csv.gz", "checkpoint.npz"))
    before = folder_state(clone)
    assert plots.main(["results", clone]) == 2
    err = capsys.readouterr().err
    assert err.startswith("harness.plots: error: 2 of the 2 finished runs") and err.count("\n") == 1
    assert f"python run_paper.py --regenerate {clone}" in err
    assert folder_state(clone) == before


@pytest.mark.long(5)
def test_a_closed_stdout_ends_the_command_quietly(finished_folder, tmp_path):
    """run_paper.py ... | head -1 gave BrokenPipeError, exit 1."""
    out = copy_of_folder(finished_folder, tmp_path / "res")
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "run_paper.py"), *FINISHED,
                             "--no-figures", "--out", out], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()                                  # the reader has gone
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 128 + signal.SIGPIPE and err == "", err
    assert os.path.exists(os.path.join(out, "summary.json"))    # the results came first


def pdeathsig() -> int:
    """The signal this process gets when its parent ends (prctl PR_GET_PDEATHSIG)."""
    import ctypes
    value = ctypes.c_int(-1)
    ctypes.CDLL(None).prctl(2, ctypes.byref(value), 0, 0, 0)
    return value.value


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_loky_workers_are_tied_to_the_main_from_their_start():
    """A worker that never ran a run's task (an idle one: --jobs 2 for one run) was not tied
    to the main: after a SIGKILL of the main it and both resource trackers lived on (3
    processes 35 s later). Every worker now is, by the executor's initializer."""
    from joblib import delayed
    parallel, _ = run_paper.parallel_backend("loky", 2, None)
    assert set(parallel(delayed(pdeathsig)() for _ in range(4))) == {signal.SIGKILL}


def test_the_final_evaluation_shows_its_own_progress_and_a_stop_there_says_so(
        tmp_path, monkeypatch):
    """With --final-eval-trials 1000000000 the bar sat at 0/300 through the evaluation, and
    a stop said "at 0 of 300 trials" though the checkpoint held all 300."""
    out = str(tmp_path / "res")
    exp = prepared(out, FINISHED)
    monkeypatch.setattr(experiment, "EVALUATION_PROGRESS_EVERY", 2)
    seen = []
    real = experiment.write_progress
    monkeypatch.setattr(experiment, "write_progress", lambda *a: seen.append(a[3:]) or real(*a))
    run_paper.advance_run(out, "c_grail", 0, exp)
    goals = len(json.load(open(experiment.final_path(out, "c_grail", 0)))["goals"])
    assert goals and seen[0] == (40,)                  # all trials, before the evaluation
    assert seen[1:-1] == [(40, (k, 5 * goals)) for k in range(2, 5 * goals + 1, 2)]
    assert experiment.read_progress(out, "c_grail", 0) == 40
    experiment.make_run_dir(out, "c_grail", 1)                 # seed 1, stopped in its evaluation
    real(out, "c_grail", 1, 40, (12_000, 3_000_000_000))
    line = run_paper.stop_message(out, exp, signal.SIGINT)
    assert line.startswith("stopped by SIGINT at 80 of 80 trials, c_grail seed 1 in its final "
                           "evaluation at 12,000 of 3,000,000,000 held-out attempts (1 of 2 runs "
                           "finished)")
    assert line.endswith("(every 40 trials; a final evaluation starts again)")


def test_the_held_out_figure_says_what_it_shows_and_loses_no_title_to_a_warning_or_the_edge(
        finished_folder, tmp_path):
    """With --eval-every 0 the caption said "every 0 trials", and with one system its title
    was clipped; with no goal or no evaluation, matplotlib's "Data has no positive values"
    and "No artists with labels" reached stderr."""
    import warnings

    from harness import analysis, plots
    out = copy_of_folder(finished_folder, tmp_path / "res")        # one system, --eval-every 0
    summary, _ = analysis.write_numbers(out, experiment.Experiment.load(out))
    caption = plots.held_out_caption(summary["evaluation"])
    assert "every 0 trials" not in caption
    assert caption == ("Held-out evaluation (no periodic evaluation (--eval-every 0); square: "
                       "the final agent, 5 attempts per goal, with its 95% interval) over "
                       "training performance (faint)")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = plots.held_out_plot(summary)
        fig.tight_layout()
        fig.canvas.draw()
        title = fig._suptitle.get_window_extent()
        assert "\n" in fig._suptitle.get_text() and 0 <= title.x0 and title.x1 <= fig.bbox.x1
        for system in summary["systems"].values():        # no goal found, no evaluation run
            for goal in system["goals"].values():
                goal["held_out_final"] = None
                goal["live_contexts_per_seed"] = [0] * len(goal["live_contexts_per_seed"])
        summary["evaluation"]["final_attempts_per_goal"] = 0
        plots.held_out_figure(out, summary)
        plots.contexts_figure(out, summary)
    assert "no final evaluation (--final-eval-trials 0)" in plots.held_out_caption(summary["evaluation"])


@pytest.mark.long(4)
def test_ctrl_c_of_a_run_computed_by_the_main_itself_in_its_final_evaluation(tmp_path):
    """--jobs 1 (and a single run, whose one worker is the main since --jobs is capped):
    a stop signal raised inside a compiled kernel's call crashed numba, a segmentation
    fault (4 stops in 4 in the final evaluation); and a stop there said "at 0 of N trials"."""
    out = str(tmp_path / "res")
    stderr = open(f"{out}.stderr", "w+")
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "run_paper.py"), "--systems",
                             "c_grail", "--seeds", "1", "--trials", "40", "--eval-every", "0",
                             "--final-eval-trials", "1000000000", "--no-progress", "--out", out],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr)
    deadline = time.time() + 120
    while experiment.read_progress_and_evaluation(out, "c_grail", 0)[1] is None \
            and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    stderr.seek(0)
    err = stderr.read()
    assert err.startswith("run_paper.py: stopped by SIGINT at 40 of 40 trials, c_grail seed 0 in "
                          "its final evaluation at ") and err.count("\n") == 1, err
    assert "held-out attempts (0 of 1 runs finished)" in err and "Fatal Python error" not in err
    assert experiment.load_checkpoint(out, "c_grail", 0)["agent"].trial == 40


# --------------------------------------------------------------------------- doors of issue 42
ONE_RUN = ["--systems", "c_grail", "--seeds", "1", "--trials", "40", "--checkpoint-every", "40",
           "--eval-every", "0", "--final-eval-trials", "2", "--jobs", "1", "--no-progress",
           "--no-figures"]


@pytest.mark.parametrize("script", ["run_paper.py", "replay.py"])
def test_help_to_an_unwritable_or_closed_stdout_exits_2_naming_it(script):
    """--help > /dev/full exited 0 with the help lost; with stdout closed (>&-) the results
    were written, then AttributeError: 'NoneType' object has no attribute 'flush'."""
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, os.path.join(ROOT, script), "--help"], cwd=ROOT,
                              stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip() == (f"{script}: error: stdout cannot be written (No space left on "
                                   "device): the command's report is lost; the files it wrote are kept")
    done = subprocess.run([sys.executable, os.path.join(ROOT, script), "--help"], cwd=ROOT,
                          stderr=subprocess.PIPE, text=True, timeout=120,
                          preexec_fn=lambda: os.close(1))
    assert done.returncode == 2 and done.stderr.startswith(f"{script}: error: stdout is closed (>&-)")


@pytest.mark.long(5)
def test_a_run_whose_stdout_is_full_writes_its_results_then_exits_2(tmp_path):
    """> /dev/full: results written, then OSError: [Errno 28] from the last print."""
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), *ONE_RUN,
                               "--out", str(tmp_path / "res")], cwd=ROOT, stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=600)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "stdout cannot be written (No space left on device)" in done.stderr
    assert experiment.run_finished(str(tmp_path / "res"), "c_grail", 0)


@pytest.mark.parametrize("name", ["final.json", "experiment.json"])
def test_a_json_file_nested_past_pythons_reader_is_named_not_a_recursion_error(
        finished_folder, tmp_path, capsys, name):
    """100,000 nested [ gave RecursionError in replay.py, run_paper.py --out and --regenerate."""
    import replay
    out = copy_of_folder(finished_folder, tmp_path / "res")
    path = (experiment.final_path(out, "c_grail", 0) if name == "final.json"
            else experiment.experiment_path(out))
    with open(path, "w") as f:
        f.write("[" * 100_000)
    for call in (lambda: replay.main([out, "--out", str(tmp_path / "r.html")]),
                 lambda: run_paper.main([*FINISHED, "--out", out]),
                 lambda: run_paper.main(["--regenerate", out, "--no-progress"])):
        assert call() == 2
        err = capsys.readouterr().err
        assert "nested deeper than any JSON file of run_paper.py" in err and path in err, err


def test_negative_seeds_are_refused_by_name(finished_folder, tmp_path, capsys):
    """replay.py --replay-seed -1, harness.diagnosis paths --seed -1 and harness.engine_check
    --seed -1 gave numpy's "expected non-negative integer"."""
    import replay
    from harness import diagnosis, engine_check
    assert replay.main([finished_folder, "--replay-seed", "-1", "--out", str(tmp_path / "r.html")]) == 2
    assert "--replay-seed must be 0 or more (numpy's seeds are), got -1" in capsys.readouterr().err
    assert diagnosis.main(["paths", "--seed", "-1", "--out", str(tmp_path / "p.png")]) == 2
    assert "--seed must be 0 or more (numpy's seeds are), got -1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        engine_check.main(["--seed", "-1", "--trials", "1"])
    assert stop.value.code == 2
    assert "--seed must be 0 or more (numpy's seeds are), got -1" in capsys.readouterr().err


def _unfinished(folder, to):
    out = copy_of_folder(folder, to)
    os.remove(experiment.final_path(out, "c_grail", 1))
    return out


@pytest.mark.parametrize("args, says", [
    (["runs", "/nonexistent"], "/nonexistent is not a folder (a results folder of run_paper.py)"),
    (["runs", "@C"], "rebuild them with python run_paper.py --regenerate"),
    (["runs", "@U"], "unfinished runs in @U: c_grail-seed1; run the same run_paper.py command again"),
    (["runs", "@F", "--system", "nonsense"], "--system nonsense: @F holds c_grail"),
    (["figure", "/nonexistent", "--out", "@T/x.png"], "/nonexistent is not a folder"),
    (["figure", "@F", "--out", "@T/x.png"], "@F holds no summary.json (a finished results "
                                                    "folder has one; write it with python -m harness.plots results @F)"),
    (["figure", "@F", "--out", "/nonexistent/dir/x.png"], "--out /nonexistent/dir/x.png: the folder /nonexistent/dir does not exist"),
    (["capacity", "--attempts", "-3"], "--attempts must be a positive count, got -3"),
    (["capacity", "--attempts", "0"], "--attempts must be a positive count, got 0"),
    (["capacity", "--seeds", "0"], "--seeds must be a positive count, got 0"),
], ids=["runs-missing", "runs-committed-without-logs", "runs-unfinished", "runs-system", "figure-missing",
        "figure-no-summary", "figure-out-folder-missing", "attempts=-3", "attempts=0", "seeds=0"])
def test_diagnosis_names_what_is_wrong_before_computing(finished_folder, tmp_path, capsys, args, says):
    """Each gave a traceback, computed first and failed at the write (figure --out), or
    printed nan% or an empty table with exit 0."""
    from harness import diagnosis
    names = {"@F": finished_folder, "@T": str(tmp_path)}
    if "@U" in args:
        names["@U"] = _unfinished(finished_folder, tmp_path / "u")
    if "@C" in args:   # results/sealed as a clone has it: a regenerated one keeps its logs
        names["@C"] = str(shutil.copytree(os.path.join(ROOT, "results", "sealed"), tmp_path / "c",
                                          ignore=shutil.ignore_patterns("log.csv.gz", "checkpoint.npz")))
    fill = lambda text: functools.reduce(lambda t, kv: t.replace(*kv), names.items(), text)  # noqa: E731
    assert diagnosis.main([fill(a) for a in args]) == 2
    err = capsys.readouterr().err
    line, = err.strip().splitlines()
    assert line.startswith(f"python -m harness.diagnosis {args[0]}: error: ") and fill(says) in line, line


@pytest.mark.long(6)
def test_plots_honour_out_and_refuse_what_they_cannot_honour(finished_folder, tmp_path, capsys):
    """results F --out DIR rewrote the figures inside F and left DIR empty; --scene open was
    ignored; scene --out FILE gave FileExistsError."""
    import hashlib

    from harness import plots
    out = copy_of_folder(finished_folder, tmp_path / "res")

    def digest():
        return {p: hashlib.sha256(open(p, "rb").read()).hexdigest()
                for p in glob.glob(os.path.join(out, "**"), recursive=True) if os.path.isfile(p)}
    before = digest()
    assert plots.main(["results", out, "--out", str(tmp_path / "figures")]) == 0
    made = sorted(os.listdir(tmp_path / "figures"))
    assert {"summary.json", "comparison.md", "fig3_performance.png", "held_out_evaluation.png"} <= set(made)
    assert digest() == before                                  # the folder read, unchanged
    capsys.readouterr()
    assert plots.main(["results", out, "--scene", "open"]) == 2
    assert f"--scene open: {out} is a run of the sealed scene" in capsys.readouterr().err
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    assert plots.main(["scene", "--out", str(a_file)]) == 2
    assert f"--out {a_file} is a file, not a folder" in capsys.readouterr().err
    assert digest() == before and a_file.read_text() == "x"


def test_the_held_out_caption_says_no_evaluation_fell_within_a_short_run():
    """--trials 300 --eval-every 1000: "20 attempts per goal every 1,000 trials", none drawn."""
    from harness import plots
    evaluation = {"every": 1000, "attempts_per_goal": 20, "final_attempts_per_goal": 20}
    assert plots.held_out_caption(evaluation, 300).startswith(
        "Held-out evaluation (no periodic evaluation (every 1,000 trials, the run 300); square:")
    assert "20 attempts per goal every 1,000 trials" in plots.held_out_caption(evaluation, 5000)


def test_bench_account_of_a_run_that_is_not_the_protocol_says_so(finished_folder):
    """--account on a 300-trial folder printed "projection / measured: 352.773", the
    protocol's projection over a tiny run's time."""
    from harness import bench
    differs = bench.protocol_difference(finished_folder)
    assert "seeds 2, not 10" in differs and "trials 40, not 50000" in differs
    assert bench.protocol_difference(os.path.join(ROOT, "results", "sealed")) is None


def test_a_code_change_refusal_of_an_unfinished_run_does_not_offer_regenerate(finished_folder, tmp_path):
    """The "code differs" refusal of an unfinished run suggested --regenerate, which refuses
    unfinished runs."""
    out = _unfinished(finished_folder, tmp_path / "res")
    held = json.load(open(experiment.experiment_path(out)))
    held["code"] = "0123456789abcdef"
    json.dump(held, open(experiment.experiment_path(out), "w"))
    _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(FINISHED))
    with pytest.raises(experiment.ResultsError) as refused:
        experiment.prepare(out, exp)
    message = str(refused.value)
    assert "its unfinished runs, c_grail seed 1, can be finished only by the code that started " \
           "them, hash 0123456789abcdef" in message and f"--regenerate {out}" not in message


def test_an_edited_experiment_json_trial_count_is_named_as_its_own(finished_folder, tmp_path):
    """After experiment.json's trials were edited, the message said "trial: 40 (checkpoint) vs
    80 (final.json)": final.json holds no trial count."""
    out = copy_of_folder(finished_folder, tmp_path / "res")
    held = json.load(open(experiment.experiment_path(out)))
    held["trials"] = 80
    json.dump(held, open(experiment.experiment_path(out), "w"))
    with pytest.raises(experiment.ResultsError) as refused:
        experiment.verify_finished_run(out, experiment.Experiment.load(out), "c_grail", 0)
    message = str(refused.value)
    assert "checkpoint.npz's agent is at trial 40, where experiment.json's runs end at trial 80" \
           in message and "(final.json)" not in message


def test_a_huge_set_value_is_cut_in_the_message():
    """A 100,000-digit --set value was echoed back whole."""
    for text in ("transfer=" + "y" * 100_000, "scene.boxes=" + "(" * 100_000,
                 "c_grail.x" + "y" * 100_000 + "=1"):
        with pytest.raises(run_paper.UsageError) as refused:
            run_paper.parse_override(text)
        assert len(str(refused.value)) < 400 and "characters)" in str(refused.value)
    with pytest.raises(ValueError, match="goal_tau must be a finite number > 0, got inf"):
        Config(goal_tau=run_paper.parse_override("goal_tau=" + "1" * 100_000)[1])
