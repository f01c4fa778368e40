"""The layout screens of docs/experiments.md, sections 8 and 10: the numbers of their tables.

    python docs/layout_screen.py caps                  # table 8a: where each arm enters a midline target
    python docs/layout_screen.py stack -15,25,65       # 8b: three midline targets, reachability
    python docs/layout_screen.py capacity -15,25,65    # 8b: their single experts (about 1 min)
    python docs/layout_screen.py nobox 0,25,60 0       # 8b: what a no-box expert of a target touches
    python docs/layout_screen.py shared                # 8c: shared parts of a target, off the midline (2-8 min)
    python docs/layout_screen.py usual -0.22,-0.14,0.22  # 8d: where each arm's no-box expert touches
    python docs/layout_screen.py usual centre          # 8f: the same on the sealed centre target
    python docs/layout_screen.py crossing -0.22,-0.14,0.22 -0.3373,0,0.0229  # 8g: what each arm touches
    python docs/layout_screen.py crossing -0.22,-0.14,0.22 -15   # 8g: ... the centre target 15 degrees up
    python docs/layout_screen.py raised -15            # 8g: the layout with the centre target raised
    python docs/layout_screen.py enclosed -0.26,-0.16,0.16 0.05  # 8e: a side target inside three y-slabs
    python docs/layout_screen.py enclosed -0.22,-0.12,0.24 0.045 0.01  # 8e: ... split at +1 cm
    python docs/layout_screen.py home -1.0,0.4,0.6,1.0   # 8h: each arm from scratch, another start posture
    python docs/layout_screen.py pair y 0                # 10: two task-related boxes per target, split in y
    python docs/layout_screen.py pair z 0 -0.005         # 10: ... split in z (the centre target 5 mm low)
    python docs/layout_screen.py pair y 0.015            # 10: ... with a 1.5 cm gap between the two
    python docs/layout_screen.py pair y 0 0 floods       # 10: ... and the flood fill's ceilings (2-3 min)

Screening only: it builds candidate ``SceneConfig`` objects and runs the project's own tools
on them (``reachability.analyse``, ``diagnosis.tested_capacity``, the agent's step loop).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import kinematics as kin  # noqa: E402
from cgrail import Agent, Config  # noqa: E402
from actor_critic import Expert  # noqa: E402
import compiled  # noqa: E402
from harness import diagnosis  # noqa: E402
from harness import reachability  # noqa: E402
from scene import (SEALED_CENTRE_BOXES, SEALED_LEFT_BOXES, SEALED_TARGETS, Scene,  # noqa: E402
                   SceneConfig, mirrored_boxes)

SHOULDERS_MID = np.array([-0.011, 0.0, 0.175])   # midway between the shoulder joints (home)
RADIUS = 0.04
BANDS = ((-0.05, -0.02), (-0.02, 0.02), (0.02, 0.05))   # the centre target's y-bands
PROVEN_CENTRE = 25                                      # the sealed scene's centre, degrees down
AWAY = ((-0.47, -0.35, 0.40), (-0.46, -0.34, 0.41))      # a box out of every arm's way


def grid_points(arm: str) -> np.ndarray:
    return reachability.joint_grid(arm)[2]


def midline_centre(elevation: float, distance: float = 0.36) -> np.ndarray:
    """A point of the midline plane ``distance`` from the shoulders' midpoint, ``elevation``
    degrees below the horizontal (the sealed centre target: 25 degrees, 0.36 m)."""
    a = np.radians(elevation)
    return SHOULDERS_MID + distance * np.array([-np.cos(a), 0.0, -np.sin(a)])


def shell(arm: str, centre, depth: float = 0.01) -> np.ndarray:
    """The arm's grid scoop points in the outer ``depth`` of the sphere, relative to its centre."""
    p = grid_points(arm) - centre
    d = np.linalg.norm(p, axis=1)
    return p[(d < RADIUS) & (d > RADIUS - depth)]


