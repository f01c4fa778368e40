"""Watch what a trained agent does: replay trials in meshcat, as one self-contained HTML file.

    python replay.py results/sealed --system c_grail --seed 0            # -> replay HTML
    python replay.py results/sealed --system c_grail --seed 0 --live     # a live meshcat viewer

A saved run's final agent (its checkpoint) replays a few trials per goal in random contexts,
learning off, each with the expert the selector values most. The iCub is Pinocchio's
``MeshcatVisualizer`` with the example-robot-data model (its light collision meshes, so that
the file stays small), with the acting arm's kinematic chain (shoulder, elbow, scoop) drawn
over it; targets and obstacles are meshcat spheres and boxes; the camera looks from behind
and above the head. The trials are played one after the other; each trial's objects (its
present obstacles, the targets, the touched target in green from the touch on) form one
group whose visibility track switches it on for the trial's time; a legend lists the trials
(goal, each goal's boxes in words, arm, outcome). The HTML inlines meshcat's viewer
JavaScript and every command: no server, no network.
"""
from __future__ import annotations

import argparse
import json
import contextlib
import dataclasses
import os
import signal
import sys
import threading

import numpy as np

import kinematics as kin
import run_paper
from harness import experiment as ex
from harness import reachability
from harness import replay_scenes as rs
from harness.replay_scenes import ReplayedTrial
from harness.experiment import CheckpointError, ResultsError, held_out_trials, load_agent
from scene import FIRST_OBSTACLE_ID, N_OBSTACLES, N_TARGETS, NO_CONTACT, Scene

FPS = int(round(1 / kin.DT))
PAUSE_FRAMES = 10          # still frames after each trial
STRIDE = 1                 # key every step: between keys the viewer interpolates each mesh's
                           # placement on its own, and every second step left them up to 7 mm
                           # off the chain (issue 35); the resting arm is keyed once per trial
CAMERA_OFFSET = (0.32, 0.0, 0.62)   # from the targets' centre, m: behind the head, above it
COLOURS = {"target": 0xD22828, "on": 0x28BE3C, "obstacle": 0x966E46, "hit": 0xC828B4,
           "chain": 0x202020, "scoop": 0xF0C814}
TIMEOUT_SPEED = 5          # a time-out (700 steps, 35 s at 20 frames/s) plays this much faster
COLOUR_KEY = ("red: the targets; green: the target touched; brown: the boxes present; "
              "magenta: the box hit")
HIDDEN_PARTS = ("head_0",)  # the robot's head, in front of the camera once drawn upright
LINK_RADIUS = 0.007        # m: the reaching arm's chain, drawn over the robot's meshes


def shown(trial: ReplayedTrial) -> ReplayedTrial:
    """The trial as the replay plays it: a time-out (no contact) every
    :data:`TIMEOUT_SPEED`-th step (its last included), and said so; any other as it is."""
    q = trial.q_trajectory
    if trial.touched != NO_CONTACT or len(q) <= 2 * TIMEOUT_SPEED:
        return trial
    faster = np.concatenate([q[:-1:TIMEOUT_SPEED], q[-1:]])
    note = f"time-out of {len(q) - 1} steps, played {TIMEOUT_SPEED}x faster"
    return dataclasses.replace(trial, q_trajectory=faster,
                               note="; ".join(p for p in (trial.note, note) if p))


def replay_trials(agent, rng: np.random.Generator, trials_per_goal: int) -> list[ReplayedTrial]:
    """Re-run ``trials_per_goal`` held-out trials of every known goal (learning off, state
    untouched; ``experiment.held_out_trials``), keeping what the viewer shows."""
    return [ReplayedTrial(t.goal.target, t.phi.copy(), t.attempt.arm,
                          "goal reached" if t.gm else t.attempt.label(t.gm), t.attempt.touched,
                          t.attempt.q_trajectory)
            for t in held_out_trials(agent, rng, trials_per_goal)]


class RecordingWindow:
    """Stands in for meshcat's server connection: keeps the packed commands, in order."""

    def __init__(self):
        self.commands: list[bytes] = []

    def send(self, command):
        import umsgpack
        # floats in single precision (a replay's keys are most of its bytes; 1e-7 relative,
        # under a micrometre here)
        self.commands.append(umsgpack.packb(command.lower(), force_float_precision="single"))


def _robot(viewer):
    """Pinocchio's MeshcatVisualizer of the whole iCub on ``viewer`` (collision meshes)."""
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer
    model, _ = kin.full_model()
    urdf, _, package_dir = kin.icub_paths()
    geoms = upright_meshes(pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION,
                                                 package_dirs=[package_dir]))
    viz = MeshcatVisualizer(model, None, geoms)      # no hidden collision copy: half the meshes
    viz.initViewer(viewer=viewer)
    viz.loadViewerModel(rootNodeName="icub", visual_color=[0.25, 0.4, 0.95, 1.0])
    viz._moving = _arm_geometries(viz)
    viz._moving_of = {arm: _arm_geometries(viz, (arm,)) for arm in kin.ARMS}
    return viz


