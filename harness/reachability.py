"""Structural analysis of a scene: in which contexts each target can be reached at all, and
what that leaves to a context-blind and to a context-aware learner.

The paper's premise (section III) is that a skill learnt in one context can fail in
another, so that one expert per goal (the Bandit) is not enough. Whether a scene poses that
problem is a property of its geometry, computed here before any learning:

- **Reachability.** A breadth-first flood fill over a grid of one arm's joint space (the
  joint ranges at ``GRID_STEP`` = 0.05 rad, aligned on the home posture; neighbours one
  step along one joint), each edge checked with the step loop's own swept contact test
  between the scoop points of its two nodes. A target is reachable in a context when some
  edge from the flood of free nodes around home enters it; ``touches`` counts those edges,
  a measure of how wide the opening is, and ``depth`` is the grid path length of the
  shortest of them.
- **Ceilings** at the scene's presence probability p. Presence only removes free space, so
  a path that avoids a set S of boxes when they are present works in every context where
  the boxes it does cross are absent. The best context-blind policy (Bandit's one expert
  per goal) follows one path: its ceiling is the largest ``(1-p)^(3-|S|)`` over the
  combinations S of the target's own boxes in which it is reachable (100% when it is
  reachable with all three present). A context-aware learner can use a different path in
  each context: its ceiling is the probability of the contexts in which the target is
  reachable at all. Both are computed with the other targets' boxes present, which is exact
  when, as the analysis also checks, those never block the target.

``python -m harness.reachability --scene pie`` prints the tables and writes them to
``docs/reachability-<scene>.md``, and stores the scene's ceilings in ``harness/ceilings.json``,
keyed by the scene's settings and the grid step, where every later run of that scene reads
them (:func:`scene_ceilings`; a scene nobody has analysed is computed then). :func:`check_against_planner` compares the flood fill's
verdicts with the RRT of ``harness/planning.py`` (an independent search in continuous joint space).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import sys
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

import kinematics as kin
from compiled import chain as compiled_chain
from compiled.world import _first_contact
from harness import ROOT, planning
from scene import (FIRST_OBSTACLE_ID, MAIN_SCENE, N_OBSTACLES, N_TARGETS, NO_CONTACT, SCENES, SIDES,
                   TARGET_NAMES, Scene, SceneConfig)

GRID_STEP = 0.05        # rad, the flood fill's joint-space resolution (the agent's full-speed step)
# The ceilings of every analysed scene, committed: a run of a named scene reads them there.
KNOWN_CEILINGS = os.path.join(ROOT, "harness", "ceilings.json")   # in the wheel too


# --------------------------------------------------------------------------- the flood fill
@lru_cache(maxsize=4)
def joint_grid(arm: str, step: float = GRID_STEP, home: tuple = kin.HOME) -> tuple:
    """The grid's values per joint (home + k step within the limits; ``home`` the scene's
    start posture), the home node's index, and every node's scoop point, shape (n0 * n1 *
    n2 * n3, 3) in C order."""
    chain = compiled_chain.chain_arrays(kin.check_arm(arm))
    values = []
    for start, lo, hi in zip(home, chain.lower, chain.upper):
        below = np.arange(start, lo - 1e-12, -step)[::-1]
        above = np.arange(start + step, hi + 1e-12, step)
        values.append(np.concatenate([below, above]))
    home_index = tuple(int(np.argmin(np.abs(v - h))) for v, h in zip(values, home))
    points = _grid_points(*values, chain.rotations, chain.translations, chain.axes, chain.tip)
    points.setflags(write=False)
    return tuple(values), home_index, points


@njit(cache=True)
def _grid_points(v0, v1, v2, v3, rotations, translations, axes, tip):
    """The scoop point at every grid node: ``compiled.chain.arm_points_into``'s chain, with each
    joint's partial transform computed once per value of the joints before it."""
    out = np.empty((v0.size * v1.size * v2.size * v3.size, 3))
    rot = np.empty((5, 3, 3))            # rot[k]: orientation after joints 0..k-1
    pos = np.zeros((5, 3))               # pos[k]: origin of joint k (after its placement)
    rot[0] = np.eye(3)
    values = (v0, v1, v2, v3)
    index = np.zeros(4, np.int64)
    i = 0
    level = 0
    while level >= 0:
        if index[level] == values[level].size:   # this level is done: back up one
            index[level] = 0
            level -= 1
            if level >= 0:
                index[level] += 1
            continue
        above = compiled_chain.entries(rot[level])
        offset = compiled_chain.moved(above, translations[level])
        turned = compiled_chain.times(compiled_chain.times(above, compiled_chain.entries(rotations[level])),
                            compiled_chain.rotation_about(axes[level], values[level][index[level]]))
        for r in range(3):
            pos[level + 1, r] = pos[level, r] + offset[r]
            for c in range(3):
                rot[level + 1, r, c] = turned[3 * r + c]
        if level < 3:
            level += 1
            continue
        for r in range(3):
            out[i, r] = pos[4, r] + (rot[4, r, 0] * tip[0] + rot[4, r, 1] * tip[1]
                                     + rot[4, r, 2] * tip[2])
        i += 1
        index[3] += 1
    return out