def recipe_boxes(centre, grow: float = 0.01) -> tuple:
    """Three y-bands (as the centre target's) over the bounding box of both arms' reachable
    part of the sphere, grown by ``grow``."""
    cap = np.concatenate([shell(arm, centre, RADIUS) for arm in kin.ARMS])
    lo, hi = cap.min(0) - grow, cap.max(0) + grow
    return tuple(((float(centre[0] + lo[0]), float(centre[1] + y0), float(centre[2] + lo[2])),
                  (float(centre[0] + hi[0]), float(centre[1] + y1), float(centre[2] + hi[2])))
                 for y0, y1 in BANDS)


def stacked_scene(elevations) -> SceneConfig:
    """Three midline targets at these elevations; the proven centre keeps its own boxes."""
    centres = [midline_centre(e) for e in elevations]
    boxes = []
    for e, c in zip(elevations, centres):
        boxes += list(SEALED_CENTRE_BOXES if e == PROVEN_CENTRE else recipe_boxes(c))
    return SceneConfig(target_centres=tuple(tuple(map(float, c)) for c in centres),
                       boxes=tuple(boxes))


def caps() -> None:
    for e in range(-30, 85, 5):
        c = midline_centre(e)
        parts = []
        for arm in kin.ARMS:
            s = shell(arm, c)
            parts.append(f"{arm} -" if not len(s) else
                         f"{arm} {len(s):5d} points, y {s[:, 1].min() * 100:+.1f}..{s[:, 1].max() * 100:+.1f} cm")
        print(f"elevation {e:+3d}  centre ({c[0]:+.3f}, 0, {c[2]:+.3f})  " + "  ".join(parts))


def stack(elevations) -> None:
    stack_report(Scene(stacked_scene(elevations)))


def stack_report(scene: Scene) -> list:
    """Per target, the ceilings and each arm's touches per own-box combination (the other
    boxes present); returns reachability's analyses."""
    analyses = reachability.analyse(scene)
    for a in analyses:
        touches = " ".join("".join(map(str, own)) + ":" + "/".join(
            str(a.floods[(own, 1)][arm].touches[a.target]) for arm in kin.ARMS)
            for own in reachability.combinations())
        print(f"target {a.target + 1} {np.round(scene.target_centres[a.target], 3)}: blind "
              f"{a.ceiling_blind:.3f}, aware {a.ceiling_aware:.4f}, blocked by others "
              f"{a.blocked_by_others}; touches left/right arm: {touches}")
    return analyses


def capacity(elevations, targets=(0, 2), seeds: int = 3) -> None:
    scene = Scene(stacked_scene(elevations))
    for t in targets:
        results = [diagnosis.tested_capacity(scene, t, seed, 1000, 1500) for seed in range(seeds)]
        print(f"## target {t + 1}")
        print("\n".join(diagnosis.tested_capacity_table(results, 1000)))


def nobox(elevations, target: int, attempts: int = 1500) -> None:
    scene = Scene(stacked_scene(elevations))
    empty = reachability.context_of(target, (0, 0, 0), 0)
    for seed in range(2):
        agent = Agent(Config(), np.random.default_rng([seed, 17, target]), scene, compiled.ENGINE)
        for arm in (0, 1):
            o = diagnosis.train_in_context(agent, Expert(arm, -1), target, empty, attempts).outcomes
            for lo in range(0, attempts, 300):
                w = o[lo:lo + 300]
                print(f"seed {seed} {kin.ARMS[arm]} arm, attempts {lo + 1}-{lo + 300}: the target "
                      f"{np.mean(w == 1):.2f}, another target {np.mean(w == 2):.2f}, a box "
                      f"{np.mean(w == -1):.2f}, time-out {np.mean(w == 0):.2f}")


def direction_bins(arm_points, centre) -> set:
    """15-degree bins of the sphere's surface directions the arm's scoop enters."""
    d = arm_points - centre
    n = np.sqrt((d * d).sum(1))
    u = d[(n < RADIUS) & (n > RADIUS - 0.01)]
    u = u / np.linalg.norm(u, axis=1)[:, None]
    theta = np.degrees(np.arccos(np.clip(u[:, 2], -1, 1))) // 15
    phi = np.degrees(np.arctan2(u[:, 1], u[:, 0])) // 15
    return set(zip(theta.astype(int), phi.astype(int)))