# The iCub meshes of example-robot-data are COLLADA files tagged Y_UP, and the URDF's <origin>
# of each assumes a loader that turns a Y-up mesh into the URDF's z-up frames (a quarter turn
# about x, as ROS's loaders do). Pinocchio's loader (assimp) and meshcat's (three.js's
# ColladaLoader) keep a Y_UP file's vertices as written: every mesh stood a quarter turn about
# its own x axis off its link, the upper arm and the forearm across the arm's chain instead of
# along it (docs/replay_screenshot.png before issue 35). The turn, put back per mesh:
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])   # Rx(+90 deg)


def collada_up_axis(path: str) -> str:
    """The ``<up_axis>`` a COLLADA file declares (COLLADA's default, Y_UP, if none)."""
    import re
    with open(path, encoding="utf-8", errors="replace") as f:
        found = re.search(r"<up_axis>\s*([XYZ]_UP)\s*</up_axis>", f.read(4096))
    return found.group(1) if found else "Y_UP"


def upright_meshes(geoms):
    """``geoms`` with each Y_UP COLLADA mesh's placement turned into the URDF's z-up frame
    (:data:`Y_UP_TO_Z_UP`), so that the meshes sit on the links the kinematics moves."""
    import pinocchio as pin
    turn = pin.SE3(Y_UP_TO_Z_UP, np.zeros(3))
    for geom in geoms.geometryObjects:
        if geom.meshPath.lower().endswith(".dae") and collada_up_axis(geom.meshPath) == "Y_UP":
            geom.placement = geom.placement * turn
    return geoms


def _stage(viewer, scene: Scene) -> None:
    """A camera behind and above the robot's head, looking at the targets: the robot's own
    view (goal 1, the left target, on the left, as in the camera image), with the reaching
    arm, the target and its boxes in front of it; no grid, no axes."""
    import meshcat.transformations as tf

    viewer["/Cameras/default"].set_transform(
        tf.translation_matrix(np.mean(scene.target_centres, axis=0)))
    # The camera's own frame is y-up: (x, z, -y) of the world offset CAMERA_OFFSET.
    x, y, z = CAMERA_OFFSET
    viewer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])
    # The camera is where the robot's eyes are: its own head, drawn, would hide the targets
    for part in HIDDEN_PARTS:
        viewer["icub"]["visuals"][part].set_property("visible", False)
    viewer["/Grid"].set_property("visible", False)
    viewer["/Axes"].set_property("visible", False)


def _arm_geometries(viz, arms=kin.ARMS) -> list:
    """The geometry objects that move with ``arms`` (the rest of the body stays still)."""
    arm_joints = {viz.model.getJointId(kin.joint_name(a, j)) for a in arms for j in kin.JOINTS}

    def moves(joint):
        while joint > 0:
            if joint in arm_joints:
                return True
            joint = viz.model.parents[joint]
        return False
    return [g for g in viz.visual_model.geometryObjects if moves(g.parentJoint)]


def _pose_arms(viz, frame, arm_q: dict, moving=None) -> None:
    """Key the arms' link transforms for one animation frame (Pinocchio placements); only
    those of the geometries ``moving`` if given (all that move with an arm otherwise)."""
    import pinocchio as pin
    pin.forwardKinematics(viz.model, viz.data, kin.full_configuration(arm_q))
    pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
    for geom in viz._moving if moving is None else moving:
        name = viz.getViewerNodeName(geom, pin.GeometryType.VISUAL)
        placement = viz.visual_data.oMg[viz.visual_model.getGeometryId(geom.name)]
        frame[name].set_transform(placement.homogeneous)


# The chain drawn: shoulder -> elbow -> scoop, kinematics' points 2, 3 and 4 (0-2 coincide,
# the three shoulder joints); rigid links, so each is one cylinder of fixed length.
CHAIN = (2, 3, 4)


def _link_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rigid transform that lays meshcat's cylinder (along y, centred) from a to b (its
    length |b - a|: animation tracks carry no scale)."""
    y = (b - a) / np.linalg.norm(b - a)
    x = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.99 else np.cross(y, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, np.cross(x, y), 0.5 * (a + b)
    return t


def _pose_chain(frame, points: np.ndarray) -> None:
    """Key the reaching arm's chain and scoop point for one frame."""
    import meshcat.transformations as tf
    for k, (a, b) in enumerate(zip(CHAIN, CHAIN[1:])):
        frame["chain"][f"link_{k}"].set_transform(_link_transform(points[a], points[b]))
    frame["chain"]["scoop"].set_transform(tf.translation_matrix(points[CHAIN[-1]]))


