"""The meshcat replay: a self-contained HTML with one track per trial, drawn by Chromium."""
import base64
import os
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import replay

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def replay_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    run = subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), "--systems", "c_grail",
                          "--seeds", "1", "--trials", "150", "--checkpoint-every", "150",
                          "--eval-every", "0", "--jobs", "1", "--no-progress", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    html = out / "replay.html"
    assert replay.main([str(out), "--system", "c_grail", "--seed", "0", "--trials-per-goal", "2",
                        "--out", str(html)]) == 0
    agent = replay.load_agent(str(out), "c_grail", 0)
    trials = replay.replay_trials(agent, np.random.default_rng(0), 2)
    return html, trials


def commands(text):
    import umsgpack
    return [umsgpack.unpackb(base64.b64decode(b))
            for b in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", text)]


def test_html_is_self_contained_with_one_track_per_trial_and_all_frames(replay_file):
    html, trials = replay_file
    text = html.read_text()
    assert trials and len(trials) % 2 == 0
    assert "MeshCat.Viewer" in text and not re.search(r"<script[^>]+src=", text)
    assert not re.search(r"https?://", text.split("<script>")[0])      # no remote assets
    assert os.path.getsize(html) < 6e6
    cmds = commands(text)
    assert any(c["type"] == "set_object" and "icub" in c["path"] for c in cmds)   # the robot
    animation = [c for c in cmds if c["type"] == "set_animation"]
    assert len(animation) == 1
    clips = animation[0]["animations"]
    trial_tracks = [a for a in clips if re.search(r"/trials/trial_\d+$", a["path"])
                    and any(t["name"] == ".visible" for t in a["clip"]["tracks"])]
    assert len(trial_tracks) == len(trials)
    frames = sum(len(t.q_trajectory) + replay.PAUSE_FRAMES for t in trials)
    assert f'data-frames="{frames}"' in text
    last_key = max(k["time"] for a in clips for t in a["clip"]["tracks"] for k in t["keys"])
    assert last_key == frames - 1
    assert text.count("<li data-trial=") == len(trials)


def test_chromium_draws_the_robot_and_the_objects(replay_file):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: .ci/run installs it")
        pytest.skip("no chromium here (Debian package 'chromium')")
    html, _ = replay_file
    shot = html.parent / "shot.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                        "--no-first-run", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader",
                        f"--user-data-dir={profile}", "--window-size=1000,700",
                        "--virtual-time-budget=8000", f"--screenshot={shot}", f"file://{html}"],
                       capture_output=True, timeout=180, check=True)
    import matplotlib.image as mpimg
    image = (mpimg.imread(shot)[..., :3] * 255).astype(int)
    centre = image[150:550, 250:750]
    background = np.median(image[:60, :200].reshape(-1, 3), axis=0)
    drawn = np.abs(centre - background).sum(axis=-1) > 60
    red = (centre[..., 0] > 180) & (centre[..., 1] < 90) & (centre[..., 2] < 90)
    assert drawn.mean() > 0.05          # the robot and the objects are drawn
    assert red.sum() > 100               # the target spheres are visible
    # The opening view is from behind and above the head, as the robot's camera sees: the
    # targets in front of it, in the upper part of the picture (the legend covers the lower)
    rows = np.nonzero((image[..., 0] > 180) & (image[..., 1] < 90) & (image[..., 2] < 90))[0]
    assert rows.mean() < 0.4 * image.shape[0]