def shared() -> None:
    lo, hi = np.array([-0.34, -0.24, 0.04]), np.array([-0.12, -0.04, 0.40])
    pts = {}
    for arm in kin.ARMS:
        p = grid_points(arm)
        pts[arm] = p[np.all((p > lo - 0.05) & (p < hi + 0.05), axis=1)]
    sealed_side = np.array([-0.22, -0.14, 0.22])
    b = [direction_bins(pts[arm], sealed_side) for arm in kin.ARMS]
    print(f"sealed side target: left {len(b[0])}, right {len(b[1])}, both {len(b[0] & b[1])} of 288 bins")
    rows = []
    for x in np.arange(lo[0], hi[0], 0.02):
        for y in np.arange(lo[1], hi[1], 0.02):
            for z in np.arange(lo[2], hi[2], 0.02):
                c = np.array([x, y, z])
                bl, br = (direction_bins(pts[arm], c) for arm in kin.ARMS)
                rows.append((len(bl & br), len(bl - br), len(br - bl), len(bl | br), x, y, z))
    edge = [r for r in rows if 0 < r[3] <= 130]
    print(f"{len(rows)} positions; at the edge of the workspaces (<= 130 bins reachable): "
          f"{len(edge)}, of which both arms share >= 15 bins: {sum(r[0] >= 15 for r in edge)}")
    inside = np.array([-0.26, -0.10, 0.16])         # the example of section 8c
    example = [r for r in rows if np.allclose(r[4:], inside)]
    for r in sorted(rows, key=lambda r: -min(r[:3]))[:5] + example:
        print("both %3d, left only %3d, right only %3d (of %3d) at (%.2f, %.2f, %.2f)" % r)


def side_scene(side, centre=SEALED_TARGETS[1]) -> SceneConfig:
    """A side target at ``side``, its mirror image, and the centre target at ``centre``, every
    box out of the way (the from-scratch measurements below run with every box absent)."""
    return SceneConfig(target_centres=(tuple(map(float, side)), tuple(map(float, centre)),
                                       (float(side[0]), float(-side[1]), float(side[2]))),
                       boxes=(AWAY,) * 9)


def from_scratch(agent: Agent, arm: int, target: int, attempts: int = 800) -> list:
    """A new expert of ``arm`` trained on ``target`` with every box absent, by the agent's own
    rule: the attempts, each with its goal match."""
    expert, empty, out = Expert(arm, -1), np.zeros(9, np.uint8), []
    for _ in range(attempts):
        attempt = agent.act(expert, empty, learn=True)
        gm = int(attempt.touched == target)
        agent.learn_last_step(expert, attempt, gm, learn=True)
        out.append((attempt, gm))
    return out


def usual(centre) -> None:
    """Per arm, a no-box expert trained from scratch on a side target at ``centre`` (the
    sealed centre target kept), or on the sealed scene's centre target itself (``centre``
    None): its first success, its success in the last 200 attempts, where it touches."""
    if centre is None:
        scene, target, centre = Scene(), 1, np.array(SEALED_TARGETS[1])
    else:
        scene, target = Scene(side_scene(centre)), 0
    for seed in range(2):
        agent = Agent(Config(), np.random.default_rng([seed, 3]), scene, compiled.ENGINE)
        for arm in (0, 1):
            attempts = from_scratch(agent, arm, target)
            gms = [gm for _, gm in attempts]
            t = 100 * np.array([kin.scoop_point(kin.ARMS[arm], a.q_trajectory[-1]) - centre
                                for a, gm in attempts[600:] if gm])
            first = gms.index(1) + 1 if 1 in gms else None
            print(f"seed {seed} {kin.ARMS[arm]} arm: first success at attempt {first}, success in "
                  f"the last 200 {np.mean(gms[-200:]):.2f}; touches (cm from the centre) "
                  f"mean {np.round(t.mean(0), 1)}, sd {np.round(t.std(0), 1)}")


