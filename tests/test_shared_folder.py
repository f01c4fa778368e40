"""A results folder from elsewhere is data, not code (issue 42): a checkpoint that cannot run
code, nothing written or deleted outside the folder."""
import io
import json
import os
import pickle
import shutil

import numpy as np
import pytest

import replay
import run_paper
from harness import checkpoint, experiment

# Two finished tiny runs, computed in this process (--jobs 1).
FINISHED = ["--systems", "c_grail", "--seeds", "2", "--trials", "40", "--checkpoint-every", "20",
            "--eval-every", "0", "--final-eval-trials", "5", "--jobs", "1", "--no-progress"]


@pytest.fixture(scope="module")
def finished(made_once):
    def make(folder):
        out = str(folder / "res")
        _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(FINISHED))
        experiment.prepare(out, exp)
        for system, seed in exp.runs():
            run_paper.advance_run(out, system, seed, exp)
    return str(made_once("shared-finished", make) / "res")


def copy_of(folder, to):
    shutil.copytree(folder, to, ignore=shutil.ignore_patterns(".lock"))
    return str(to)


class Payload:
    """A pickle that runs a shell command as it is read."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def plant(out, where, marker):
    """The payload as seed 0's checkpoint: an earlier version's checkpoint.pkl, a pickle
    under the new name, or an .npz whose entry is a pickled object array."""
    new = experiment.checkpoint_path(out, "c_grail", 0)
    if where == "legacy checkpoint.pkl":
        os.remove(new)
        path = experiment.legacy_checkpoint_path(out, "c_grail", 0)
        with open(path, "wb") as f:
            pickle.dump(Payload(marker), f)
        return path
    if where == "pickle as checkpoint.npz":
        with open(new, "wb") as f:
            pickle.dump(Payload(marker), f)
    else:
        np.savez(new, structure=np.array([Payload(marker)], dtype=object))
    return new


def replay_it(out, tmp_path):
    return replay.main([out, "--system", "c_grail", "--seed", "0", "--out", str(tmp_path / "r.html")])


def resume(out, tmp_path):
    return run_paper.main([*FINISHED, "--out", out])


def resume_unfinished(out, tmp_path):
    os.remove(experiment.final_path(out, "c_grail", 0))
    return run_paper.main([*FINISHED, "--out", out])


def regenerate(out, tmp_path):
    return run_paper.main(["--regenerate", out, "--jobs", "1", "--no-progress"])


@pytest.mark.parametrize("where", ["legacy checkpoint.pkl", "pickle as checkpoint.npz",
                                   "object array in checkpoint.npz"])
@pytest.mark.parametrize("command", [replay_it, resume, resume_unfinished, regenerate],
                         ids=["replay", "resume", "resume-unfinished", "regenerate"])
def test_a_crafted_checkpoint_runs_no_code(finished, tmp_path, capsys, command, where):
    """A checkpoint.pkl whose __reduce__ called os.system ran it under the replay, a resume
    (finished or not) and --regenerate, before any check."""
    out = copy_of(finished, tmp_path / "res")
    marker = tmp_path / "PWNED"
    path = plant(out, where, marker)
    code = command(out, tmp_path)
    err = capsys.readouterr().err
    assert not marker.exists()
    if where == "legacy checkpoint.pkl" and command is regenerate:    # replaced, unread
        assert code == 0, err
        assert not os.path.lexists(path)
        assert experiment.load_checkpoint(out, "c_grail", 0)["agent"].trial == 40
        return
    assert code == 2, err
    assert path in err and "Traceback" not in err and err.count("\n") == 1, err
    if where == "legacy checkpoint.pkl":
        assert "an earlier version's pickle, never read (reading one can run any code)" in err
        assert ("restarts from its seed" if command is resume_unfinished else
                f"python run_paper.py --regenerate {out}") in err
    else:
        assert "is corrupt or unreadable (FormatError: it holds pickled objects, refused unread" in err


def test_a_checkpoint_read_back_continues_as_the_run_would():
    """Data only, and the whole state: the agent read back runs the same trials, draws the
    same numbers and writes the same log as the one that went on in memory."""
    exp = experiment.Experiment(systems=("c_grail",), seeds=(3,), trials=400, checkpoint_every=200,
                                eval_every=100, eval_trials=2)
    state = experiment.fresh_state(exp, "c_grail", 3)
    for _ in range(250):
        state["log"].append(experiment.log_row(state["agent"].run_trial()))
    state["evaluation"].append(experiment.periodic_evaluation(state["agent"], exp, 3))
    data = checkpoint.dumps(state)
    again = checkpoint.load(io.BytesIO(data), experiment.ENGINES)
    assert again.keys() == state.keys() and again["log"] == state["log"]
    assert again["evaluation"] == state["evaluation"]
    assert again["agent"].engine is state["agent"].engine
    # Every array in its memory order: numba compiled the step loop afresh (about 8 s a
    # process) for the RBF centres, Fortran-ordered, read back as C.
    assert layouts(again["agent"]) == layouts(state["agent"]) and "F" in layouts(state["agent"]).values()
    for run in (state, again):
        for _ in range(150):
            run["log"].append(experiment.log_row(run["agent"].run_trial()))
    assert again["log"] == state["log"]
    assert again["agent"].rng.bit_generator.state == state["agent"].rng.bit_generator.state
    assert checkpoint.dumps(again) == checkpoint.dumps(state)     # and so every array
    text = checkpoint.LogText()                                   # encoded as it grows
    assert text(state["log"][:100]) + text(state["log"]) == \
        checkpoint.LogText()(state["log"][:100]) + checkpoint.LogText()(state["log"])


def layouts(value, path="", seen=None) -> dict[str, str]:
    """The memory order ('C' or 'F') of each array held in ``value``, by path."""
    seen = set() if seen is None else seen
    if id(value) in seen or isinstance(value, (str, bytes, int, float, type(None))):
        return {}
    seen.add(id(value))
    if isinstance(value, np.ndarray):
        return {path: "F" if value.flags.f_contiguous and not value.flags.c_contiguous else "C"}
    parts = value.items() if isinstance(value, dict) else enumerate(value) \
        if isinstance(value, (list, tuple)) else vars(value).items() if hasattr(value, "__dict__") else ()
    return {p: o for k, v in parts for p, o in layouts(v, f"{path}/{k}", seen).items()}


def crafted(structure: dict) -> io.BytesIO:
    """An .npz of this format holding ``structure`` and an empty log."""
    buffer = io.BytesIO()
    text = json.dumps({"format": checkpoint.FORMAT, **structure}).encode()
    np.savez(buffer, structure=np.frombuffer(text, np.uint8), log=np.frombuffer(b"[]", np.uint8))
    buffer.seek(0)
    return buffer


@pytest.mark.parametrize("value, says", [
    ({"object": ["Popen", {"args": "touch x"}]}, "class 'Popen' (admitted: Agent, Expert, "),
    ({"generator": ["MT19937", {"dict": []}]}, "bit generator 'MT19937' (admitted: PCG64)"),
    ({"engine": "os.system"}, "engine 'os.system' (admitted: compiled, plain)"),
    ({"scalar": ["|O", 1]}, "a scalar of dtype |O"),
    ({"eval": "__import__('os')"}, "tag 'eval'"),
])
def test_a_checkpoint_makes_only_the_projects_classes_refusing_others_by_name(value, says):
    with pytest.raises(checkpoint.FormatError, match=None) as refused:
        checkpoint.load(crafted({"agent": value}), experiment.ENGINES)
    assert says in str(refused.value)
    with pytest.raises(checkpoint.FormatError, match="cannot be stored as data"):
        checkpoint.dumps({"agent": io.BytesIO(), "log": []})


def ended_pid():
    """The pid of a process that has ended (and been reaped)."""
    import subprocess
    done = subprocess.Popen(["true"])
    done.wait()
    return done.pid


def tree(folder):
    """Every file under ``folder`` with its bytes: what must not change."""
    return {os.path.join(base, name): open(os.path.join(base, name), "rb").read()
            for base, _, names in os.walk(folder) for name in names}


def test_only_this_tools_temporary_files_of_an_ended_process_are_removed(finished, tmp_path):
    """remove_leftovers deleted every name matching .+\\.tmp\\d+: a user's mynotes.tmp7 and
    thesis.tex.tmp2024 went with a resume."""
    import subprocess
    out = copy_of(finished, tmp_path / "res")
    run = experiment.run_dir(out, "c_grail", 1)
    live = subprocess.Popen(["sleep", "60"])
    try:
        kept = [os.path.join(out, "mynotes.tmp7"), os.path.join(run, "thesis.tex.tmp2024"),
                os.path.join(run, f"final.json.cgrail-tmp{live.pid}")]      # a writer alive
        gone = [os.path.join(out, f"summary.json.cgrail-tmp{ended_pid()}"),
                os.path.join(run, f"progress.txt.cgrail-tmp{ended_pid()}")]
        for path in kept + gone:
            open(path, "w").write("mine")
        link = os.path.join(run, f"x.cgrail-tmp{ended_pid()}")          # no file of ours
        os.symlink(os.path.join(tmp_path, "elsewhere"), link)
        assert run_paper.main([*FINISHED, "--no-figures", "--out", out]) == 0
        assert all(open(path).read() == "mine" for path in kept)
        assert not any(os.path.exists(path) for path in gone)
        assert os.path.islink(link)
    finally:
        live.kill()
        live.wait()


@pytest.mark.parametrize("linked", ["runs", "runs/c_grail-seed1"])
def test_a_symlinked_runs_or_run_folder_is_refused_naming_where_it_points(
        finished, tmp_path, capsys, linked):
    """A folder whose runs/ was a symlink had its checkpoints, logs and final.json written
    where it pointed, with exit 0; a symlinked run folder had its *.tmpN files deleted."""
    out = copy_of(finished, tmp_path / "res")
    inside, elsewhere = os.path.join(out, linked), str(tmp_path / "elsewhere")
    shutil.move(inside, elsewhere)
    os.symlink(elsewhere, inside)
    theirs = os.path.join(elsewhere, "thesis.tex.tmp2024")
    open(theirs, "w").write("mine")
    open(os.path.join(elsewhere, f"notes.cgrail-tmp{ended_pid()}"), "w").write("mine too")
    before = tree(elsewhere)
    for command in (lambda: run_paper.main([*FINISHED, "--out", out]),
                    lambda: run_paper.main(["--regenerate", out, "--jobs", "1", "--no-progress"]),
                    lambda: replay.main([out, "--seed", "1", "--out", str(tmp_path / "r.html")])):
        assert command() == 2
        err = capsys.readouterr().err
        assert f"{inside} is a symlink to {elsewhere}: a run's files are written and deleted " \
               "inside its results folder, never through a link to elsewhere" in err, err
        assert err.count("\n") == 1 and "Traceback" not in err
    experiment.remove_temporary_files(os.path.join(out, "runs", "c_grail-seed1"))
    assert tree(elsewhere) == before


def test_every_project_file_a_run_imports_is_hashed_or_said_why_not(tmp_path):
    """A resume mixed two versions of the held-out trials: harness/experiment.py was not
    hashed. A run computed in a fresh interpreter: every project file it has imported is in
    the code hash (experiment.CODE_FILES, CODE_FUNCTIONS) or in NOT_HASHED, with why."""
    import subprocess
    import sys
    root = experiment.ROOT
    program = (
        "import json, os, sys, run_paper\n"
        "from harness import experiment\n"
        f"_, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args({FINISHED!r}))\n"
        f"out = {str(tmp_path / 'r')!r}\n"
        "experiment.prepare(out, exp)\n"
        "run_paper.advance_run(out, 'c_grail', 0, exp)\n"
        f"root = {root!r}\n"
        "files = {os.path.relpath(m.__file__, root) for m in list(sys.modules.values())\n"
        "         if getattr(m, '__file__', None) and os.path.abspath(m.__file__).startswith(root + os.sep)}\n"
        # CI keeps its venv inside the clone: an installed library is not a project file
        "files = {f for f in files if 'site-packages' not in f.split(os.sep)}\n"
        "print(json.dumps(sorted(files)))\n")
    done = subprocess.run([sys.executable, "-c", program], cwd=root, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYTHONPATH": root})
    assert done.returncode == 0, done.stderr
    imported = set(json.loads(done.stdout.splitlines()[-1]))
    hashed = set(experiment.CODE_FILES) | set(experiment.CODE_FUNCTIONS)
    assert {"cgrail.py", os.path.join("harness", "experiment.py"), "run_paper.py"} <= imported
    assert imported - hashed - set(experiment.NOT_HASHED) == set(), "hash them, or say why not"
    assert set(experiment.CODE_FILES) <= imported                      # none hashed for nothing
    assert not set(experiment.CODE_FILES) & set(experiment.NOT_HASHED)


@pytest.mark.parametrize("edit, says", [
    ({"trials": "40"}, "trials must be a positive integer, got '40'"),
    ({"seeds": [0, -1]}, "seeds must be an integer >= 0, got -1"),
    ({"systems": ["c_grail", 3]}, "systems must be a list of strs, got [\"c_grail\", 3]"),
    ({"scene_name": "moon"}, "scene_name must be one of"),
    ({"overrides": [["noise_sd"]]}, "overrides must be [field, value] pairs"),
])
def test_every_number_of_experiment_json_is_checked_by_kind(finished, tmp_path, edit, says):
    out = copy_of(finished, tmp_path / "res")
    path = experiment.experiment_path(out)
    held = json.load(open(path))
    json.dump({**held, **edit}, open(path, "w"))
    with pytest.raises(experiment.ResultsError, match=None) as refused:
        run_paper.results_folder(out)
    assert f"{path} is not an experiment.json of run_paper.py (ValueError: {says}" in str(refused.value)


@pytest.mark.long(6)
def test_a_comparison_shows_only_a_verified_final_evaluation(made_once, tmp_path, capsys):
    """replay.py F --systems c_grail,bandit put an edited final.json's by_own_boxes into the
    captions unchecked: each system's final evaluation is recomputed and compared first."""
    def make(folder):
        args = ["--systems", "c_grail,bandit", "--seeds", "1", "--trials", "120", "--checkpoint-every",
                "120", "--eval-every", "0", "--final-eval-trials", "4", "--jobs", "1", "--no-progress"]
        _, exp = run_paper.experiment_from_args(run_paper.build_parser().parse_args(args))
        experiment.prepare(str(folder / "res"), exp)
        for system, seed in exp.runs():
            run_paper.advance_run(str(folder / "res"), system, seed, exp)
    out = copy_of(made_once("shared-two-systems", make) / "res", tmp_path / "res")
    page = str(tmp_path / "x.html")
    path = experiment.final_path(out, "bandit", 0)
    final = json.load(open(path))
    counts = next(iter(final["final_evaluation"]["goals"][0]["by_own_boxes"].values()))
    counts[1] = "</script><script>document.title='PWNED'</script><script>"
    json.dump(final, open(path, "w"))
    assert replay.main([out, "--systems", "c_grail,bandit", "--out", page]) == 2
    err = capsys.readouterr().err
    assert "bandit seed 0" in err and "final.json's final_evaluation is not the final agent's" in err
    assert not os.path.exists(page)