def build_scene(viewer, scene: Scene, trials: list[ReplayedTrial]):
    """The robot, then per trial a group with its targets and present obstacles, animated."""
    import meshcat.geometry as g
    import meshcat.transformations as tf
    from meshcat.animation import Animation

    viz = _robot(viewer)
    _stage(viewer, scene)
    material = {k: g.MeshLambertMaterial(color=c) for k, c in COLOURS.items()}
    # The acting arm's kinematic chain and its scoop point (what touches), plain to follow
    # where the collision meshes leave gaps at the joints
    rest = kin.home_points(kin.ARMS[0], scene.home)
    for k, (a, b) in enumerate(zip(CHAIN, CHAIN[1:])):
        length = float(np.linalg.norm(rest[b] - rest[a]))
        viewer["chain"][f"link_{k}"].set_object(g.Cylinder(length, LINK_RADIUS), material["chain"])
    viewer["chain"]["scoop"].set_object(g.Sphere(0.012), material["scoop"])
    starts, frame = [], 0
    for i, trial in enumerate(trials):
        group = viewer["trials"][f"trial_{i}"]
        for t in range(N_TARGETS):
            node = group[f"target_{t}"]
            node.set_object(g.Sphere(scene.target_radius), material["target"])
            node.set_transform(tf.translation_matrix(scene.target_centres[t]))
        if 0 <= trial.touched < N_TARGETS:
            on = group["switched_on"]
            on.set_object(g.Sphere(scene.target_radius * 1.02), material["on"])
            on.set_transform(tf.translation_matrix(scene.target_centres[trial.touched]))
        def box(node, k, colour, grow=1.0):
            node.set_object(g.Box((scene.box_hi[k] - scene.box_lo[k]) * grow), material[colour])
            node.set_transform(tf.translation_matrix(0.5 * (scene.box_lo[k] + scene.box_hi[k])))
        for k in range(N_OBSTACLES):
            if trial.phi[k]:
                box(group[f"obstacle_{k}"], k, "obstacle")
        if trial.touched >= FIRST_OBSTACLE_ID:       # the box hit, over it from the hit on
            box(group["hit"], trial.touched - FIRST_OBSTACLE_ID, "hit", grow=1.04)
        starts.append(frame)
        frame += len(trial.q_trajectory) + PAUSE_FRAMES
    total = frame

    anim = Animation(default_framerate=FPS)
    at_rest = {arm: scene.home for arm in kin.ARMS}     # the arm that does not act rests there
    for i, trial in enumerate(trials):
        group = viewer["trials"][f"trial_{i}"]
        end = starts[i] + len(trial.q_trajectory) + PAUSE_FRAMES
        for f, visible in ((0, i == 0), (starts[i], True), (min(end, total - 1), i == len(trials) - 1)):
            with anim.at_frame(group, f) as fr:
                fr.set_property("visible", "boolean", bool(visible))
        marker = ("switched_on" if 0 <= trial.touched < N_TARGETS else
                  "hit" if trial.touched >= FIRST_OBSTACLE_ID else None)
        if marker:
            touch = starts[i] + len(trial.q_trajectory) - 1
            for f, visible in ((0, False), (touch, True)):
                with anim.at_frame(group[marker], f) as fr:
                    fr.set_property("visible", "boolean", visible)
        _key_trial(anim, viewer, viz, trial, starts[i], at_rest, scene)
    viz.display(kin.full_configuration(at_rest))
    viewer.set_animation(anim, play=True, repetitions=0)
    return total


def _key_trial(anim, viewer, viz, trial: ReplayedTrial, start: int, at_rest: dict,
               scene: Scene) -> None:
    """Key one trial's frames from ``start``: the acting arm and its chain every
    :data:`STRIDE` steps, held through the pause; the arm at rest at the trial's first and
    last frames only (it does not move in between)."""
    acting = kin.ARMS[trial.arm]
    q = list(trial.q_trajectory)
    last = len(q) + PAUSE_FRAMES - 1
    keyed = sorted(set(range(0, len(q), STRIDE)) | {len(q) - 1, last})
    for j in keyed:
        angles = q[min(j, len(q) - 1)]
        with anim.at_frame(viewer, start + j) as fr:
            _pose_arms(viz, fr, {**at_rest, acting: angles},
                       moving=None if j in (0, last) else viz._moving_of[acting])
            _pose_chain(fr, kin.both_arms_points(trial.arm, angles, scene.home)[trial.arm])


class NumberedIds:
    """Stands in for the ``uuid`` module inside meshcat.geometry, whose objects take a
    time-based ``uuid1`` each: numbered ids instead, so that the same replay is the same
    bytes (the ids only link a scene's objects to their geometries and materials)."""

    def __init__(self):
        self.count = 0

    def uuid1(self):
        import uuid
        self.count += 1
        return uuid.UUID(int=self.count)