def enclosed_scene(centre, half: float = 0.05, split: float = 0.02) -> SceneConfig:
    """Side targets each inside three boxes: y-slabs of the centre target's widths (the
    outer ones to ``half`` from the target's centre, the middle / right split at ``split``),
    from ``half`` before to ``half`` behind it and from ``half`` below it up to its top (a tie
    the camera's painter's order breaks for the target: the whole disc stays in view); the
    sealed centre target kept."""
    c = np.asarray(centre, float)
    top = float(c[2] + RADIUS)
    bands = ((-half, BANDS[0][1]), (BANDS[1][0], split), (split, half))
    side = tuple(((float(c[0] - half), float(c[1] + y0), float(c[2] - half)),
                  (float(c[0] + half), float(c[1] + y1), top)) for y0, y1 in bands)
    return SceneConfig(target_centres=(tuple(map(float, c)), SEALED_TARGETS[1],
                                       (float(c[0]), float(-c[1]), float(c[2]))),
                       boxes=mirrored_boxes(side, SEALED_CENTRE_BOXES))


def enclosed(centre, half: float = 0.05, split: float = 0.02, seeds: int = 3) -> None:
    scene = Scene(enclosed_scene(centre, half, split))
    a = stack_report(scene)[0]
    if a.ceiling_aware > 0.99 and a.ceiling_blind < 0.9:
        results = [diagnosis.tested_capacity(scene, 0, seed, 1000, 1500) for seed in range(seeds)]
        print("\n".join(diagnosis.tested_capacity_table(results, 1000)))


def crossing(side, centre, seeds: int = 2) -> None:
    """What each arm's no-box expert touches, trained from scratch (a fresh agent per arm and
    seed) on a side target at ``side`` with the centre target at ``centre``, and the centre
    target's own arms trained on it: counts over the last 200 of 800 attempts."""
    scene = Scene(side_scene(side, centre))
    for target, name in ((0, "the side target"), (1, "the centre target")):
        for arm in (0, 1):
            for seed in range(seeds):
                agent = Agent(Config(), np.random.default_rng([seed, 3]), scene, compiled.ENGINE)
                last = np.array([a.touched for a, _ in from_scratch(agent, arm, target)[-200:]])
                print(f"{name}, seed {seed}, {kin.ARMS[arm]} arm, last 200: the side target "
                      f"{np.sum(last == 0)}, the centre target {np.sum(last == 1)}, the other "
                      f"side target {np.sum(last == 2)}, time-out {np.sum(last < 0)}")


def raised_scene(elevation: float) -> SceneConfig:
    """The sealed scene with its centre target moved to ``elevation`` on the midline circle
    (negative: above the horizontal), its boxes by 8b's recipe."""
    centre = midline_centre(elevation)
    return SceneConfig(target_centres=(SEALED_TARGETS[0], tuple(map(float, centre)), SEALED_TARGETS[2]),
                       boxes=mirrored_boxes(SEALED_LEFT_BOXES, recipe_boxes(centre)))


def raised(elevation: float) -> None:
    """Reachability of :func:`raised_scene`, and the --set options that run the agent on it."""
    config = raised_scene(elevation)
    stack_report(Scene(config))
    targets = repr(config.target_centres).replace(" ", "")
    boxes = repr(config.boxes).replace(" ", "")
    print("python run_paper.py --systems c_grail,bandit --seeds 5 --trials 20000 --eval-every 0 "
          f"--final-eval-trials 500 --out OUT --set 'scene.target_centres={targets}' "
          f"--set 'scene.boxes={boxes}'")


def home(angles) -> None:
    """Per arm and target of the sealed scene (boxes absent), a no-box expert trained from
    scratch with both arms starting at ``angles`` (shoulder pitch, roll, yaw, elbow; the
    scene's ``home_angles``): success in the last 200 of 800 attempts, first success, and
    what the last 200 touched."""
    scene = Scene(SceneConfig(home_angles=tuple(angles)))
    print("scoop at the start:", {a: np.round(kin.scoop_point(a, scene.home), 3).tolist() for a in kin.ARMS})
    for target in (0, 1):
        for arm in (0, 1):
            cells = []
            for seed in range(2):
                agent = Agent(Config(), np.random.default_rng([seed, 3]), scene, compiled.ENGINE)
                attempts = from_scratch(agent, arm, target)
                gms = [gm for _, gm in attempts]
                last = np.array([a.touched for a, _ in attempts[-200:]])
                first = gms.index(1) + 1 if 1 in gms else None
                others = int(np.sum((last >= 0) & (last < 3) & (last != target)))
                cells.append(f"{np.mean(gms[-200:]):.0%} (first at {first}; another target "
                             f"{others}, time-out {int(np.sum(last < 0))})")
            print(f"target {target + 1}, {kin.ARMS[arm]} arm: " + "; ".join(cells))