def test_replay_names_what_is_wrong(replay_file, tmp_path, capsys):
    assert replay.main([str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert f"RESULTS {tmp_path / 'nowhere'} is not a folder" in err and "--out" not in err
    folder = str(replay_file[0].parent)
    for args, absent in ((["--system", "bandit"], "system bandit"), (["--seed", "99"], "seed 99"),
                         (["--system", "foo", "--seed", "7"], "system foo and no seed 7")):
        assert replay.main([folder, *args]) == 2                      # what the folder holds
        err = capsys.readouterr().err
        assert f"{folder} holds no {absent}: it holds c_grail with seeds 0" in err
        assert "run run_paper.py with --out" not in err
    assert replay.main([folder, "--out", str(tmp_path / "missing" / "r.html")]) == 2
    assert "does not exist" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken, ignore=shutil.ignore_patterns("*.html"))
    ckpt = broken / "runs" / "c_grail-seed0" / "checkpoint.pkl"
    ckpt.write_bytes(b"not a pickle")
    assert replay.main([str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(ckpt) in err and "corrupt" in err and "Traceback" not in err
    assert "--regenerate" in err and "final.json stays" in err      # not a dead end


def test_a_clone_without_checkpoints_rebuilds_the_run_before_replaying(replay_file, tmp_path, capsys):
    """Results folders commit final.json, not the checkpoint: the replay reruns the seed and
    replays only once the rerun reproduces the committed final.json (its log's sha256)."""
    folder = str(replay_file[0].parent)
    clone = tmp_path / "clone"
    shutil.copytree(folder, clone, ignore=shutil.ignore_patterns("*.html", "checkpoint.pkl",
                                                                 "log.csv.gz"))
    assert replay.main([str(clone), "--out", str(tmp_path / "r.html")]) == 0
    out = capsys.readouterr().out
    assert "rerunning the seed" in out and "identical to the committed final.json" in out
    rebuilt = replay.replay_trials(replay.load_agent(str(clone), "c_grail", 0),
                                   np.random.default_rng(0), 2)
    assert [t.label() for t in rebuilt] == [t.label() for t in replay_file[1]]
    for a, b in zip(rebuilt, replay_file[1]):            # the same agent, the same replay
        np.testing.assert_array_equal(a.q_trajectory, b.q_trajectory)
    tampered = tmp_path / "tampered"
    shutil.copytree(clone, tampered)
    os.remove(tampered / "runs" / "c_grail-seed0" / "checkpoint.pkl")
    final = tampered / "runs" / "c_grail-seed0" / "final.json"
    final.write_text(final.read_text().replace('"log_sha256": "', '"log_sha256": "0'))
    assert replay.main([str(tampered), "--out", str(tmp_path / "t.html")]) == 2
    err = capsys.readouterr().err
    assert "rerun differs" in err and not (tmp_path / "t.html").exists()
    assert not (tampered / "runs" / "c_grail-seed0" / "checkpoint.pkl").exists()


def test_regenerate_checks_the_log_not_the_code_and_refuses_other_settings(replay_file, tmp_path, capsys):
    """Comments or refactors change the code hash, not the numbers: the log's sha256 decides.
    Settings that differ make another experiment, refused before anything runs."""
    import json

    import run_paper
    folder = tmp_path / "other-code"
    shutil.copytree(replay_file[0].parent, folder, ignore=shutil.ignore_patterns(
        "*.html", "checkpoint.pkl", "log.csv.gz"))
    meta = json.loads((folder / "experiment.json").read_text())
    (folder / "experiment.json").write_text(json.dumps({**meta, "code": "0" * 16}))
    assert run_paper.main(["--regenerate", str(folder), "--systems", "c_grail", "--jobs", "1",
                           "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "computed by code with hash 0000000000000000" in out and "regenerated, identical" in out
    configs = {**meta["configs"], "c_grail": {**meta["configs"]["c_grail"], "noise_sd": 9.0}}
    (folder / "experiment.json").write_text(json.dumps({**meta, "configs": configs}))
    assert run_paper.main(["--regenerate", str(folder), "--systems", "c_grail", "--no-progress"]) == 2
    assert "holds settings this checkout does not make" in capsys.readouterr().err


def test_a_present_checkpoint_is_verified_against_final_json_before_the_replay(
        replay_file, tmp_path, capsys):
    """An edited final.json beside a checkpoint was replayed without a check."""
    edited = tmp_path / "edited"
    shutil.copytree(replay_file[0].parent, edited, ignore=shutil.ignore_patterns("*.html", ".lock"))
    final = edited / "runs" / "c_grail-seed0" / "final.json"
    final.write_text(final.read_text().replace('"log_sha256": "', '"log_sha256": "0'))
    assert replay.main([str(edited), "--out", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert "c_grail seed 0" in err and "checkpoint.pkl is not the final state" in err
    assert "log_sha256: " in err and " (checkpoint) vs 0" in err
    assert not (tmp_path / "r.html").exists()


def test_the_replay_is_the_same_bytes_and_the_default_file_is_replaced_only_if_asked(
        replay_file, tmp_path, capsys):
    """meshcat's time-based ids made every replay differ, and the default file (committed for
    the reference runs) was rewritten without a word."""
    html, _ = replay_file
    folder = tmp_path / "res"
    shutil.copytree(html.parent, folder, ignore=shutil.ignore_patterns("*.html", ".lock"))
    default = folder / "replay-c_grail-seed0.html"
    assert replay.main([str(folder)]) == 0                      # the same run, the same bytes
    assert default.read_bytes() == html.read_bytes()
    assert replay.main([str(folder)]) == 0
    assert "identical to the file there, left as it was" in capsys.readouterr().out
    older = '<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>C-GRAIL replay</title>...'
    default.write_text(older)                                   # an older replay
    assert replay.main([str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{default} exists and this replay differs" in err and "--overwrite" in err
    assert default.read_text() == older
    assert replay.main([str(folder), "--overwrite"]) == 0
    assert default.read_bytes() == html.read_bytes()


# --------------------------------------------------------------------------- issue 36
def test_out_never_rewrites_a_file_the_replay_did_not_write(replay_file, tmp_path, capsys):
    """--out results/sealed/summary.json, --out README.md and another replay each printed
    "written", and git status showed them changed."""
    folder = str(replay_file[0].parent)
    readme = tmp_path / "README.md"
    readme.write_text("# mine")
    summary = tmp_path / "summary.json"
    summary.write_text("{}")
    mine = tmp_path / "page.html"
    mine.write_text("<html>my own page</html>")
    other = tmp_path / "other-replay.html"
    other.write_bytes(replay_file[0].read_bytes().replace(b"C-GRAIL replay (", b"C-GRAIL replay  ("))
    for path, extra, message in (
            (readme, ["--overwrite"], "a replay is an HTML file, its name ends in .html"),
            (summary, ["--overwrite"], "a replay is an HTML file, its name ends in .html"),
            (mine, [], f"{mine} is not a replay of replay.py (its content is not this "
                       "tool's HTML): not replaced, even with --overwrite"),
            (mine, ["--overwrite"], f"{mine} is not a replay of replay.py"),
            (other, [], f"{other} exists and this replay differs from it")):
        before = path.read_bytes()
        assert replay.main([folder, "--out", str(path), "--trials-per-goal", "1", *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
        assert path.read_bytes() == before
    assert replay.main([folder, "--out", str(other), "--trials-per-goal", "1",
                        "--overwrite"]) == 0                            # a replay: replaced
    assert "replaced" in capsys.readouterr().out
    assert other.read_bytes().startswith(b"<!DOCTYPE html>") and other.read_bytes() != before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["README.md", "summary.json", "page.html", "other-replay.html"])   # no temporary file


def test_an_unfinished_run_is_named_and_writes_no_default_file(replay_file, tmp_path, capsys):
    """A replay at trial 1,000 of 3,000 wrote the default HTML from the mid-run checkpoint,
    saying nothing; once the run had ended, the same command refused: the file "differs"."""
    import json
    folder = tmp_path / "running"
    shutil.copytree(replay_file[0].parent, folder, ignore=shutil.ignore_patterns("*.html", ".lock"))
    os.remove(folder / "runs" / "c_grail-seed0" / "final.json")
    meta = json.loads((folder / "experiment.json").read_text())
    (folder / "experiment.json").write_text(json.dumps({**meta, "trials": 3000}))
    assert replay.main([str(folder)]) == 2
    err = capsys.readouterr().err
    assert "c_grail seed 0 in " in err and "is unfinished: agent at trial 150 of 3,000" in err
    assert "replay this agent with --out FILE" in err and err.count("\n") == 1
    assert not list(folder.glob("*.html"))
    assert replay.main([str(folder), "--out", str(tmp_path / "mid.html")]) == 0
    assert "c_grail seed 0: unfinished: agent at trial 150 of 3,000" in capsys.readouterr().out


def test_trials_per_goal_is_bounded(tmp_path, capsys):
    """10^9 grew to 7.3 GB in 10 minutes, printing nothing."""
    for n in ("1000000000", "0", str(replay.MAX_TRIALS_PER_GOAL + 1)):
        assert replay.main([str(tmp_path), "--trials-per-goal", n]) == 2
        err = capsys.readouterr().err
        assert f"--trials-per-goal must be 1 to {replay.MAX_TRIALS_PER_GOAL}" in err
        assert err.count("\n") == 1


class FakeWindow(replay.RecordingWindow):
    """A live viewer's window that records, at a made-up address."""
    web_url = "http://127.0.0.1:7000/static/"


def test_live_ends_cleanly_and_names_a_server_that_does_not_answer(replay_file, monkeypatch, capsys):
    """stdin closed: EOFError from input(); Ctrl-C, as the prompt invites: a KeyboardInterrupt
    traceback; no loopback network: blocked in zmq's recv without end."""
    import builtins
    import signal
    import threading
    import time

    import meshcat
    folder = str(replay_file[0].parent)
    monkeypatch.setattr(replay, "live_viewer", lambda limit: meshcat.Visualizer(window=FakeWindow()))

    def closed_stdin(prompt=""):
        threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()   # kill PID
        raise EOFError
    monkeypatch.setattr(builtins, "input", closed_stdin)
    assert replay.main([folder, "--live", "--trials-per-goal", "1"]) == 0
    out = capsys.readouterr().out
    assert "stdin is closed: Ctrl-C or kill PID ends the viewer" in out
    assert out.rstrip().endswith("viewer stopped by SIGTERM")

    def ctrl_c(prompt=""):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)
    monkeypatch.setattr(builtins, "input", ctrl_c)
    assert replay.main([folder, "--live", "--trials-per-goal", "1"]) == 0
    captured = capsys.readouterr()
    assert captured.out.rstrip().endswith("viewer stopped by SIGINT") and captured.err == ""

    monkeypatch.setattr(replay, "LIVE_LIMIT", 0.5)
    monkeypatch.setattr(replay.live, "__defaults__", (0.5,))
    monkeypatch.setattr(replay, "live_viewer", lambda limit: time.sleep(30))   # silent
    start = time.time()
    assert replay.main([folder, "--live", "--trials-per-goal", "1"]) == 2
    assert time.time() - start < 5
    err = capsys.readouterr().err
    assert err == ("replay.py: error: --live: the meshcat server it starts on 127.0.0.1 (is the "
                   "loopback network up?) did not answer within 0.5 s\n")
