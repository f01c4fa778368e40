"""Joint-space tools that check the scene's geometry: IK, straight reaches and a planner.

Not part of the agent (it learns by trial and error); used by the tests of the scene's
required properties (tests/test_geometry.py; harness/reachability.py floods the joint space):

1. reachability: :func:`plan_reach`, an RRT in one arm's joint space whose edges are checked
   with the same swept contact test as the step loop, finds a path of the scoop point from
   the home posture that touches the target and nothing else;
2. obstacles matter: :func:`straight_reach`, the joint-space straight line from home to an
   IK solution of the target (the kind of path an expert trained in the empty context
   follows), must hit one of the target's own obstacles when present;
3. other targets' obstacles do not block that straight reach.
"""
from __future__ import annotations

import numpy as np

import kinematics as kin
from compiled import chain as fast   # the many postures of a search: the compiled FK
from compiled import world           # and the compiled contact (the compiled step loop's)
from scene import NO_CONTACT, Scene

EDGE_STEP = 0.02   # rad, resolution at which joint-space edges are checked


def solve_ik(arm: str, point, q_start=None, iters: int = 300, damping: float = 0.02):
    """Damped least squares IK of the scoop point, from ``q_start`` (the default start
    posture, kinematics.HOME_ANGLES, by default).

    Returns (q, residual distance in m); q stays within the joint limits.
    """
    lower, upper = kin.joint_limits(arm)
    q = np.array(kin.HOME_ANGLES if q_start is None else q_start, dtype=float)
    point = np.asarray(point, float)
    eps = 1e-6
    for _ in range(iters):
        nudged = np.repeat(q[None], 4, axis=0)      # q, with joint j moved by eps in row j
        nudged[range(4), range(4)] += eps
        p, *moved = fast.scoop_points(arm, np.vstack([q, nudged]))
        err = point - p
        if np.linalg.norm(err) < 1e-5:
            break
        jac = np.empty((3, 4))
        for j in range(4):
            jac[:, j] = (moved[j] - p) / eps
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping ** 2 * np.eye(3), err)
        q = np.clip(q + np.clip(step, -0.1, 0.1), lower, upper)
    return q, float(np.linalg.norm(point - fast.scoop_point(arm, q)))


def first_edge_contact(scene: Scene, arm: str, q_from, q_to, context) -> tuple[int, float]:
    """First object touched moving linearly in joint space q_from -> q_to.

    Returns (object id or NO_CONTACT, fraction of the edge travelled at the contact).
    """
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    n = max(1, int(np.ceil(np.abs(q_to - q_from).max() / EDGE_STEP)))
    steps = np.arange(1, n + 1, dtype=float)[:, None]
    scoop = fast.scoop_points(arm, np.vstack([q_from, q_from + (q_to - q_from) * steps / n]))
    for i in range(1, n + 1):
        hit = world.contact(scene, scoop[i - 1], scoop[i], context)
        if hit != NO_CONTACT:
            return int(hit), i / n
    return NO_CONTACT, 1.0


def straight_reach(scene: Scene, arm: str, target: int, context):
    """The straight joint-space reach of ``target`` from the scene's start posture: (IK goal
    q, first contact id)."""
    q_goal, _ = solve_ik(arm, scene.target_centres[target], scene.home)
    hit, _ = first_edge_contact(scene, arm, scene.home, q_goal, context)
    return q_goal, hit


def plan_reach(scene: Scene, arm: str, target: int, context, rng: np.random.Generator,
               max_nodes: int = 4000, step: float = 0.15, goal_bias: float = 0.2):
    """RRT from home to a touch of ``target`` avoiding every other object.

    Returns the joint-space path (list of q) or None when ``max_nodes`` are exhausted.
    Goal samples are IK solutions of random points on the target's surface.
    """
    lower, upper = kin.joint_limits(arm)
    nodes = [scene.home.copy()]
    parents = [-1]
    tree = np.empty((max_nodes, 4))        # the nodes as rows, for the nearest-node search
    tree[0] = nodes[0]
    centre, radius = scene.target_centres[target], scene.target_radius
    while len(nodes) < max_nodes:
        if rng.random() < goal_bias:
            direction = rng.normal(size=3)
            sample, _ = solve_ik(arm, centre + 0.5 * radius * direction / np.linalg.norm(direction),
                                 q_start=nodes[rng.integers(len(nodes))], iters=60)
        else:
            sample = lower + rng.random(4) * (upper - lower)
        near = int(np.argmin(np.linalg.norm(tree[:len(nodes)] - sample, axis=1)))
        delta = sample - tree[near]
        dist = np.linalg.norm(delta)
        new = sample if dist <= step else tree[near] + delta * step / dist
        hit, _ = first_edge_contact(scene, arm, tree[near], new, context)
        if hit == target:
            path = [new]
            node = near
            while node >= 0:
                path.append(nodes[node])
                node = parents[node]
            return path[::-1]
        if hit == NO_CONTACT:
            tree[len(nodes)] = new
            nodes.append(new)
            parents.append(near)
    return None


def path_contact(scene: Scene, arm: str, path, context) -> int:
    """First object touched along a joint-space path (polyline), NO_CONTACT if none."""
    for a, b in zip(path[:-1], path[1:]):
        hit, _ = first_edge_contact(scene, arm, a, b, context)
        if hit != NO_CONTACT:
            return hit
    return NO_CONTACT