@contextlib.contextmanager
def numbered_meshcat_ids():
    """While it lasts, meshcat's objects get :class:`NumberedIds`' ids."""
    import meshcat.geometry
    saved = meshcat.geometry.uuid
    meshcat.geometry.uuid = NumberedIds()
    try:
        yield
    finally:
        meshcat.geometry.uuid = saved


def script_json(value) -> str:
    """``value`` as JSON to put inside a <script>: ``<``, ``>`` and ``&`` escaped
    (``\\u003c``...), so that no text from a results folder (a caption) can close the script
    or open another (the OWASP rule for JSON embedded in HTML)."""
    return (json.dumps(value).replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("&", "\\u0026"))


def replay_html(trials: list[ReplayedTrial], scene: Scene, header=(),
                title: str = "C-GRAIL replay") -> str:
    """One self-contained HTML page (meshcat viewer inlined) playing the trials; the same
    trials give the same bytes. ``header``: lines the legend prints above the trials (what
    is compared, how the contexts were chosen, whether the states were checked). The trial
    playing is marked in the legend and named in a caption above the view."""
    import html

    import meshcat
    from meshcat.servers.zmqserver import VIEWER_ROOT, create_command
    trials = [shown(t) for t in trials]
    window = RecordingWindow()
    viewer = meshcat.Visualizer(window=window)
    with numbered_meshcat_ids():
        total = build_scene(viewer, scene, trials)
    with open(os.path.join(VIEWER_ROOT, "main.min.js")) as f:
        viewer_js = f.read()
    commands = "".join(create_command(c) for c in window.commands)
    t = 0.0
    items, starts, captions = [], [], []
    for i, trial in enumerate(trials):
        length = (len(trial.q_trajectory) + PAUSE_FRAMES) / FPS
        starts.append(int(round(t * FPS)))
        said = "; ".join(p for p in (trial.system, trial.stage) if p)
        items.append(f'<li data-trial="{i}">{t:.1f}-{t + length:.1f} s: '
                     + (f"<b>{html.escape(said)}</b>: " if said else "")
                     + f"{html.escape(trial.label())}"
                     + (f" <i>({html.escape(trial.note)})</i>" if trial.note else "") + "</li>")
        captions.append("\n".join(p for p in (trial.caption(), trial.note, trial.detail) if p))
        t += length
    heading = "".join(f"<div>{html.escape(line)}</div>" for line in (*header, COLOUR_KEY))
    # The caption above the view and the legend below it, never over it: the scene stays
    # clear at any window size (1280x720 and 960x540 were covered when they overlaid it).
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body {{margin: 0; overflow: hidden; height: 100vh; display: flex; flex-direction: column}}
#meshcat-pane {{flex: 1 1 auto; min-height: 0; position: relative; overflow: hidden}}
#legend {{flex: 0 0 auto; position: relative; background: #f4f4f4; border-top: 1px solid #ccc;
font: clamp(11px, 2.1vh, 15px) sans-serif; padding: 2px 8px; max-height: 24vh; overflow: auto}}
#legend ol {{margin: 2px 0; padding-left: 2.2em}} #legend li.now {{background: #ffe680; font-weight: bold}}
#caption {{flex: 0 0 auto; order: -1; font: bold clamp(13px, 3vh, 22px) sans-serif; background: #fff;
border-bottom: 1px solid #ccc; padding: 3px 10px; white-space: pre-line; min-height: 2.4em}}</style></head>
<body><div id="meshcat-pane"></div>
<div id="caption"></div>
<div id="legend" data-frames="{total}" data-now="-1" data-frame="-1"><b>{html.escape(title)} ({len(trials)} trials, {FPS} frames/s)</b>{heading}
<ol start="0">{"".join(items)}</ol></div>
<script>{viewer_js}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
viewer.set_property(["Background"], "top_color", [1, 1, 1]);
viewer.set_property(["Background"], "bottom_color", [0.85, 0.88, 0.92]);
{commands}
</script>
<script>
// The trial playing now: marked in the legend (data-now, li.now) and named in the caption.
(function () {{
  var starts = {script_json(starts)}, captions = {script_json(captions)}, fps = {FPS};
  var legend = document.getElementById("legend"), caption = document.getElementById("caption");
  // meshcat's controls, put at the page's top right, covered the caption: into the view's corner
  var controls = document.querySelector("body > .dg.main");
  if (controls) document.getElementById("meshcat-pane").appendChild(controls);
  var items = legend.querySelectorAll("li"), shown = -1;
  // A trial's line, clicked, plays from that trial; #trial=N in the address opens there.
  // Each node's clip plays once and holds its last key, so the time is the latest clip's
  // (as meshcat's own time slider reads it), and a seek restarts every clip there.
  // The player's clock is restarted too: once the clips have ended it is stopped, and a
  // seek that only set the time froze the view on the last trial under the new caption.
  var last = -1;
  function seek(i) {{
    viewer.animator.play();
    viewer.animator.actions.forEach(function (a) {{
      a.reset(); a.play(); a.time = Math.min(starts[i] / fps, a.getClip().duration); }});
    viewer.animator.mixer.update(0);
    last = -1;
  }}
  items.forEach(function (li, i) {{ li.style.cursor = "pointer"; li.onclick = function () {{ seek(i); }}; }});
  var asked = /trial=(\\d+)/.exec(window.location.hash), pending = -1;
  if (asked && +asked[1] < starts.length) pending = +asked[1];
  function mark() {{
    var actions = viewer.animator ? viewer.animator.actions : [];
    if (pending >= 0 && actions.length) {{ seek(pending); pending = -1; }}
    var time = actions.reduce(function (t, a) {{ return Math.max(t, a.time); }}, 0);
    var frame = Math.floor(time * fps + 1e-6), now = 0;
    // At the end meshcat's player stops and sets every clip's time to 0, the view left on
    // the last frame: the mark stays there, on the last trial, not trial 0.
    var ended = actions.length > 0 && !viewer.animator.playing && time === 0 && last > 0;
    if (ended) frame = +legend.dataset.frames - 1; else last = frame;
    legend.dataset.ended = ended ? "1" : "0";
    while (now + 1 < starts.length && starts[now + 1] <= frame) now++;
    legend.dataset.frame = frame;
    if (now !== shown) {{
      if (shown >= 0) items[shown].className = "";
      items[now].className = "now";
      legend.dataset.now = now;
      legend.dataset.seen = (legend.dataset.seen ? legend.dataset.seen + "," : "") + now;
      caption.textContent = now + ". " + captions[now];
      legend.scrollTop = Math.max(0, items[now].offsetTop - legend.clientHeight / 2);
      shown = now;
    }}
    requestAnimationFrame(mark);
  }}
  mark();
}})();
</script></body></html>
"""


# A C-GRAIL run's rebuild measured on one core: 48 s for 50,000 trials and its final
# evaluation; C-Transfer's trials are about twice as long.
MS_PER_TRIAL = 1.0


def rebuild_if_absent(folder: str, system: str, seed: int) -> None:
    """A finished run whose checkpoint a clone does not hold (results folders commit only
    final.json) is rerun from its seed, and kept only if it reproduces the committed
    final.json, the sha256 of its whole per-trial log included."""
    ex.refuse_legacy_checkpoint(folder, system, seed)     # never rebuilt over silently
    final = ex.final_path(folder, system, seed)
    if os.path.exists(ex.checkpoint_path(folder, system, seed)) or not os.path.exists(final):
        return
    trials = ex.Experiment.load(folder).trials
    print(f"{system} seed {seed}: no checkpoint in {folder} (not committed); rerunning the seed "
          f"to rebuild it, {trials:,} trials, about {trials * MS_PER_TRIAL / 6e4:.0f} min on one core")
    print(run_paper.rebuild_run(folder, system, seed))


def check_run_is_held(folder: str, system: str, seed: int) -> None:
    """ResultsError unless ``folder`` is a results folder whose experiment has the run
    (system, seed); the message lists what the folder holds."""
    exp = run_paper.results_folder(folder)
    absent = [f"system {system}"] * (system not in exp.systems) + \
        [f"seed {seed}"] * (seed not in exp.seeds)
    if absent:
        raise ResultsError(f"{folder} holds no {' and no '.join(absent)}: it holds "
                           f"{', '.join(exp.systems)} with seeds {', '.join(map(str, exp.seeds))}")


def verified_agent(folder: str, system: str, seed: int):
    """The run's agent from its checkpoint; a finished run's checkpoint is first checked
    against its final.json (experiment.verify_checkpoint: the final trial, the log's sha256,
    the goals); an earlier version's pickle is refused unread."""
    ex.refuse_legacy_checkpoint(folder, system, seed)
    final = ex.final_path(folder, system, seed)
    if os.path.exists(final) and os.path.exists(ex.checkpoint_path(folder, system, seed)):
        exp = ex.Experiment.load(folder)
        return ex.verify_checkpoint(folder, exp, system, seed, ex.read_json_or_refuse(final))["agent"]
    return load_agent(folder, system, seed)