@njit(cache=True)
def _clearance(p, centres, radius, box_lo, box_hi, present):
    """Distance from point p to the nearest object (target or present box); <= 0 inside."""
    best = np.inf
    for i in range(centres.shape[0]):
        d = math.sqrt((p[0] - centres[i, 0]) ** 2 + (p[1] - centres[i, 1]) ** 2
                      + (p[2] - centres[i, 2]) ** 2) - radius
        best = min(best, d)
    for k in range(box_lo.shape[0]):
        if present[k]:
            out2 = 0.0
            for j in range(3):
                gap = max(box_lo[k, j] - p[j], 0.0, p[j] - box_hi[k, j])
                out2 += gap * gap
            best = min(best, math.sqrt(out2))
    return best


@njit(cache=True)
def _flood(points, dims, start, centres, radius, box_lo, box_hi, present, touches, depth,
           stop_at):
    """Breadth-first flood of the free grid nodes from ``start``; per target, the number of
    edges entering it (``touches``) and the shortest such path in edges (``depth``, -1 if
    none). Stops as soon as target ``stop_at`` is touched, if it is >= 0. Returns the
    number of free nodes reached."""
    n = points.shape[0]
    strides = np.array([dims[1] * dims[2] * dims[3], dims[2] * dims[3], dims[3], 1])
    visited = np.zeros(n, np.uint8)
    dist = np.zeros(n, np.int32)
    queue = np.empty(n, np.int64)
    head, tail = 0, 1
    queue[0] = start
    visited[start] = 1
    while head < tail:
        if stop_at >= 0 and touches[stop_at] > 0:
            break
        node = queue[head]
        head += 1
        p = points[node]
        free_radius = _clearance(p, centres, radius, box_lo, box_hi, present)
        rest = node
        for d in range(4):
            coord = rest // strides[d]
            rest -= coord * strides[d]
            for sign in (-1, 1):
                if not 0 <= coord + sign < dims[d]:
                    continue
                nb = node + sign * strides[d]
                q = points[nb]
                # An edge shorter than the node's clearance stays in free space: the swept
                # test could only answer NO_CONTACT (a shortcut, 5x faster; same result).
                length2 = (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2
                if length2 < free_radius * free_radius:
                    hit = NO_CONTACT
                else:
                    hit = _first_contact(p, q, centres, radius, box_lo, box_hi, present)
                if hit == NO_CONTACT:
                    if not visited[nb]:
                        visited[nb] = 1
                        dist[nb] = dist[node] + 1
                        queue[tail] = nb
                        tail += 1
                elif hit < centres.shape[0]:
                    touches[hit] += 1
                    if depth[hit] < 0 or dist[node] + 1 < depth[hit]:
                        depth[hit] = dist[node] + 1
    return tail


@dataclass(frozen=True)
class Flood:
    """What one flood fill found for one arm in one context."""
    touches: tuple       # per target: grid edges entering it
    depth: tuple         # per target: shortest path in grid edges (-1: unreachable)
    free_nodes: int      # free grid nodes connected to home

    def reachable(self, target: int) -> bool:
        return self.touches[target] > 0


def flood_fill(scene: Scene, arm: str, context, step: float = GRID_STEP,
               stop_at: int = -1) -> Flood:
    """Flood the free joint space of ``arm`` from the scene's start posture in ``context``
    (9 presence bits).

    ``stop_at``: a target whose first touch ends the search (enough to know that it is
    reachable; touches and depths then describe the part flooded so far)."""
    values, home, points = joint_grid(arm, step, tuple(scene.home.tolist()))
    dims = np.array([v.size for v in values])
    start = int(np.ravel_multi_index(home, dims))
    touches = np.zeros(N_TARGETS, np.int64)
    depth = np.full(N_TARGETS, -1, np.int64)
    free = _flood(points, dims, start, scene.target_centres, scene.target_radius, scene.box_lo,
                  scene.box_hi, np.asarray(context, np.uint8), touches, depth, stop_at)
    return Flood(tuple(int(t) for t in touches), tuple(int(d) for d in depth), int(free))


# --------------------------------------------------------------------------- the analysis
def own_boxes(target: int) -> list[int]:
    return [3 * target + side for side in range(len(SIDES))]


def combinations() -> list[tuple]:
    """The 8 combinations of a target's three own boxes, fewest present first."""
    combos = itertools.product((0, 1), repeat=len(SIDES))
    return sorted(combos, key=lambda c: (sum(c), [-b for b in c]))


def present_sides(combo: tuple) -> list[str]:
    """The sides ("left", "middle", "right") of a target's own boxes present in ``combo``."""
    return [SIDES[side] for side, bit in enumerate(combo) if bit]


def combination_name(present: tuple) -> str:
    """A combination of a target's own boxes as a table's column says it: "none", "left",
    "left + middle", ..."""
    return " + ".join(present_sides(present)) or "none"


def boxes_in_words(combo: tuple) -> str:
    """The same combination as a panel or the replay says it: "no box present", "left box
    present", "left and middle boxes present", "all three boxes present"."""
    names = present_sides(combo)
    if not names:
        return "no box present"
    if len(names) == len(combo):
        return "all three boxes present"
    return f"{' and '.join(names)} box{'es' if len(names) > 1 else ''} present"


def context_of(target: int, own: tuple, others: int) -> np.ndarray:
    """9 presence bits: the target's own boxes as given, every other box ``others`` (0/1)."""
    bits = np.full(N_OBSTACLES, others, np.uint8)
    bits[own_boxes(target)] = own
    return bits


@dataclass
class TargetAnalysis:
    target: int
    arm: str                       # the arm that reaches it (the better one if both do)
    floods: dict                   # (own combination, others 0/1) -> {arm: Flood}
    ceiling_blind: float           # best single context-blind path, at presence p
    ceiling_aware: float           # a path in every context where one exists, at presence p
    blocked_by_others: list        # own combinations reachable without the others' boxes only
    other_arm_reaches: bool        # the arm that is not ``arm`` touches it in the empty context
    open_with: list                # own combinations reachable with every other box present


def analyse(scene: Scene, p: float | None = None) -> list[TargetAnalysis]:
    """Reachability of each target in each combination of its own three boxes (the others
    absent, and all present), for both arms, and the ceilings at presence ``p`` (the
    scene's own by default)."""
    p = scene.config.obstacle_prob if p is None else p
    combos = combinations()
    cache: dict = {}

    def flood(arm, bits):
        key = (arm, bits.tobytes())
        if key not in cache:
            cache[key] = flood_fill(scene, arm, bits)
        return cache[key]

    out = []
    for t in range(N_TARGETS):
        floods = {(own, others): {arm: flood(arm, context_of(t, own, others)) for arm in kin.ARMS}
                  for own in combos for others in (0, 1)}
        empty = floods[((0, 0, 0), 0)]
        arm = max(kin.ARMS, key=lambda a: empty[a].touches[t])
        other = kin.ARMS[1 - kin.ARMS.index(arm)]

        def reachable(own, others):
            return any(f.reachable(t) for f in floods[(own, others)].values())

        open_in = [own for own in combos if reachable(own, 1)]
        blind, aware = ceiling_values(open_in, p)
        out.append(TargetAnalysis(
            target=t, arm=arm, floods=floods, ceiling_blind=blind, ceiling_aware=aware,
            blocked_by_others=[combination_name(own) for own in combos
                               if reachable(own, 0) and not reachable(own, 1)],
            other_arm_reaches=empty[other].reachable(t), open_with=open_in))
    return out


def ceilings(scene: Scene, p: float | None = None) -> list[dict]:
    """Per target, the two ceilings of :func:`analyse` at presence ``p``, from the floods
    that they need alone (each own combination with every other box present, both arms)."""
    p = scene.config.obstacle_prob if p is None else p
    out = []
    for t in range(N_TARGETS):
        # The arm on the target's side first: the other one is then rarely flooded.
        arms = kin.ARMS if scene.target_centres[t, 1] <= 0 else kin.ARMS[::-1]
        reachable = [own for own in combinations()
                     if any(flood_fill(scene, arm, context_of(t, own, 1), stop_at=t).reachable(t)
                            for arm in arms)]
        out.append(ceiling_row(t, reachable, p))
    return out


def ceiling_row(target: int, reachable: list[tuple], p: float) -> dict:
    """One target's ceilings as results files keep them, from the own-box combinations in
    which it is reachable (with every other box present)."""
    blind, aware = ceiling_values(reachable, p)
    return {"target": target, "context_blind": blind, "context_aware": aware,
            "reachable_with": ["".join(map(str, own)) for own in reachable]}


# --------------------------------------------------------------------------- the store
def scene_key(config: SceneConfig) -> dict:
    """A scene's settings as JSON stores them (tuples as lists): what a ceiling is keyed by."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def read_known_ceilings(path: str = KNOWN_CEILINGS) -> dict:
    """The committed store: scene name -> {"scene": settings, "grid_step", "ceilings"}."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:          # a copy without the store: compute
        return {}


def known_ceilings(config: SceneConfig, step: float = GRID_STEP,
                   path: str = KNOWN_CEILINGS) -> list[dict] | None:
    """The stored ceilings of the scene with these settings at grid ``step``, or None: a
    scene nobody has analysed (or a named one since changed) is computed afresh. A stored
    scene that differs only in the boxes' presence probability gives the combinations in
    which each target is reachable (the flood fill does not depend on it), and the
    ceilings are worked out from them at this probability."""
    key = scene_key(config)
    for entry in read_known_ceilings(path).values():
        if entry["grid_step"] != step or {**entry["scene"], "obstacle_prob": key["obstacle_prob"]} != key:
            continue
        if entry["scene"] == key:
            return entry["ceilings"]
        return [ceiling_row(row["target"], [tuple(int(b) for b in own)
                                            for own in row["reachable_with"]],
                            config.obstacle_prob) for row in entry["ceilings"]]
    return None


def scene_ceilings(config: SceneConfig, path: str = KNOWN_CEILINGS) -> list[dict]:
    """:func:`ceilings` of the scene, from the store when it holds them (a flood fill of
    every combination takes 10-30 s; the store, milliseconds)."""
    held = known_ceilings(config, GRID_STEP, path)
    return held if held is not None else ceilings(Scene(config))


def remember_ceilings(name: str, config: SceneConfig, found: list[dict],
                      path: str = KNOWN_CEILINGS) -> None:
    """Store (or replace) the ceilings of the named scene: ``harness/reachability.py`` does it."""
    store = read_known_ceilings(path)
    store[name] = {"scene": scene_key(config), "grid_step": GRID_STEP, "ceilings": found}
    with open(path, "w", encoding="utf-8") as f:
        f.write(json.dumps(dict(sorted(store.items())), indent=1) + "\n")


def ceiling_values(reachable: list[tuple], p: float) -> tuple[float, float]:
    """(context-blind, context-aware) ceilings from the own-box combinations in which the
    target is reachable: one path avoiding the largest of them; a path in each of them."""
    k = len(SIDES)
    blind = max(((1 - p) ** (k - sum(own)) for own in reachable), default=0.0)
    aware = sum(p ** sum(own) * (1 - p) ** (k - sum(own)) for own in reachable)
    return blind, aware


def check_against_planner(scene: Scene, analysis: list[TargetAnalysis], rng: np.random.Generator,
                          max_nodes: int = 3000) -> list[dict]:
    """The RRT (planning.plan_reach) in each combination with the other boxes present: where
    it finds a path, the flood fill must say reachable (a disagreement is listed with
    ``agrees`` False); where the flood fill says reachable and the RRT finds nothing within
    ``max_nodes``, that is reported (``rrt`` False) but is no contradiction."""
    rows = []
    for a in analysis:
        for own in combinations():
            context = context_of(a.target, own, 1)
            flood = a.floods[(own, 1)][a.arm].reachable(a.target)
            path = planning.plan_reach(scene, a.arm, a.target, context, rng, max_nodes=max_nodes)
            found = path is not None and planning.path_contact(scene, a.arm, path, context) == a.target
            rows.append({"target": a.target, "own": own, "flood": flood, "rrt": found,
                         "agrees": flood or not found})
    return rows


# --------------------------------------------------------------------------- the report
def report(scene_name: str, scene: Scene, analysis: list[TargetAnalysis],
           planner_rows: list[dict] | None = None) -> str:
    """The analysis as Markdown: one table per target, the ceilings, the planner check."""
    p = scene.config.obstacle_prob
    lines = [f"# Reachability of the {scene_name!r} scene", "",
             f"Flood fill over each arm's joint grid ({GRID_STEP} rad, home-aligned, "
             f"{np.prod([v.size for v in joint_grid('left')[0]]):,} nodes per arm; edges "
             "checked with the step loop's swept contact test of the scoop point). Per "
             "combination of the target's own boxes: the grid edges entering the target "
             "(a measure of the opening's width) and, in brackets, the shortest path to it in "
             "grid steps; `-` = unreachable. Ceilings at the scene's presence probability "
             f"p = {p}: the best single context-blind path (one expert per goal, as the "
             "Bandit) and a context-aware policy (a path in every context that has one). "
             "Written by `python -m harness.reachability --scene " + scene_name + "`.", ""]
    for a in analysis:
        own = own_boxes(a.target)
        lines += [f"## Target {a.target + 1} ({TARGET_NAMES[a.target]}), boxes "
                  + ", ".join(f"{SIDES[i]} = bit {k}" for i, k in enumerate(own)), "",
                  "| own boxes present | " + " | ".join(
                      f"{arm} arm, others absent | {arm} arm, others present" for arm in kin.ARMS)
                  + " |", "|---|" + "---|" * (2 * len(kin.ARMS))]
        for combo in combinations():
            cells = []
            for arm in kin.ARMS:
                for others in (0, 1):
                    f = a.floods[(combo, others)][arm]
                    cells.append(f"{f.touches[a.target]:,} ({f.depth[a.target]})"
                                 if f.reachable(a.target) else "-")
            lines.append(f"| {combination_name(combo)} | " + " | ".join(cells) + " |")
        lines += ["", f"- Reached by the {a.arm} arm; the other arm "
                  + ("also reaches it." if a.other_arm_reaches else "never does (empty context)."),
                  "- Other targets' boxes block it in: "
                  + (", ".join(a.blocked_by_others) if a.blocked_by_others else "no combination") + ".",
                  f"- Ceilings at p = {p}: context-blind **{a.ceiling_blind:.1%}**, "
                  f"context-aware **{a.ceiling_aware:.1%}**.", ""]
    if planner_rows is not None:
        disagree = [r for r in planner_rows if not r["agrees"]]
        missed = [r for r in planner_rows if r["flood"] and not r["rrt"]]
        lines += ["## Check against the RRT", "",
                  f"`planning.plan_reach` (RRT in continuous joint space, 3,000 nodes) in each "
                  f"combination with the other boxes present: {len(planner_rows)} searches, "
                  f"{sum(r['rrt'] for r in planner_rows)} found a path; "
                  f"{len(disagree)} found one where the flood fill says unreachable"
                  + (": " + ", ".join(f"target {r['target'] + 1} {combination_name(r['own'])}"
                                      for r in disagree) if disagree else "")
                  + f"; {len(missed)} found none where the flood fill says reachable"
                  + (" (" + ", ".join(f"target {r['target'] + 1} {combination_name(r['own'])}"
                                      for r in missed) + ")" if missed else "") + ".", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.reachability", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default=MAIN_SCENE, help=f"one of {', '.join(SCENES)}")
    parser.add_argument("--out", default="docs", help="folder for reachability-<scene>.md")
    parser.add_argument("--no-planner", action="store_true", help="skip the RRT check")
    args = parser.parse_args(argv)
    if args.scene not in SCENES:
        print(f"harness.reachability: error: --scene must be one of {', '.join(SCENES)}, "
              f"got {args.scene!r}", file=sys.stderr)
        return 2
    scene = Scene(SceneConfig.preset(args.scene))
    analysis = analyse(scene)
    rows = None if args.no_planner else check_against_planner(scene, analysis,
                                                               np.random.default_rng(0))
    text = report(args.scene, scene, analysis, rows)
    print(text)
    p = scene.config.obstacle_prob
    remember_ceilings(args.scene, scene.config,
                      [ceiling_row(a.target, a.open_with, p) for a in analysis])
    print(f"stored the ceilings of {args.scene!r} in {os.path.relpath(KNOWN_CEILINGS)}")
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"reachability-{args.scene}.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"written: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