# Section 10: two task-related boxes per target (the paper's goal 1: "two task-related
# obstacles ... four different contexts"), the third box near the target on no arm's path.
PAIR_SIDE = (-0.22, -0.19, 0.22)     # the left target: only the left arm reaches it (from behind)
PAIR_CENTRE = SEALED_TARGETS[1]      # both arms reach its front cap
PAIR_THIRD = {"side": ((0.045, -0.02, -0.04), (0.065, 0.02, 0.0)),     # in front of it, low
              "centre": ((-0.075, -0.02, -0.04), (-0.055, 0.02, 0.0))}  # behind it, low


def pair_boxes(centre, arms, axis: int, split: float, gap: float, grow: float = 0.01) -> tuple:
    """The two task-related boxes of a target: the bounding box of the part of the sphere
    that ``arms`` reach (reachability's grid), grown by ``grow``, its top no higher than the
    sphere's (the camera keeps the disc), cut in two across ``axis`` (0 x, 1 y, 2 z) at
    ``split`` from the centre, ``gap`` apart; returned (below the cut, above it)."""
    c = np.asarray(centre, float)
    cap = np.concatenate([shell(arm, c, RADIUS) for arm in arms])
    lo, hi = cap.min(0) - grow, cap.max(0) + grow
    hi[2] = min(hi[2], RADIUS)
    below_hi, above_lo = hi.copy(), lo.copy()
    below_hi[axis], above_lo[axis] = split - gap / 2, split + gap / 2
    box = lambda l, h: (tuple(map(float, c + l)), tuple(map(float, c + h)))  # noqa: E731
    return box(lo, below_hi), box(above_lo, hi)


def pair_scene(axis: int, gap: float = 0.0, centre_split: float = 0.0, p: float = 0.15) -> SceneConfig:
    """Bits left / right: the two task-related boxes (below / above the cut), middle: the third."""
    side_lo, side_hi = pair_boxes(PAIR_SIDE, ["left"], axis, 0.0, gap)
    centre_lo, centre_hi = pair_boxes(PAIR_CENTRE, list(kin.ARMS), axis, centre_split, gap)
    near = lambda c, key: tuple(tuple(map(float, np.asarray(c) + v)) for v in PAIR_THIRD[key])  # noqa: E731
    left = (side_lo, near(PAIR_SIDE, "side"), side_hi)
    if axis == 1:      # the right target's boxes mirror the left's, "left" staying on the robot's left
        boxes = mirrored_boxes(left, (centre_lo, near(PAIR_CENTRE, "centre"), centre_hi))
    else:              # a cut in x or z is its own mirror image: low stays bit 0
        mirror = lambda lo, hi: ((lo[0], -hi[1], lo[2]), (hi[0], -lo[1], hi[2]))  # noqa: E731
        boxes = left + (centre_lo, near(PAIR_CENTRE, "centre"), centre_hi) + tuple(mirror(*b) for b in left)
    right = (PAIR_SIDE[0], -PAIR_SIDE[1], PAIR_SIDE[2])
    return SceneConfig(target_centres=(PAIR_SIDE, PAIR_CENTRE, right), boxes=boxes, obstacle_prob=p)


def context_blind(agent: Agent, scene: Scene, target: int, arm: int, attempts: int,
                  rng: np.random.Generator) -> np.ndarray:
    """One expert trained on ``target`` in contexts drawn at the scene's presence probability
    (the Bandit's situation); per attempt (success, left box present, right box present)."""
    expert, out = Expert(arm, -1), np.empty((attempts, 3), np.int8)
    for i in range(attempts):
        context = scene.sample_context(rng)
        attempt = agent.act(expert, context, learn=True)
        gm = int(attempt.touched == target)
        agent.learn_last_step(expert, attempt, gm, learn=True)
        out[i] = gm, context[3 * target], context[3 * target + 2]
    return out