# What every replay of this tool holds, whatever its title (the system's, a comparison's,
# the stages'): its first bytes, and its legend within its first REPLAY_HEAD_BYTES. Only
# such a file is ever replaced (--overwrite).
REPLAY_MARKS = (b'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>',
                b'<div id="legend" data-frames="')
REPLAY_HEAD_BYTES = 4096
# Each frame adds about KB_PER_FRAME kB to the HTML (its poses; measured 0.727 from the
# sizes of 3 and 12 trials' replays): a trial one frame a step and PAUSE_FRAMES more, 20-70
# kB for a reach of 20-90 steps, about 110 kB for a time-out played faster, at most 0.5 MB
# (a contact at the last step). 10^9 trials per goal grew to 7.3 GB in 10 minutes, silently.
KB_PER_FRAME = 0.73
MAX_TRIALS_PER_GOAL = 20
LIVE_LIMIT = 10.0          # s for the live viewer's meshcat server to answer


def replay_problem(path: str, held: bytes | None) -> str | None:
    """Why the existing file ``path`` (``held``: its first bytes, None if it is no regular
    file) is not a replay of this tool, which --overwrite alone must not replace; None if
    it is one."""
    if os.path.islink(path):
        return "it is a symlink; give the file itself"
    if held is None:
        return "it is not a regular file"
    if not held.startswith(REPLAY_MARKS[0]) or REPLAY_MARKS[1] not in held[:REPLAY_HEAD_BYTES]:
        return "its content is not this tool's HTML"
    return None


