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
from scene import FIRST_OBSTACLE_ID, Scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def replay_file(made_once):
    """A run of 150 trials and its replay (``replay.html`` in the run's folder), made once
    for the session; the replay's trials."""
    def make(out):
        run = subprocess.run([sys.executable, os.path.join(ROOT, "run_paper.py"), "--systems",
                              "c_grail", "--seeds", "1", "--trials", "150", "--checkpoint-every",
                              "150", "--eval-every", "0", "--final-eval-trials", "4", "--jobs",
                              "1", "--no-progress", "--no-figures", "--out", str(out)],
                             cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr
        assert replay.main([str(out), "--system", "c_grail", "--seed", "0", "--trials-per-goal",
                            "2", "--out", str(out / "replay.html")]) == 0
    out = made_once("replay-run", make)
    agent = replay.load_agent(str(out), "c_grail", 0)
    trials = replay.replay_trials(agent, np.random.default_rng(0), 2)
    return out / "replay.html", trials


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
    frames = sum(len(replay.shown(t).q_trajectory) + replay.PAUSE_FRAMES for t in trials)
    assert f'data-frames="{frames}"' in text
    last_key = max(k["time"] for a in clips for t in a["clip"]["tracks"] for k in t["keys"])
    assert last_key == frames - 1
    assert text.count("<li data-trial=") == len(trials)


@pytest.mark.long(6)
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
                        "--virtual-time-budget=2000", f"--screenshot={shot}", f"file://{html}"],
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
    ckpt = broken / "runs" / "c_grail-seed0" / "checkpoint.npz"
    ckpt.write_bytes(b"not a pickle")
    assert replay.main([str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(ckpt) in err and "corrupt" in err and "Traceback" not in err
    assert "--regenerate" in err and "final.json stays" in err      # not a dead end


@pytest.mark.long(8)
def test_a_clone_without_checkpoints_rebuilds_the_run_before_replaying(replay_file, tmp_path, capsys):
    """Results folders commit final.json, not the checkpoint: the replay reruns the seed and
    replays only once the rerun reproduces the committed final.json (its log's sha256)."""
    folder = str(replay_file[0].parent)
    clone = tmp_path / "clone"
    shutil.copytree(folder, clone, ignore=shutil.ignore_patterns("*.html", "checkpoint.npz",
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
    os.remove(tampered / "runs" / "c_grail-seed0" / "checkpoint.npz")
    final = tampered / "runs" / "c_grail-seed0" / "final.json"
    final.write_text(final.read_text().replace('"log_sha256": "', '"log_sha256": "0'))
    assert replay.main([str(tampered), "--out", str(tmp_path / "t.html")]) == 2
    err = capsys.readouterr().err
    assert "rerun differs" in err and not (tmp_path / "t.html").exists()
    assert not (tampered / "runs" / "c_grail-seed0" / "checkpoint.npz").exists()


def test_regenerate_checks_the_log_not_the_code_and_refuses_other_settings(replay_file, tmp_path, capsys):
    """Comments or refactors change the code hash, not the numbers: the log's sha256 decides.
    Settings that differ make another experiment, refused before anything runs."""
    import json

    import run_paper
    folder = tmp_path / "other-code"
    shutil.copytree(replay_file[0].parent, folder, ignore=shutil.ignore_patterns(
        "*.html", "checkpoint.npz", "log.csv.gz"))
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
    assert "c_grail seed 0" in err and "checkpoint.npz is not the final state" in err
    assert "log_sha256: " in err and " (checkpoint) vs 0" in err
    assert not (tmp_path / "r.html").exists()


@pytest.mark.long(12)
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
    older = ('<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>C-GRAIL replay</title>...'
             '<div id="legend" data-frames="250" data-now="-1">...')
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


def _track_at(tracks, name, frame):
    """A track's value at ``frame`` as three.js plays it: linear between keys (spherical for
    a quaternion), held before the first key and after the last."""
    track = next(t for t in tracks if t["name"] == name)
    times = np.array([k["time"] for k in track["keys"]], dtype=float)
    values = np.array([k["value"] for k in track["keys"]], dtype=float)
    i = int(np.searchsorted(times, frame, side="right"))
    if i == 0 or i == len(times):
        return values[min(i, len(times) - 1)]
    t = (frame - times[i - 1]) / (times[i] - times[i - 1])
    a, b = values[i - 1], values[i]
    if name != ".quaternion":
        return (1 - t) * a + t * b
    b = b if a @ b >= 0 else -b                              # slerp, the short way
    angle = np.arccos(np.clip(a @ b, -1.0, 1.0))
    if angle < 1e-9:
        return a
    return (np.sin((1 - t) * angle) * a + np.sin(t * angle) * b) / np.sin(angle)


def _sent_placements(text, frames):
    """{frame: {link mesh: the 4x4 placement the replay's animation gives it}}."""
    import pinocchio as pin
    clips = next(c for c in commands(text) if c["type"] == "set_animation")["animations"]
    out = {}
    for frame in frames:
        out[frame] = {}
        for a in clips:
            name = a["path"].rsplit("/", 1)[-1]
            if "/icub/visuals/" not in a["path"]:
                continue
            x, y, z, w = _track_at(a["clip"]["tracks"], ".quaternion", frame)
            m = np.eye(4)
            m[:3, :3] = pin.Quaternion(w, x, y, z).normalized().matrix()
            m[:3, 3] = _track_at(a["clip"]["tracks"], ".position", frame)
            out[frame][name] = m
    return out


def _posture_at(trials, frame):
    """(acting arm, its joint angles) at an animation frame of the replay of ``trials``."""
    start = 0
    for trial in trials:
        length = len(trial.q_trajectory) + replay.PAUSE_FRAMES
        if frame < start + length:
            step = min(frame - start, len(trial.q_trajectory) - 1)
            return trial.arm, trial.q_trajectory[step]
        start += length
    raise IndexError(frame)


ARM_LINKS = ("upper_arm_0", "forearm_0", "hand_0")


def test_the_reaching_arms_meshes_sit_where_the_kinematics_puts_its_links(replay_file):
    """The meshes of example-robot-data's iCub are COLLADA files tagged Y_UP that the URDF
    places as z-up: drawn as written (Pinocchio's and three.js's loaders), each stood a
    quarter turn off its link, the upper arm and the forearm across the chain (up to 15 cm
    off it). For sampled frames, between keys too, the placement the replay's animation
    gives each link of the acting arm is the forward kinematics of the posture then
    (Pinocchio, the URDF's placement of the mesh turned z-up), within 1 mm over the mesh;
    and each mesh lies along the arm's chain (its long axis within 10 degrees of it)."""
    import pinocchio as pin

    import kinematics as kin
    html, trials = replay_file
    trials = [replay.shown(t) for t in trials]           # as played: a time-out faster
    total = sum(len(t.q_trajectory) + replay.PAUSE_FRAMES for t in trials)
    frames = sorted(set(np.linspace(0, total - 1, 23).astype(int).tolist()) | {1, 3, 5})
    sent = _sent_placements(html.read_text(), frames)
    model, _ = kin.full_model()
    data = model.createData()
    urdf, _, package_dir = kin.icub_paths()
    geoms = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION, package_dirs=[package_dir])
    z_up = pin.SE3(pin.utils.rotate("x", np.pi / 2), np.zeros(3))      # Y_UP file -> z-up
    worst = turned = 0.0
    for frame in frames:
        arm, q = _posture_at(trials, frame)
        side = kin.ARMS[arm]
        pin.forwardKinematics(model, data, kin.full_configuration({side: q}))
        points = kin.arm_points(side, q)
        for link, (a, b) in zip(ARM_LINKS, ((2, 3), (3, 4), (3, 4))):
            geom = geoms.geometryObjects[geoms.getGeometryId(f"{side[0]}_{link}")]
            expected = (data.oMi[geom.parentJoint] * geom.placement * z_up).homogeneous
            vertices = np.c_[np.array(geom.geometry.vertices()), np.ones(geom.geometry.num_vertices)]
            placed = vertices @ sent[frame][f"{side[0]}_{link}"].T
            worst = max(worst, np.abs(placed - vertices @ expected.T)[:, :3].max())
            if link != "hand_0":          # the upper arm and the forearm: long along local z
                z = vertices[:, 2]
                axis = (placed[z > z.max() - 0.01, :3].mean(axis=0)      # cap to cap
                        - placed[z < z.min() + 0.01, :3].mean(axis=0))
                chain = points[b] - points[a]
                cosine = abs(axis @ chain) / np.linalg.norm(axis) / np.linalg.norm(chain)
                turned = max(turned, np.degrees(np.arccos(min(cosine, 1.0))))
    assert worst < 1e-3 and turned < 10, (f"a mesh up to {worst * 1e3:.1f} mm off the "
                                          f"kinematics, turned {turned:.0f} degrees off the chain")


# --------------------------------------------------------------------------- issue 35's scenes
COMMITTED = {"comparison": os.path.join(ROOT, "results", "sealed", "replay-bandit-vs-c_grail-seed0.html"),
             "stages": os.path.join(ROOT, "results", "sealed", "replay-c_grail-seed0-at1000-5000-50000-split2.html")}


def _tree_digest(folder):
    """sha256 of every file under ``folder`` (name and bytes): what a refusal must not touch."""
    import hashlib
    h = hashlib.sha256()
    for base, dirs, files in sorted(os.walk(folder)):
        dirs.sort()
        for name in sorted(files):
            path = os.path.join(base, name)
            h.update(os.path.relpath(path, folder).encode())
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()


@pytest.mark.parametrize("args, says", [
    (["--systems", "bandit,c_grail"], "holds no system bandit: it holds c_grail"),
    (["--systems", "c_grail"], "name two or more different systems"),
    (["--at", "0"], "--at 0: 0 is not a positive trial count"),
    (["--at", "-5"], "--at -5: -5 is not a positive trial count"),
    (["--at", "50,abc"], "--at 50,abc: 'abc' is not a trial count"),
    (["--at", "151"], "--at 151: beyond the run's 150 trials"),
    (["--at", "100,100"], "a stage given more than once"),
    (["--split", "4"], "--split 4: a goal is 1, 2 or 3"),
    (["--systems", "c_grail,c_grail"], "name two or more different systems"),
    (["--systems", "c_grail,bandit", "--at", "50"], "choose one"),
    (["--at", "50", "--live"], "--live plays the final agent's replay only"),
    (["--at", "100", "--split", "1"], "--split 1: goal 1 (left) first split at trial 103, after "
                                      "the last stage (100)"),
])
def test_scene_options_name_what_is_wrong_in_one_line_and_write_nothing(replay_file, args, says, capsys):
    folder = str(replay_file[0].parent)
    before = _tree_digest(folder)
    assert replay.main([folder, *args]) == 2
    err = capsys.readouterr().err
    assert says in err, err
    assert err.count("\n") == 1 and err.startswith("replay.py: error: ") and "Traceback" not in err
    assert _tree_digest(folder) == before


def test_a_split_that_never_happened_is_refused_before_any_rerun(replay_file, capsys):
    """The run's final.json says which goals split (their ucf): a goal whose ucf stayed
    blank, or a goal never discovered, is named in one line."""
    import json
    folder = replay_file[0].parent
    final = json.loads((folder / "runs" / "c_grail-seed0" / "final.json").read_text())
    blank = [g["target"] for g in final["goals"] if not g["ucf"]]
    absent = [t for t in range(3) if t not in {g["target"] for g in final["goals"]}]
    assert blank or absent, "every goal split within 150 trials: choose another fixture run"
    goal = (blank or absent)[0] + 1
    assert replay.main([str(folder), "--split", str(goal)]) == 2
    err = capsys.readouterr().err
    assert f"--split {goal}: goal {goal} " in err and ("never split" in err or "never discovered" in err)
    assert err.count("\n") == 1


def test_the_committed_folder_refuses_a_missing_system_and_a_stage_past_its_end(capsys):
    folder = os.path.join(ROOT, "results", "sealed")
    before = _tree_digest(folder)
    for args, says in ((["--systems", "bandit,foo"], "holds no system foo: it holds bandit"),
                       (["--at", "1000,60000"], "--at 60,000: beyond the run's 50,000 trials"),
                       (["--system", "bandit", "--split", "1"], "the Bandit detects no context")):
        assert replay.main([folder, *args]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, err
    assert _tree_digest(folder) == before


@pytest.mark.long(12)
def test_stages_say_whether_the_rerun_was_checked_and_a_default_file_is_not_replaced(
        replay_file, tmp_path, capsys):
    """--at replays the rerun agent at each stage in the same contexts; a rerun that stops
    before the run's end says it is not checked; one that reaches it is checked against
    final.json (an edited final.json is refused). The default file is never replaced
    unasked."""
    from harness import replay_scenes
    folder = tmp_path / "res"
    shutil.copytree(replay_file[0].parent, folder, ignore=shutil.ignore_patterns("*.html", ".lock"))
    early = replay_scenes.rerun(str(folder), "c_grail", 0, 100, split_target=0, keep=(60, 100))
    assert not early["checked"] and sorted(early["agents"]) == [60, 100]
    # The split's boxes as a trial's (uint8): as int64 they made numba compile the step loop
    # afresh for every replay of a split (13 s in a fresh clone).
    assert early["split"]["trial"] == 103 and early["split"]["phi"].dtype == \
        early["agents"][60].scene.sample_context(np.random.default_rng(0)).dtype
    trials, header = replay_scenes.stages(early, "c_grail", [60, 100], 0, 1)
    assert "before the run's end (150): not checked against final.json" in header[-1]
    assert {t.stage for t in trials} == {"after 60 trials", "after 100 trials"}
    assert replay.main([str(folder), "--at", "60,150", "--split", "1", "--trials-per-goal", "1"]) == 0
    default = folder / "replay-c_grail-seed0-at60-150-split1.html"
    text = default.read_text()
    assert "the run&#x27;s end checked against final.json" in text
    assert "after 150 trials (the run&#x27;s end)" in text
    import html as html_text
    labels = re.findall(r'<li data-trial="\d+">[^:]*s: <b>([^<]*)</b>: ([^<]*)', html_text.unescape(text))
    # the same contexts at each stage: the trials come in pairs, 60 then 150, same goal and boxes
    contexts = [label.split(";")[0:2] for _, label in labels]
    assert [stage for stage, _ in labels][:2] == ["C-GRAIL; after 60 trials",
                                                   "C-GRAIL; after 150 trials (the run's end)"]
    assert contexts[0] == contexts[1]
    # the split: seed 0's first 150 trials are the reference run's, whose goal 1 split at 103
    assert ("at trial 103 the smart context detector added the left box of goal 1 to the "
            "goal&#x27;s context") in text
    assert [stage for stage, _ in labels][-2:] == ["C-GRAIL; after 102 trials", "C-GRAIL; after 150 trials"]
    assert "(before the split at trial 103: the parent context&#x27;s expert" in text
    assert "(after the split at trial 103: the new context&#x27;s expert" in text
    committed = (replay.REPLAY_MARKS[0].decode() + "an older replay someone committed</title>"
                 + replay.REPLAY_MARKS[1].decode())
    default.write_text(committed)
    assert replay.main([str(folder), "--at", "60,150", "--split", "1", "--trials-per-goal", "1"]) == 2
    assert "exists and this replay differs" in capsys.readouterr().err
    assert default.read_text() == committed
    default.write_text("not a replay")          # not even --overwrite replaces what is no replay
    assert replay.main([str(folder), "--at", "60,150", "--split", "1", "--trials-per-goal", "1",
                        "--overwrite"]) == 2
    assert "is not a replay of replay.py" in capsys.readouterr().err
    assert default.read_text() == "not a replay"
    final = folder / "runs" / "c_grail-seed0" / "final.json"
    final.write_text(final.read_text().replace('"log_sha256": "', '"log_sha256": "0'))
    assert replay.main([str(folder), "--at", "150", "--out", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert "rerun differs" in err and "log_sha256" in err and err.count("\n") == 1
    assert not (tmp_path / "x.html").exists()


def _chromium_or_skip():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: .ci/run installs it")
        pytest.skip("no chromium here (Debian package 'chromium')")
    return chromium


def _chromium(page, budget_ms, screenshot=None, size="1280,720"):
    """Headless Chromium on ``page`` for ``budget_ms`` of virtual time, one browser start:
    the page's DOM then (returned), and a screenshot to ``screenshot`` if given."""
    chromium = _chromium_or_skip()
    with tempfile.TemporaryDirectory() as profile:
        run = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                              "--no-first-run", "--disable-background-networking",
                              "--disable-component-update", "--disable-sync",
                              "--enable-unsafe-swiftshader", f"--user-data-dir={profile}",
                              f"--window-size={size}", f"--virtual-time-budget={budget_ms}",
                              *([f"--screenshot={screenshot}"] if screenshot else []), "--dump-dom",
                              f"file://{page}"], capture_output=True, text=True, timeout=180, check=True)
    return run.stdout


def _trial_times(text):
    """The legend's (start, end) seconds of each trial."""
    return [(float(a), float(b)) for a, b in re.findall(r'<li data-trial="\d+"[^>]*>([\d.]+)-([\d.]+) s:', text)]


@pytest.mark.long(10)
@pytest.mark.parametrize("kind", sorted(COMMITTED))
def test_chromium_plays_each_committed_replay_and_marks_the_trial_playing(kind, tmp_path):
    """Each committed replay (issue 35) is self-contained and under 5 MB; in Chromium it
    draws the targets in front of the robot, its frames advance, and the legend marks the
    trial playing (li.now, data-now) and the caption names it."""
    import html as html_text
    page = COMMITTED[kind]
    assert os.path.getsize(page) <= 5e6
    text = open(page, encoding="utf-8").read()
    assert not re.search(r"<script[^>]+src=", text) and not re.search(r"https?://", text.split("<script>")[0])
    times = _trial_times(text)
    assert len(times) >= 4
    # opened at the second trial (#trial=1): the mark is there, and the frames advance from it
    shot = tmp_path / "shot.png"
    dom = _chromium(f"{page}#trial=1", 2000, screenshot=shot)
    legend = re.search(r'<div id="legend"([^>]*)>', dom).group(1)
    attrs = dict(re.findall(r'data-(\w+)="([^"]*)"', legend))
    frame, now = int(attrs["frame"]), int(attrs["now"])
    seen = attrs["seen"].split(",")                         # "0" first if the seek waited
    assert now >= 1 and seen[seen.index("1"):] == [str(i) for i in range(1, now + 1)], attrs
    assert frame > round(times[1][0] * replay.FPS)           # played on from the trial's start
    assert times[now][0] - 0.05 <= frame / replay.FPS < times[now][1] + 0.05   # legend: 0.1 s
    marked = re.findall(r'<li data-trial="(\d+)"[^>]*class="now"[^>]*>([^<]*)', dom)
    assert [int(m[0]) for m in marked] == [now]
    caption = html_text.unescape(re.search(r'<div id="caption">([^<]*)', dom).group(1))
    assert caption.startswith(f"{now}. ") and "goal " in caption and " arm: " in caption
    import matplotlib.image as mpimg
    image = (mpimg.imread(shot)[..., :3] * 255).astype(int)
    red = (image[..., 0] > 180) & (image[..., 1] < 90) & (image[..., 2] < 90)
    blue = (image[..., 2] > 150) & (image[..., 0] < 170) & (image[..., 2] - image[..., 0] > 40)
    assert red.sum() > 300 and blue.sum() > 300           # the targets and the robot drawn
    rows = np.nonzero(red)[0]
    assert rows.mean() < 0.5 * image.shape[0]             # the targets in front, up in view


# --------------------------------------------------------------------------- a folder from elsewhere
EVIL = "</script><script>document.title='PWNED'</script><script>"


def test_a_caption_from_a_results_folder_cannot_close_the_script(replay_file):
    """A caption holding </script><script>... went unescaped into the page's captions = [...]
    (headless Chromium ran it): JSON inside <script> escapes <, > and &."""
    import copy
    import json
    html, trials = replay_file
    agent = replay.load_agent(str(html.parent), "c_grail", 0)
    plain = replay.replay_html(trials, agent.scene)
    crafted = [copy.copy(t) for t in trials]
    crafted[0].detail, crafted[1].note = EVIL, "a & b <i>"
    text = replay.replay_html(crafted, agent.scene)
    assert "document.title='PWNED'</script>" not in text and "<script>document" not in text
    assert text.count("<script") == plain.count("<script")
    assert text.count("</script") == plain.count("</script")
    captions = json.loads(re.search(r"captions = (\[.*?\]), fps", text).group(1))
    assert EVIL in captions[0] and "a & b <i>" in captions[1]       # the same text, shown
    assert "\\u003c/script\\u003e" in text and "a \\u0026 b \\u003ci\\u003e" in text


@pytest.mark.long(4)
def test_a_final_evaluation_is_verified_before_its_numbers_are_shown(replay_file, tmp_path, capsys):
    """An edited final.json's final_evaluation (a script, or a count made a float) reached
    the captions unchecked: it is recomputed from the final agent and compared first."""
    import json
    folder = tmp_path / "res"
    shutil.copytree(replay_file[0].parent, folder, ignore=shutil.ignore_patterns("*.html", ".lock"))
    path = folder / "runs" / "c_grail-seed0" / "final.json"
    committed = path.read_text()
    own = next(iter(json.loads(committed)["final_evaluation"]["goals"][0]["by_own_boxes"]))
    for edit, shown in ((EVIL, EVIL[:20]), (None, ".0 (final.json)")):
        final = json.loads(committed)
        counts = final["final_evaluation"]["goals"][0]["by_own_boxes"][own]
        counts[1] = edit if edit is not None else float(counts[1])
        path.write_text(json.dumps(final))
        assert replay.main([str(folder), "--at", "150", "--out", str(tmp_path / "x.html")]) == 2
        err = capsys.readouterr().err
        assert "final.json's final_evaluation is not the final agent's: final_evaluation.goals[0]" \
               f".by_own_boxes.{own}[1]: " in err and shown in err, err
        assert err.count("\n") == 1 and not (tmp_path / "x.html").exists()
    path.write_text(committed)
    assert replay.main([str(folder), "--at", "150", "--out", str(tmp_path / "x.html")]) == 0


# -- the replay on a projector (issue 42 item 6) ------------------------------------------
def _trial(touched, steps, arm=1):
    from harness.replay_scenes import ReplayedTrial
    home = np.array(Scene().home)
    q = np.repeat(home[None], steps + 1, axis=0)
    q[:, 0] += np.linspace(0.0, 0.3, steps + 1)
    return ReplayedTrial(1, np.zeros(9, dtype=np.uint8), arm, "x", touched, q)


def test_a_time_out_plays_faster_and_says_so():
    """The stages replay spent 35.5 s of its 70.9 s on one time-out at 20 frames/s."""
    from scene import NO_CONTACT
    slow = _trial(NO_CONTACT, 700)
    fast = replay.shown(slow)
    assert len(fast.q_trajectory) == 700 // replay.TIMEOUT_SPEED + 1
    np.testing.assert_array_equal(fast.q_trajectory[-1], slow.q_trajectory[-1])
    assert fast.note == f"time-out of 700 steps, played {replay.TIMEOUT_SPEED}x faster"
    reach = _trial(FIRST_OBSTACLE_ID, 700)
    assert replay.shown(reach) is reach                    # a contact is shown step by step


def test_the_box_an_arm_hits_turns_magenta_from_the_hit_on():
    """At goal 2 the only cue of a hit was the green sphere's absence."""
    trial = _trial(FIRST_OBSTACLE_ID + 4, 30)
    trial.phi[4] = 1
    text = replay.replay_html([trial], Scene())
    cmds = commands(text)
    hit = [c for c in cmds if c["type"] == "set_object" and c["path"].endswith("/trial_0/hit")]
    assert len(hit) == 1 and hit[0]["object"]["materials"][0]["color"] == replay.COLOURS["hit"]
    tracks = [a for c in cmds if c["type"] == "set_animation" for a in c["animations"]
              if a["path"].endswith("/trial_0/hit")]
    keys = tracks[0]["clip"]["tracks"][0]["keys"]
    assert [(k["time"], k["value"]) for k in keys] == [(0, False), (30, True)]
    assert "magenta: the box hit" in text


def test_the_final_agents_replay_is_titled_and_headed_by_its_system(replay_file, tmp_path):
    """A Bandit replay was titled "C-GRAIL replay" and its legend never named the system."""
    out = tmp_path / "r.html"
    assert replay.main([str(replay_file[0].parent), "--trials-per-goal", "1", "--out", str(out)]) == 0
    text = out.read_text()
    assert "<title>C-GRAIL seed 0: the final agent</title>" in text
    assert "C-GRAIL: the final agent of seed 0, 1 held-out trials per goal" in text
    assert replay.out_problem(str(out)) is None


@pytest.mark.parametrize("kind", sorted(COMMITTED))
def test_a_committed_scene_replay_is_one_its_command_may_replace(kind):
    """docs/replay.md's commands were refused in a fresh clone ("is not a replay of
    replay.py"): the check expected the title "C-GRAIL replay"."""
    assert replay.out_problem(COMMITTED[kind]) is None


@pytest.mark.long(12)
def test_the_scene_is_clear_the_end_stays_marked_and_a_click_after_it_plays(replay_file, tmp_path):
    """At 960x540 the caption lies above the view and the legend below it; when the clips
    end the last trial stays marked (meshcat's player had set their time to 0: trial 0);
    a click on a legend line then plays that trial (the player's clock was left stopped)."""
    import json
    html, trials = replay_file
    text = html.read_text()
    times = _trial_times(text)
    probe = """<script>
function layout() { return JSON.stringify(["caption", "meshcat-pane", "legend"].map(function (id) {
  var r = document.getElementById(id).getBoundingClientRect(); return [r.top, r.bottom]; })); }
var legend = document.getElementById("legend"), moved = false, probe = setInterval(function () {
  var actions = viewer.animator.actions;
  if (!moved && actions.length && +legend.dataset.now === LAST) {
    moved = true;                   // on to the clips' last frame: meshcat's own end follows
    actions.forEach(function (a) { a.time = Math.max(a.time, a.getClip().duration - 0.01); });
  }
  if (legend.dataset.ended !== "1") return;
  clearInterval(probe);
  document.body.dataset.end = legend.dataset.now + "," + legend.dataset.frame;
  document.body.dataset.layout = layout();
  document.querySelectorAll("#legend li")[0].click();
  var after = setInterval(function () {       // the player's clock, advanced as its frames do
    viewer.animator.update();
    var time = viewer.animator.actions.reduce(function (t, a) { return Math.max(t, a.time); }, 0);
    document.body.dataset.after = viewer.animator.playing + "," + time;
    if (time > 0) clearInterval(after); }, 100); }, 100);
</script></body>""".replace("LAST", str(len(times) - 1))
    page = tmp_path / "probe.html"
    page.write_text(text.replace("</body>", probe))
    dom = _chromium(f"{page}#trial={len(times) - 1}", 20000, size="960,540")
    body = dict(re.findall(r'data-(\w+)="([^"]*)"', re.search(r"<body([^>]*)>", dom).group(1)))
    now, frame = map(int, body["end"].split(","))           # when the player had ended
    assert now == len(times) - 1 and frame == round(times[-1][1] * replay.FPS) - 1
    (caption, pane, legend) = json.loads(body["layout"].replace("&quot;", '"'))
    assert caption[1] <= pane[0] + 0.5 and pane[1] <= legend[0] + 0.5 and pane[1] - pane[0] > 200
    playing, time = body["after"].split(",")                 # trial 0 plays from the click
    assert playing == "true" and 0 < float(time) < times[0][1], body