def pair(axis: str, gap: float = 0.0, centre_split: float = 0.0, floods: bool = False,
         seeds: int = 3, attempts: int = 1000) -> None:
    """Items 1-3 of the screen, per target and arm: the ceilings (``floods``), each context's
    expert as C-GRAIL starts it (the no-box one from scratch, each one-box one and the two-box
    one from a copy of it: the third box present throughout, so that it shows if it is ever in
    the way), its success in its first 200 attempts and its last 200; the context-blind expert's
    success over its last 1,000 of 3,000 attempts, per combination of the two boxes."""
    config = pair_scene("xyz".index(axis), gap, centre_split)
    scene = Scene(config)
    if floods:
        for a in reachability.analyse(scene):
            third_free = all(a.floods[(own, o)][arm].touches[a.target]
                             == a.floods[((own[0], 0, own[2]), o)][arm].touches[a.target]
                             for own in reachability.combinations() for o in (0, 1) for arm in kin.ARMS)
            print(f"target {a.target + 1}: context-blind {a.ceiling_blind:.3f}, context-aware "
                  f"{a.ceiling_aware:.4f}; open with every other box present: "
                  f"{[reachability.combination_name(o) for o in a.open_with]}; the middle box "
                  f"changes no flood: {third_free}")
    print("| target, arm, seed | none | left | right | left + right | context-blind: none, left, right, both |")
    print("|---|---|---|---|---|---|")
    for target in (0, 1):
        for arm in diagnosis.reaching_arms(scene, target):
            for seed in range(seeds):
                agent = Agent(Config(), np.random.default_rng([seed, 17, target]), scene, compiled.ENGINE)
                base = Expert(arm, -1)
                none = diagnosis.train_in_context(agent, base, target,
                                                  reachability.context_of(target, (0, 1, 0), 0), attempts)
                cells = [f"{none.final_success():.0%}"]
                for own in ((1, 1, 0), (0, 1, 1), (1, 1, 1)):
                    t = diagnosis.train_in_context(agent, diagnosis.copy_of(agent, base), target,
                                                   reachability.context_of(target, own, 0), attempts)
                    cells.append(f"{t.success[:200].mean():.0%} -> {t.final_success():.0%}")
                blind = context_blind(agent, scene, target, arm, 3 * attempts,
                                      np.random.default_rng([seed, 6]))[-attempts:]
                by = [blind[(blind[:, 1] == a) & (blind[:, 2] == b), 0].mean()
                      for a, b in ((0, 0), (1, 0), (0, 1), (1, 1))]
                cells.append(f"{blind[:, 0].mean():.0%}: " + ", ".join(f"{v:.0%}" for v in by))
                print(f"| {target + 1}, {kin.ARMS[arm]}, {seed} | " + " | ".join(cells) + " |", flush=True)


def numbers(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


if __name__ == "__main__":
    command, *rest = sys.argv[1:] or ["caps"]
    if command == "caps":
        caps()
    elif command == "stack":
        stack(numbers(rest[0]))
    elif command == "capacity":
        capacity(numbers(rest[0]))
    elif command == "nobox":
        nobox(numbers(rest[0]), int(rest[1]))
    elif command == "shared":
        shared()
    elif command == "usual":
        usual(None if rest[0] == "centre" else np.array(numbers(rest[0])))
    elif command == "crossing":
        centre = numbers(rest[1])          # a position, or an elevation on the midline circle
        crossing(numbers(rest[0]), centre if len(centre) == 3 else midline_centre(centre[0]))
    elif command == "raised":
        raised(float(rest[0]))
    elif command == "enclosed":
        enclosed(numbers(rest[0]), *map(float, rest[1:]))
    elif command == "home":
        home(numbers(rest[0]))
    elif command == "pair":
        pair(rest[0], float(rest[1]) if len(rest) > 1 else 0.0,
             float(rest[2]) if len(rest) > 2 else 0.0, "floods" in rest[3:])
    else:
        sys.exit(f"layout_screen.py: unknown command {command!r} (caps, stack, capacity, nobox, shared, usual, enclosed, crossing, raised, home, pair)")