def out_problem(out: str) -> str | None:
    """Why the replay cannot go to ``out`` at all (checked before anything is computed):
    its folder missing, a name not ending in .html, or a file there that is not a replay of
    this tool, which not even --overwrite replaces (``--out README.md`` printed "written")."""
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        return f"--out {out}: the folder {os.path.dirname(out) or '.'} does not exist"
    if not out.endswith(".html"):
        return f"--out {out}: a replay is an HTML file, its name ends in .html"
    if os.path.lexists(out):
        held = None
        if os.path.isfile(out) and not os.path.islink(out):
            with open(out, "rb") as f:
                held = f.read(REPLAY_HEAD_BYTES)
        problem = replay_problem(out, held)
        if problem:
            return f"{out} is not a replay of replay.py ({problem}): not replaced, even with --overwrite"
    return None


def write_replay(out: str, text: str, overwrite: bool) -> str:
    """Write the replay to ``out`` (a replay's place: :func:`out_problem`) atomically, a
    temporary file then a rename. A replay there is left as it was when it holds the same
    bytes, and replaced only with ``overwrite``. Returns what was done."""
    data = text.encode("utf-8")
    existed = os.path.lexists(out)
    if existed:
        with open(out, "rb") as f:
            if f.read() == data:
                return "identical to the file there, left as it was"
        if not overwrite:
            raise ResultsError(f"{out} exists and this replay differs from it (another agent, "
                               "or a replay made before ids were numbered); write it elsewhere "
                               "with --out FILE, or replace it with --overwrite")
    ex.save_atomically(out, lambda f: f.write(data))
    return "replaced" if existed else "written"


def unfinished_note(folder: str, system: str, seed: int, agent) -> str | None:
    """For a run without final.json (still running, or stopped), what its checkpoint's
    agent is: "unfinished: agent at trial 1,000 of 3,000"; None for a finished run."""
    if ex.run_finished(folder, system, seed):
        return None
    return (f"unfinished: agent at trial {agent.trial:,} of "
            f"{ex.Experiment.load(folder).trials:,} (its last checkpoint)")


def live_viewer(limit: float):
    """A meshcat viewer on its own local server, its connection answering within ``limit``
    seconds (each command waits at most that long): without a loopback network, meshcat's
    first command waited for an answer without end."""
    import meshcat
    import zmq

    viewer = meshcat.Visualizer()
    socket = viewer.window.zmq_socket
    for option in (zmq.RCVTIMEO, zmq.SNDTIMEO):
        socket.setsockopt(option, int(limit * 1000))
    socket.setsockopt(zmq.LINGER, 0)
    viewer.window.request_web_url()            # zmq.Again if nothing answers
    return viewer


def live(agent, trials: list, limit: float = LIVE_LIMIT) -> int:
    """Stream the trials to a live viewer, and keep it until Enter, Ctrl-C or another stop
    signal (only a signal, when stdin is closed); the exit then kills meshcat's server,
    which a SIGTERM left running. A UsageError within ``limit`` seconds if that server does
    not answer."""
    with run_paper.stop_signals():
        try:
            viewer = run_paper.within(limit, lambda: live_viewer(limit), "--live",
                                      "the meshcat server it starts on 127.0.0.1 (is the "
                                      "loopback network up?) did not answer")
            build_scene(viewer, agent.scene, [shown(t) for t in trials])
        except run_paper.Stopped as stop:
            return say(f"stopped by {signal.Signals(stop.signum).name} before the viewer was "
                       "ready", 128 + stop.signum)
        print(f"open {viewer.url()} ; Enter or Ctrl-C to stop", flush=True)
        try:
            input()
            how = "Enter"
        except EOFError:                        # stdin closed (< /dev/null, a batch job)
            print("stdin is closed: Ctrl-C or kill PID ends the viewer", flush=True)
            how = wait_for_a_stop_signal()
        except run_paper.Stopped as stop:
            how = signal.Signals(stop.signum).name
    print(f"viewer stopped by {how}")
    return 0


