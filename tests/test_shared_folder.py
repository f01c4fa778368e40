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
    for run in (state, again):
        for _ in range(150):
            run["log"].append(experiment.log_row(run["agent"].run_trial()))
    assert again["log"] == state["log"]
    assert again["agent"].rng.bit_generator.state == state["agent"].rng.bit_generator.state
    assert checkpoint.dumps(again) == checkpoint.dumps(state)     # and so every array
    text = checkpoint.LogText()                                   # encoded as it grows
    assert text(state["log"][:100]) + text(state["log"]) == \
        checkpoint.LogText()(state["log"][:100]) + checkpoint.LogText()(state["log"])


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