def wait_for_a_stop_signal() -> str:
    """Block until one of run_paper's stop signals arrives; its name."""
    try:
        threading.Event().wait()
    except run_paper.Stopped as stop:
        return signal.Signals(stop.signum).name
    return "?"


def say(line: str, code: int) -> int:
    """One line on stderr, and the exit code."""
    print(f"replay.py: {line}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", help="a results folder of run_paper.py")
    p.add_argument("--system", default="c_grail")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials-per-goal", type=int, default=2,
                   help=f"trials replayed per goal, 1 to {MAX_TRIALS_PER_GOAL}")
    p.add_argument("--replay-seed", type=int, default=0, help="seed of the replayed contexts")
    p.add_argument("--out", help="HTML file (default RESULTS/replay-<system>-seed<k>.html)")
    p.add_argument("--overwrite", action="store_true", help="replace the HTML file if it "
                   "exists and differs (a committed one, for the reference runs); only a "
                   "replay of this tool is ever replaced")
    p.add_argument("--live", action="store_true", help="stream to a live meshcat viewer instead")
    p.add_argument("--systems", help="a comparison: two or more systems of RESULTS (e.g. "
                   "bandit,c_grail), their final agents in the same contexts, chosen where "
                   "their held-out outcomes differ")
    p.add_argument("--at", help="stages: the agent of --system after these trials (e.g. "
                   "1000,5000,50000), rebuilt by rerunning the seed")
    p.add_argument("--split", type=int, metavar="GOAL", help="with or without --at: goal GOAL's "
                   "(1 left, 2 centre, 3 right) first split, its context before and after")
    args = p.parse_args(argv)
    if not 1 <= args.trials_per_goal <= MAX_TRIALS_PER_GOAL:
        return say(f"error: --trials-per-goal must be 1 to {MAX_TRIALS_PER_GOAL} (each trial "
                   f"adds {KB_PER_FRAME} kB a frame to the HTML, 20-70 kB for a reach, at most 0.5 MB), got "
                   f"{args.trials_per_goal:,}", 2)
    if args.replay_seed < 0:
        return say(f"error: --replay-seed must be 0 or more (numpy's seeds are), got "
                   f"{args.replay_seed}", 2)
    if args.systems is not None or args.at is not None or args.split is not None:
        return scenes_main(args)
    if not os.path.isdir(args.results):
        return say(f"error: RESULTS {args.results} is not a folder (a results folder of "
                   "run_paper.py)", 2)
    out = args.out or os.path.join(args.results, f"replay-{args.system}-seed{args.seed}.html")
    if not args.live and out_problem(out):
        return say(f"error: {out_problem(out)}", 2)
    try:
        check_run_is_held(args.results, args.system, args.seed)
        rebuild_if_absent(args.results, args.system, args.seed)
        agent = verified_agent(args.results, args.system, args.seed)
    except (CheckpointError, ResultsError) as exc:
        return say(f"error: {exc}", 2)
    note = unfinished_note(args.results, args.system, args.seed, agent)
    if note and args.out is None and not args.live:
        return say(f"error: {args.system} seed {args.seed} in {args.results} is {note}: the "
                   "default file is the finished run's; finish the run (the command that "
                   "started it), or replay this agent with --out FILE", 2)
    if note:
        print(f"{args.system} seed {args.seed}: {note}")
    trials = replay_trials(agent, np.random.default_rng(args.replay_seed), args.trials_per_goal)
    if not trials:
        return say("error: that agent knows no goal yet", 2)
    if args.live:
        try:
            return live(agent, trials)
        except run_paper.UsageError as exc:
            return say(f"error: {exc}", 2)
    name = rs.system_name(args.system)
    title = f"{name} seed {args.seed}: the final agent"
    header = [f"{name}: the final agent of seed {args.seed}, {args.trials_per_goal} held-out "
              "trials per goal (learning off, contexts drawn at random)"]
    try:
        done = write_replay(out, replay_html(trials, agent.scene, header, title),
                            overwrite=args.overwrite)
    except ResultsError as exc:
        return say(f"error: {exc}", 2)
    print(f"{out}: {len(trials)} trials, {os.path.getsize(out) / 1e6:.1f} MB, {done}")
    return 0


def scenes_main(args) -> int:
    """replay.py --systems / --at / --split (harness/replay_scenes.py): a comparison, or
    stages and a split, written as one HTML file like the final agent's replay."""
    try:
        return _scenes(args)
    except (CheckpointError, ResultsError) as exc:
        print(f"replay.py: error: {exc}", file=sys.stderr)
        return 2


def _scenes(args) -> int:
    def refuse(message):
        raise rs.ReplayInputError(message)
    if not os.path.isdir(args.results):
        refuse(f"RESULTS {args.results} is not a folder (a results folder of run_paper.py)")
    if args.systems is not None and (args.at is not None or args.split is not None):
        refuse("--systems compares final agents; --at and --split replay one run (--system): "
               "choose one")
    if args.live:
        refuse("--live plays the final agent's replay only; write --systems, --at or --split "
               "to an HTML file")
    if not 1 <= args.trials_per_goal <= 10:
        refuse("--trials-per-goal must be 1 to 10 with --systems, --at or --split")
    exp = run_paper.results_folder(args.results)
    if args.systems is not None:
        systems = rs.parse_systems(args.systems)
        for system in systems:
            check_run_is_held(args.results, system, args.seed)
            if not os.path.exists(ex.final_path(args.results, system, args.seed)):
                refuse(f"{system} seed {args.seed} has not finished in {args.results} (no "
                       "final.json): a comparison replays final agents")
        name = f"replay-{'-vs-'.join(systems)}-seed{args.seed}.html"
    else:
        check_run_is_held(args.results, args.system, args.seed)
        stages = rs.parse_stages(args.at) if args.at is not None else [exp.trials]
        rs.check_stages(stages, exp.trials)
        if args.split is not None:
            rs.check_split(args.results, args.system, args.seed, args.split)
        if stages[-1] == exp.trials and not os.path.exists(
                ex.final_path(args.results, args.system, args.seed)):
            refuse(f"{args.system} seed {args.seed} has not finished in {args.results} (no "
                   "final.json to check the rerun against)")
        name = (f"replay-{args.system}-seed{args.seed}"
                + (f"-at{'-'.join(map(str, stages))}" if args.at is not None else "")
                + (f"-split{args.split}" if args.split is not None else "") + ".html")
    out = args.out or os.path.join(args.results, name)
    if out_problem(out):                 # before anything is computed, as the final agent's
        refuse(out_problem(out))
    if args.systems is not None:
        agents = {}
        for system in systems:
            print(f"{system} seed {args.seed}: its final agent")
            agents[system] = _final_agent(args.results, system, args.seed)
        trials, header = rs.comparison(agents, args.replay_seed, args.trials_per_goal,
                                       {s: rs.final_rates(args.results, s, args.seed, agents[s])
                                        for s in systems})
        title = f"{' vs '.join(rs.system_name(s) for s in systems)}: the same contexts"
        scene = agents[systems[0]].scene
    else:
        print(f"{args.system} seed {args.seed}: rerunning the seed to trial {stages[-1]:,} "
              f"(about {stages[-1] * MS_PER_TRIAL / 1e3:.0f} s on one core)")
        target = None if args.split is None else args.split - 1
        run = rs.rerun(args.results, args.system, args.seed, stages[-1], target, keep=tuple(stages))
        trials, header = [], []
        rates = (rs.final_rates(args.results, args.system, args.seed, run["agents"][exp.trials])
                 if run["checked"] else {})
        if args.at is not None or args.split is None:
            trials, header = rs.stages(run, args.system, stages, args.replay_seed,
                                       args.trials_per_goal, rates)
        if args.split is not None:
            more, lines = rs.split(run, args.system, target, stages[-1], args.replay_seed, rates)
            trials, header = trials + more, header + lines
            if args.at is None:
                header.append(rs.checked_words(stages, run))
        title = f"{rs.system_name(args.system)} seed {args.seed}: " + (
            "stages" if args.split is None else "stages and a split" if args.at else "a split")
        scene = run["agents"][stages[-1]].scene
    if not trials:
        refuse("no trial to replay: the agents know no common goal")
    done = write_replay(out, replay_html(trials, scene, header, title), overwrite=args.overwrite)
    print(f"{out}: {len(trials)} trials, {os.path.getsize(out) / 1e6:.1f} MB, {done}")
    return 0


def _final_agent(folder: str, system: str, seed: int):
    """A finished run's final agent: its checkpoint if present (checked against final.json),
    else the seed rerun to the end (checked the same way, nothing written)."""
    ex.refuse_legacy_checkpoint(folder, system, seed)
    if os.path.exists(ex.checkpoint_path(folder, system, seed)):
        return verified_agent(folder, system, seed)
    trials = ex.Experiment.load(folder).trials
    print(f"  no checkpoint (not committed): rerunning the seed, {trials:,} trials, about "
          f"{trials * MS_PER_TRIAL / 1e3:.0f} s on one core; checked against final.json")
    return rs.rerun(folder, system, seed, trials)["agents"][trials]


if __name__ == "__main__":
    sys.exit(run_paper.command_line(main))
