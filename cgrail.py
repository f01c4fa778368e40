"""C-GRAIL: the agent, read line by line against Algorithm 1 of the paper.

Santucci, Montella, da Silva, Baldassarre, "Autonomous learning of multiple,
context-dependent tasks" (section IV and the Appendix). The agent discovers goals from
camera events (GR-M), chooses a goal by competence-improvement intrinsic motivation (goal
selector Pi), detects the contexts that matter for each goal (smart context detector, ucf),
learns one actor-critic expert per (goal, context, arm) and speeds that up by transfer.

``Agent.run_trial`` is Algorithm 1's loop body; each block is a method named in the
paper's terms and each statement is tagged ``# Alg.1 L<n>``. The four compared systems
(section V-B) are presets of one :class:`Config`: ``bandit``, ``c_transfer``,
``smart_c_bandit`` and ``c_grail``.

The agent runs as it reads: plain Python and numpy, its expert's time-step loop in
``actor_critic.py``, the world in ``kinematics.py`` (Pinocchio) and ``scene.py``. The
hot paths can be swapped for compiled ones through one seam, :class:`Engine`: the package
``compiled/`` holds them (``Agent(config, rng, engine=compiled.ENGINE)``), tested equal to
these, per-trial log for log. The experiment's files (logs, checkpoints, held-out trials)
live in ``harness/experiment.py``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import numpy as np

import actor_critic
import checks as check
import kinematics as kin
from actor_critic import Attempt, Expert, StepConstants, noise_scale, rbf_grid
from scene import FIRST_OBSTACLE_ID, N_OBSTACLES, NO_CONTACT, Scene

CONTEXT_DETECTION = ("none", "all", "smart")
MOTIVATION_SIGNALS = ("absolute", "signed")


@dataclass(frozen=True)
class Config:
    """Every number of the agent, with the paper's defaults (Appendix unless noted)."""
    # -- the compared system (section V-B) --
    system: str = "c_grail"
    context_detection: str = "smart"   # ucf_g: "none" (Bandit), "all" 9 bits (C-Transfer), "smart" (SCD)
    transfer: bool = True              # transfer learning between contexts (section IV-B.7)
    # -- goal discovery and goal selector Pi (sections IV-B.2, IV-B.4) --
    max_goals: int = 10                # units of the goal selector ("blank vector")
    goal_tau: float = 0.01             # tau, softmax temperature of Pi
    goal_value_smoothing: float = 0.3  # gamma of the EMA Q(g|phi_g) <- Q + gamma (|Delta C| - Q)
    # -- competence predictor chi and CB-IM Delta C (section IV-B.9) --
    chi_window: int = 20               # chi(g|phi_g) is the success rate of the last 20 tries
                                       # (ours: the paper gives chi no window; PT's length)
    delta_c_window: int = 20           # PT: Delta C compares two windows of PT predictions CP
                                       # (the Appendix's Delta C equation (9))
    motivation_signal: str = "absolute"  # what Q(g|phi_g) averages: |Delta C| or the signed Delta C
                                       # (docs/deviations.md: signed starves goals for good)
    # -- smart context detector (section IV-B.3) --
    competence_threshold: float = 0.4  # prior_prob must exceed it to add f_fail to ucf_g
    detector_proximity_px: float = 11.5  # D, in pixels: f_fail counts only if the hit is within D
                                       # of the goal's position in the camera image (section III:
                                       # "a contacted object in proximity of the target"); about
                                       # 2.5 target radii; math.inf = no proximity rule
    # -- expert selector (section IV-B.5) --
    expert_tau: float = 0.05           # softmax temperature over the arms' experts
    expert_value_smoothing: float = 0.3  # EMA of GM success of each expert
    # -- experts (section IV-B.6) --
    noise_sd: float = 2.0              # sd, Gaussian exploration noise before the EMA
    noise_smoothing: float = 0.08      # EMA smoothing of the noise
    noise_decrease_smoothing: float = 0.0005  # EMA of success giving d, S = sd (1 - d)
    gamma: float = 0.99                # gamma_k, TD discount
    lr_critic: float = 0.02            # eta_c
    lr_actor: float = 0.4              # eta_a
    reward_goal: float = 1.0           # selected goal achieved (GM = 1)
    reward_obstacle: float = -1.0      # an obstacle was hit
    reward_timeout: float = -0.5       # trial ended without any contact
    # -- transfer learning (section IV-B.7) --
    learning_threshold: float = 0.4    # chi(g|phi_g) below it: try transfer
    transfer_threshold: float = 0.7    # a source context needs chi(g|phi_k) above it
    transfer_prob: float = 0.5         # probability of a transfer attempt
    transfer_test: bool = True         # a source is copied only after a test in phi_g: it acts
                                       # transfer_tests times there and achieves the goal in at
                                       # least transfer_threshold of them ("when it can achieve
                                       # the goal", IV-B.7; docs/deviations.md). False: copied
                                       # after its first success, as Algorithm 1 reads
    transfer_tests: int = 5            # trials of a source in the test (ours)
    transfer_noise: bool = True        # a transfer also copies the source's noise state d,
                                       # as a split does (docs/deviations.md)
    inherit_at_split: bool = True      # ours: a new phi_g starts from the experts of its
                                       # parent, the known context of g without the newest
                                       # feature (not the paper's: docs/deviations.md)
    # -- trial (section V-A) --
    max_steps: int = 700               # T, steps per trial

    def __post_init__(self):
        """Every field checked where it is made (docs/robustness.md): a ValueError names the
        field, the value and what is allowed."""
        check.choice("motivation_signal", self.motivation_signal, MOTIVATION_SIGNALS)
        check.choice("context_detection", self.context_detection, CONTEXT_DETECTION)
        for name in ("transfer", "inherit_at_split", "transfer_test", "transfer_noise"):
            check.switch(name, getattr(self, name))
        for name in ("max_goals", "chi_window", "delta_c_window", "max_steps", "transfer_tests"):
            check.whole(name, getattr(self, name))
        for name in ("competence_threshold", "learning_threshold", "transfer_threshold",
                     "transfer_prob", "goal_value_smoothing", "expert_value_smoothing",
                     "noise_smoothing", "noise_decrease_smoothing", "gamma"):
            check.number(name, getattr(self, name), 0.0, 1.0)
        for name in ("goal_tau", "expert_tau"):
            check.number(name, getattr(self, name), 0.0, low_open=True)
        check.number("detector_proximity_px", self.detector_proximity_px, 0.0, low_open=True,
                     infinite="no proximity rule")
        for name in ("noise_sd", "lr_critic", "lr_actor"):
            check.number(name, getattr(self, name), 0.0)
        for name in ("reward_goal", "reward_obstacle", "reward_timeout"):
            check.number(name, getattr(self, name))
        self._check_system()

    def _check_system(self) -> None:
        """The label is the system the two switches of section V-B make (context detection
        and transfer), so that a run never reports one system while it runs another's rules.
        ``inherit_at_split`` (ours, docs/deviations.md) is a variant of any of them."""
        check.choice("system", self.system, tuple(PRESETS))
        wanted = PRESETS[self.system]
        made = system_of(self.context_detection, self.transfer)
        if made != self.system:
            raise ValueError(
                f"system {self.system!r} is context_detection={wanted['context_detection']!r} "
                f"with transfer={wanted['transfer']}, got context_detection="
                f"{self.context_detection!r} with transfer={self.transfer}: "
                + (f"those are the switches of {made!r}, run by that name" if made
                   else "no compared system has these switches"))

    @classmethod
    def preset(cls, system: str, **overrides) -> "Config":
        """One of the four compared systems, optionally with some numbers changed."""
        check.choice("system", system, tuple(PRESETS))
        check.known_fields(cls, overrides)
        return cls(system=system, **{**PRESETS[system], **overrides})


# The four systems of section V-B: one agent, three switches. Context detection and transfer
# make the system (Config checks its label against them); inherit_at_split is ours.
PRESETS = {
    "bandit": dict(context_detection="none", transfer=False, inherit_at_split=False),
    "c_transfer": dict(context_detection="all", transfer=True, inherit_at_split=False),  # no splits
    "smart_c_bandit": dict(context_detection="smart", transfer=False, inherit_at_split=False),
    "c_grail": dict(context_detection="smart", transfer=True, inherit_at_split=True),
}
SYSTEMS = tuple(PRESETS)
SYSTEM_TITLES = {"bandit": "Bandit", "c_transfer": "C-Transfer",
                 "smart_c_bandit": "Smart C-Bandit", "c_grail": "C-GRAIL"}


def system_of(context_detection: str, transfer: bool) -> str | None:
    """The compared system that these two switches make (None: none of the four)."""
    for name, switches in PRESETS.items():
        if (switches["context_detection"], switches["transfer"]) == (context_detection, transfer):
            return name
    return None


# ---------------------------------------------------------------------------------------
# Components, each a small function in the paper's terms
# ---------------------------------------------------------------------------------------

def CM(phi: np.ndarray, ucf: list[int]) -> tuple:
    """Context matching: phi_g, the contextual features phi seen through ucf_g.

    Returns phi restricted to ucf_g as a tuple of (feature index, bit) pairs, so that contexts
    built from different ucf_g of the same goal never collide.
    """
    bits = phi.tolist()
    return tuple([(k, bits[k]) for k in sorted(ucf)])


def normalised_event(change: np.ndarray) -> np.ndarray | None:
    """An event's binary change map with unit norm, or None when nothing changed."""
    n = int(np.count_nonzero(change))
    if n == 0:
        return None
    event = np.zeros(change.shape)
    event[change] = 1.0 / math.sqrt(n)
    return event


def GM(event: np.ndarray | None, goal_map: np.ndarray) -> int:
    """Goal matching: 1 if the event's map overlaps the goal's map, else 0."""
    return int(event is not None and float(np.vdot(event, goal_map)) > 0.0)


def image_centroid(goal_map: np.ndarray) -> tuple[float, float]:
    """Where a goal is in the camera image: the (row, column) centroid of its map's pixels."""
    rows, cols = np.nonzero(goal_map)
    return float(rows.mean()), float(cols.mean())


def is_new_goal(event: np.ndarray, goal_maps: list[np.ndarray]) -> bool:
    """GR-M novelty: the event overlaps (dot product) none of the stored goal maps."""
    return all(float(np.vdot(event, m)) == 0.0 for m in goal_maps)


def chi(outcomes, window: int) -> float:
    """Competence predictor chi(g|phi_g): success rate of the last ``window`` attempts
    (Config.chi_window; ours: the paper gives chi no window).

    Attempts not yet made count as failures (0 before any attempt), so one lucky success
    predicts 1/window, not certainty.
    """
    return float(sum(outcomes)) / window


def mean(values) -> float:
    """The arithmetic mean as numpy computes it (its pairwise sum), of a window of CP."""
    return float(np.mean(values))


def competence_improvement(cp_history, pt: int, mean=mean) -> tuple[float, float, float]:
    """Delta C, the Appendix's CB-IM equation (9): (older mean, recent mean, recent -
    older) of the competence predictions CP in two windows of PT attempts.

    recent = the mean of the last PT predictions, older = the mean of the PT before them;
    with fewer than 2 PT predictions the history is split into two halves (the oldest one
    dropped if odd). The two means are the Appendix's windows, not Algorithm 1's prior_prob
    and posterior_prob (chi before and after one trial). The Appendix prints the windows
    the other way round, which would make motivation negative while competence grows: we
    read that as a typo (docs/design.md).
    """
    n = min(len(cp_history), 2 * pt)
    half = n // 2
    if half == 0:
        return 0.0, 0.0, 0.0
    window = list(cp_history)[-2 * half:]
    older, recent = mean(window[:half]), mean(window[half:])
    return older, recent, recent - older


# The selectors' softmax (the Appendix's softmax equation): the goal selector Pi and the
# expert selector draw with it (Agent.select_goal, Agent.select_expert).

def softmax(values, tau: float) -> np.ndarray:
    """The Appendix's softmax (7) of values / tau, computed stably for any finite
    values and any tau > 0: the largest value is subtracted first (at tau = 0.01, exp(Q / tau)
    overflows), and where values / tau itself overflows (``[1e308, -1e308]``, a tau of
    1e-320) the difference to the largest is divided instead, which gives the limit: the
    largest values share the probability. A ValueError names a value that is not a finite
    real number, an empty list, or a tau that is not a finite number > 0."""
    v = check.real_array("softmax's values", values, (None,), "the selector's values")
    if v.size == 0:
        raise ValueError("softmax's values must hold at least one number, got none")
    check.number("softmax's tau", tau, 0.0, low_open=True)
    return stable_softmax(v, tau)


def stable_softmax(v: np.ndarray, tau: float) -> np.ndarray:
    """:func:`softmax` of checked values: ``exp(z - max z) / sum`` for z = v / tau, or, where
    the largest z overflows, for z = (v - max v) / tau (equal up to rounding where both are
    finite: the first is kept, so that the runs stay the same bits)."""
    with np.errstate(over="ignore"):     # an overflow to -inf is exp's 0, to inf handled
        z = v / tau
        top = z.max()
        if not math.isfinite(top):
            z = (v - v.max()) / tau      # <= 0, the largest at 0: no inf - inf
            top = 0.0
        e = np.exp(z - top)
    return e / e.sum()


def softmax_draw(rng: np.random.Generator, values, tau: float) -> int:
    """An index drawn with the probabilities softmax(values / tau): a selector's choice."""
    p = softmax(values, tau)
    return int(rng.choice(len(p), p=p))


@dataclass
class ContextRecord:
    """Everything C-GRAIL keeps for one (g, phi_g): Q, chi's window, CP, the experts."""
    goal_value: float = 0.0  # Q(g|phi_g), what the goal selector reads: the Appendix's EMA
                             # (equation (8)) of the intrinsic motivation Delta C of (g, phi_g)
                             # (Alg.1 L5), of |Delta C| by default (the log's "motivation")
    outcomes: deque = field(default_factory=deque)           # the last chi_window GM outcomes
    chi: float = 0.0         # chi(g|phi_g) now: the success rate of those attempts
    cp_history: deque = field(default_factory=deque)         # the last 2 PT predictions CP_i
    expert_values: np.ndarray = field(default_factory=lambda: np.zeros(2))
    experts: list = field(default_factory=lambda: [None, None])   # allocated lazily
    source_tests: dict = field(default_factory=dict)   # transfer test: phi_k -> its GM outcomes here

    def add_outcome(self, gm: int, window: int) -> float:
        """Append GM to chi's window of ``window`` attempts (Config.chi_window); returns the
        new chi(g|phi_g)."""
        self.outcomes.append(gm)
        if len(self.outcomes) > window:
            self.outcomes.popleft()
        self.chi = chi(self.outcomes, window)
        return self.chi


@dataclass
class Goal:
    """A discovered goal: its GR-M map, its ucf_g and its known contexts Phi_g."""
    index: int
    goal_map: np.ndarray
    target: int                    # the sphere touched at discovery: for reports only
    centroid: tuple = (0.0, 0.0)   # (row, column) of goal_map's centroid: where the goal is seen
    ucf: list = field(default_factory=list)                  # Alg.1 L3: ucf_g = {}, in order added
    contexts: dict = field(default_factory=dict)             # Alg.1 L4: Phi_g = {}: phi_g -> its
                                                             # record, in the order first met


@dataclass
class TrialRecord:
    """One line of the per-trial log."""
    trial: int
    goal: int                 # selected goal, by the agent's discovery order (0 = the first
                              # discovered); -1 in an exploration trial
    goal_target: int          # the sphere of that goal: 0, 1, 2 = the paper's goal 1 (left),
                              # 2 (centre), 3 (right) (for reports; the agent never reads it)
    context: str              # phi, the 9 contextual features (presence bits), e.g. "010000110"
    phi_g: str                # the selected goal's context phi_g, e.g. "1:1,4:0" ("" = blank)
    arm: str
    expert_id: int
    steps: int
    outcome: str              # "goal", "target:<k>", "obstacle:<k>", "timeout"
    gm: int                   # goal matching of the selected goal
    prior: float              # chi(g|phi_g) before the trial (prior_prob)
    posterior: float          # chi(g|phi_g) after it (posterior_prob)
    delta_c: float            # Delta C from the two CP windows
    transfer_attempted: bool
    transfer_done: bool
    feature_added: int        # obstacle added to ucf_g, -1 if none
    hit_px: float             # an obstacle hit's distance to the goal in the image (px, to
                              # 0.001: its last bits depend on numpy's version), -1 if none
    contexts_created: int     # new (g, phi_g) pairs this trial
    new_goal: int             # goal discovered this trial, -1 if none
    goal_value: float         # Q(g|phi_g) after this trial: what the goal selector reads next
                              # (ContextRecord.goal_value; the log's column "motivation")
    transfer_from: str        # the transfer source's context phi_k ("" if no transfer attempt)


def trial_reward(config: Config, touched: int, goal_matched: bool) -> float:
    """Reward of the step that ends a trial (Appendix): +1 the selected goal achieved (GM),
    -1 an obstacle hit, -0.5 time-out without any contact, 0 otherwise (another target)."""
    if goal_matched:
        return config.reward_goal
    if touched >= FIRST_OBSTACLE_ID:
        return config.reward_obstacle
    if touched == NO_CONTACT:
        return config.reward_timeout
    return 0.0


def parent_context(goal: "Goal", phi_g: tuple) -> ContextRecord | None:
    """The record of the known context of ``goal`` that ``phi_g`` refines: phi_g without the
    newest feature of ucf_g, or without the two newest, ... (None if none). Meant for a
    phi_g not yet recorded (a new context): for a recorded one that lacks the newest
    feature it returns that context's own record."""
    features = dict(phi_g)
    for k in reversed(goal.ucf):
        features.pop(k, None)
        record = goal.contexts.get(tuple(sorted(features.items())))
        if record is not None:
            return record
    return None


@lru_cache(maxsize=None)      # a run's goals meet a few dozen contexts (C-Transfer: up to 512 each)
def phi_to_str(phi_g: tuple) -> str:
    """A goal's context as the log writes it: "1:1,4:0" (feature index: bit)."""
    return ",".join(f"{k}:{b}" for k, b in phi_g)


def bits_to_str(phi: np.ndarray) -> str:
    """The 9 contextual features as the log writes them: "010000110"."""
    return _bits_to_str(np.asarray(phi, dtype=np.uint8).tobytes())


@lru_cache(maxsize=2 ** N_OBSTACLES)
def _bits_to_str(bits: bytes) -> str:
    return "".join(str(b) for b in bits)


# ---------------------------------------------------------------------------------------
# The seam: what runs the hot paths
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Engine:
    """What runs the agent's hot paths, the one seam between the model and its compiled
    engine: the time-step loop of a trial, the last step's TD update, the selectors'
    softmax draw and the mean of a window of CP. :data:`PLAIN` is the model itself;
    ``compiled.ENGINE`` runs the same four fast, tested equal to these
    (tests/test_engines.py: the same per-trial log)."""
    name: str
    run_steps: Callable      # actor_critic.run_steps's arguments, an Attempt back
    td_update: Callable      # actor_critic.td_update's
    softmax_draw: Callable   # softmax_draw's
    mean: Callable           # mean's


PLAIN = Engine("plain", actor_critic.run_steps, actor_critic.td_update, softmax_draw, mean)


class Agent:
    """The C-GRAIL architecture (or one of its three ablations, by ``config``), run by
    ``engine``: :data:`PLAIN`, this module and ``actor_critic.py`` as they read, or
    ``compiled.ENGINE``, the same numbers fast."""

    def __init__(self, config: Config | None = None, rng: np.random.Generator | None = None,
                 scene: Scene | None = None, engine: Engine = PLAIN):
        if config is not None and not isinstance(config, Config):
            raise check.KindError("config must be a cgrail.Config (Config.preset(system, **numbers) "
                                  f"for one of {SYSTEMS}), or None for C-GRAIL's, got {config!r}")
        if not isinstance(rng, np.random.Generator):
            raise check.KindError("rng must be the run's numpy.random.Generator (no global RNG), "
                                  f"got {rng!r}; make it with numpy.random.default_rng(seed)")
        if scene is not None and not isinstance(scene, Scene):
            raise check.KindError("scene must be a scene.Scene (a named one: "
                                  "Scene(SceneConfig.preset('open'))), or None for the main scene, "
                                  f"got {check.brief(scene)}")
        if not isinstance(engine, Engine):
            raise check.KindError(f"engine must be cgrail.PLAIN or compiled.ENGINE, got {engine!r}")
        self.config = Config() if config is None else config
        self.rng = rng
        self.scene = Scene() if scene is None else scene
        self.engine = engine
        self.rbf = [rbf_grid(*kin.joint_limits(arm)) for arm in kin.ARMS]
        self.known_goals: list[Goal] = []                             # Alg.1 L1
        self.trial = 0
        self.n_experts = 0
        # Exploration before any goal is known: each arm's untrained expert and its noise.
        self.explorers = [self._new_expert(arm) for arm in range(2)]

    # ---------------------------------------------------------------- Algorithm 1, L6-L35
    def run_trial(self) -> TrialRecord:
        """One trial of Algorithm 1, its steps in the algorithm's order but for the
        transfer's two lines (tagged ``moved``): L16, the choice of a source, runs after L20
        (once prior_prob is known, at every trial of low competence, as section IV-B.7 has
        it), and L17, the copy, after L31 (once the trial has shown whether the source
        achieves the goal here). Section IV's parts that Algorithm 1 leaves out (exploration
        before the first goal, the expert selector, goal discovery) are marked
        ``not in Alg.1``."""
        self.trial += 1                                               # Alg.1 L6
        phi = self.scene.sample_context(self.rng)                     # Alg.1 L7, L10: the boxes
        if not self.known_goals:                                      # not in Alg.1: no goal
            return self.exploration_trial(phi)                        # not in Alg.1: explore
        phi_g_of, created = self.determine_contexts(phi)              # Alg.1 L11-L15
        g = self.select_goal(phi_g_of)                                # Alg.1 L19
        goal, phi_g = self.known_goals[g], phi_g_of[g]                # Alg.1 L19: (g, phi_g)
        record = goal.contexts[phi_g]                                 # Alg.1 L20: chi's record
        prior_prob = record.chi                                       # Alg.1 L20
        phi_k, source = self.transfer_source(g, phi_g, prior_prob)    # Alg.1 L16, moved: IV-B.7
        acting = source or self.select_expert(record)                 # not in Alg.1: IV-B.5
        attempt = self.act(acting, phi, learn=source is None)         # Alg.1 L21-L24, L26
        event = self.camera_event(attempt)                            # Alg.1 L25: the camera
        gm = GM(event, goal.goal_map)                                 # Alg.1 L25
        self.learn_last_step(acting, attempt, gm, learn=source is None)  # Alg.1 L26: last step
        new_goal = self.discover_goal(event, attempt.touched, gm)     # not in Alg.1: IV-B.2
        added, hit_px = self.smart_context_detector(g, attempt, prior_prob)  # Alg.1 L27-L31
        done = self.transfer(phi_k, source, record, gm)               # Alg.1 L17, moved: IV-B.7
        self.update_expert_selector(record, acting, gm,               # not in Alg.1: IV-B.5
                                    trained=source is None)           # and the noise's d
        posterior_prob, delta_c = self.update_competence(g, phi_g, gm)  # Alg.1 L33-L35
        return TrialRecord(                                           # not in Alg.1: the log
            trial=self.trial, goal=g, goal_target=goal.target, context=bits_to_str(phi),
            phi_g=phi_to_str(phi_g), arm=kin.ARMS[acting.arm], expert_id=acting.expert_id,
            steps=attempt.steps, outcome=attempt.label(gm), gm=gm, prior=prior_prob,
            posterior=posterior_prob, delta_c=delta_c, transfer_attempted=source is not None,
            transfer_done=done, feature_added=added, hit_px=round(hit_px, 3),
            contexts_created=created, new_goal=new_goal, goal_value=record.goal_value,
            transfer_from=phi_to_str(phi_k) if source is not None else "")

    # ---------------------------------------------------------------- blocks of Algorithm 1
    def determine_contexts(self, phi: np.ndarray) -> tuple[list[tuple], int]:
        """Each known goal's context phi_g = CM(phi, ucf_g), a new one with a new record.
        Returns (phi_g of each known goal, in goal order; the number of new contexts)."""
        phi_g_of, created = [], 0
        for goal in self.known_goals:                                 # Alg.1 L11
            phi_g = CM(phi, goal.ucf)                                 # Alg.1 L12
            if phi_g not in goal.contexts:                            # Alg.1 L13
                goal.contexts[phi_g] = self.new_context(goal, phi_g)  # Alg.1 L14-L15
                created += 1
            phi_g_of.append(phi_g)
        return phi_g_of, created

    def new_context(self, goal: "Goal", phi_g: tuple) -> ContextRecord:
        """A new (g, phi_g): its record, and its policies: new ones (allocated when first
        used), or, after a split, copies of its parent context's experts.

        The parent, our choice (the paper says nothing of how a new context's policy
        starts), is the known context of g seen without the newest feature of ucf_g
        (without the next newest if that one was never met, and so on). The copy takes each arm's actor, critic and
        noise state d, and the expert selector's values; chi, CP and Q start empty, so the
        new context's competence is measured afresh. It is what removes the drop in
        performance at a split (docs/deviations.md: Algorithm 1 L16-L17 read literally,
        a copy of a policy already above the transfer threshold, almost never fires then).
        """
        record = ContextRecord()                                      # Alg.1 L14
        parent = parent_context(goal, phi_g) if self.config.inherit_at_split else None
        # Not in Alg.1: ours, the parent copy (section III's "the context most similar" is
        # the detector's gate, not a start); L16-L17 read literally copy only a policy already
        # above the transfer threshold, which a context just split off almost never has.
        if parent is not None:
            record.expert_values[:] = parent.expert_values
            for arm, source in enumerate(parent.experts):
                if source is not None:
                    record.experts[arm] = self._new_expert(arm)
                    record.experts[arm].copy_policy_from(source, with_noise=True)
        return record                                                 # Alg.1 L15: else, lazily

    def select_goal(self, phi_g_of: list[tuple]) -> int:
        """Goal selector Pi: softmax (tau) over the known goals' Q(g|phi_g), each goal in
        its current context."""
        q = [goal.contexts[phi_g].goal_value for goal, phi_g in zip(self.known_goals, phi_g_of)]
        return self.engine.softmax_draw(self.rng, q, self.config.goal_tau)  # Alg.1 L19

    def transfer_source(self, g: int, phi_g: tuple,
                        prior_prob: float) -> tuple[tuple | None, Expert | None]:
        """Transfer, first half (Alg.1 L16, moved): pick a competent expert of the same goal
        in another context. Algorithm 1 does it once, when a context is created; section
        IV-B.7 describes it at every trial in which the goal's competence is low, which is
        where it runs here (docs/design.md).

        If chi(g|phi_g) < learning threshold and some other live context phi_k of g (one seen
        through the current ucf_g: a superseded context's record is frozen) has chi(g|phi_k)
        > transfer threshold, then with the transfer probability one such context is drawn
        uniformly and its best expert (expert selector value) acts. With the transfer test,
        only the candidates not yet tested transfer_tests times in phi_g are drawn.
        Returns (the source context phi_k, its expert), or (None, None).
        """
        c = self.config
        if not c.transfer or prior_prob >= c.learning_threshold:
            return None, None
        goal = self.known_goals[g]
        tests = goal.contexts[phi_g].source_tests
        live = set(goal.ucf)
        candidates = [(phi_k, rec) for phi_k, rec in goal.contexts.items()    # Phi_g's order
                      if rec.chi > c.transfer_threshold and phi_k != phi_g
                      and {k for k, _ in phi_k} == live
                      and not (c.transfer_test and len(tests.get(phi_k, ())) >= c.transfer_tests)]
        if not candidates or self.rng.random() >= c.transfer_prob:    # Alg.1 L16: "with a
            return None, None                                         # certain probability"
        phi_k, source = candidates[int(self.rng.integers(len(candidates)))]  # Alg.1 L16: at
                                                                      # random among the competent
        expert = source.experts[int(np.argmax(source.expert_values))]
        return (phi_k, expert) if expert is not None else (None, None)

    def select_expert(self, record: ContextRecord) -> Expert:
        """Expert selector: softmax (tau) over the arms' success EMAs for (g, phi_g)."""
        arm = self.engine.softmax_draw(self.rng, record.expert_values, self.config.expert_tau)
        return self._expert_of(record, arm)

    def act(self, expert: Expert, phi: np.ndarray, learn: bool,
            rng: np.random.Generator | None = None) -> Attempt:
        """The time-step loop (Alg.1 L21-L26) for ``expert``'s arm (``actor_critic.run_steps``,
        or the engine's); it learns from every step but the last, whose reward waits for goal
        matching (:meth:`learn_last_step`).

        The noise is drawn inside the loop from ``rng`` (the run's by default), n_steps x 4
        draws whatever the trial's length.
        """
        q = self.scene.home.copy()                                    # Alg.1 L7: arms at home
        return self.engine.run_steps(expert, self.rbf[expert.arm], self.scene, phi, q,
                                     self.step_constants(expert, learn), rng or self.rng)

    def step_constants(self, expert: Expert, learn: bool) -> StepConstants:
        """The numbers of ``expert``'s trial: its length, the noise's scale S = sd (1 - d)
        and smoothing, the arm's speed, TD(0)'s rates, learning on or off."""
        c = self.config
        return StepConstants(c.max_steps, noise_scale(c.noise_sd, expert.noise_decrease),
                             c.noise_smoothing, kin.MAX_JOINT_SPEED, kin.DT, c.gamma,
                             c.lr_critic, c.lr_actor, learn)

    def camera_event(self, attempt: Attempt) -> np.ndarray | None:
        """The event of the trial's last step: what the camera saw change, as a normalised
        map; None unless a target was touched, as only that switches something on (the
        step loop hands the change map of a touch back in the Attempt)."""
        return None if attempt.change is None else normalised_event(attempt.change)

    def learn_last_step(self, expert: Expert, attempt: Attempt, gm: int, learn: bool) -> None:
        """The final transition's TD update, once GM has given its reward (V_t = 0)."""
        if not learn:
            return
        c = self.config
        self.engine.td_update(expert, attempt.last_step,
                              trial_reward(c, attempt.touched, gm), 0.0,          # Alg.1 L26
                              c.gamma, c.lr_critic, c.lr_actor)

    def discover_goal(self, event: np.ndarray | None, touched: int, gm: int = 0) -> int:
        """GR-M: a novel event becomes a goal bound to the first free selector unit, with
        an empty ucf_g (C-Transfer: all 9 features) and no known context (Goal's fields).
        An event that matched the pursued goal (``gm`` = 1) overlaps that goal's map, so it
        is not novel without comparing the maps. Returns the new goal's index, or -1."""
        if event is None or gm or len(self.known_goals) >= self.config.max_goals:
            return -1
        if not is_new_goal(event, [goal.goal_map for goal in self.known_goals]):
            return -1
        ucf = list(range(N_OBSTACLES)) if self.config.context_detection == "all" else []
        self.known_goals.append(Goal(index=len(self.known_goals), goal_map=event,  # Alg.1 L2-L4
                                     target=touched, centroid=image_centroid(event), ucf=ucf))
        return len(self.known_goals) - 1

    def smart_context_detector(self, g: int, attempt: Attempt,
                               prior_prob: float) -> tuple[int, float]:
        """SCD: an obstacle hit while competent, near the goal, adds that obstacle to ucf_g.

        Only the obstacle at the scoop's position when the trial failed is considered (the
        law of parsimony of section IV-B.3), and only if that position, projected into the
        camera image by the camera model (the camera does not see the hit), lies within D
        pixels of where goal g is seen (section III: "a contacted object in
        proximity of the target"; a missed reach that wanders into another target's
        obstacles is not this goal's context). Returns (feature added or -1, the hit's
        distance to the goal in pixels or -1 when no obstacle was hit).
        """
        c = self.config
        if attempt.touched < FIRST_OBSTACLE_ID:
            return -1, -1.0
        goal = self.known_goals[g]
        hit_px = self.scene.image_distance(attempt.scoop, goal.centroid)  # not in Alg.1: below
        if (c.context_detection == "smart" and attempt.steps < c.max_steps           # Alg.1 L27
                and prior_prob > c.competence_threshold
                and hit_px <= c.detector_proximity_px):       # not in Alg.1: III's proximity
            f_fail = attempt.touched - FIRST_OBSTACLE_ID              # Alg.1 L28-L29
            if f_fail not in goal.ucf:                                # Alg.1 L30
                goal.ucf.append(f_fail)                               # Alg.1 L31
                return f_fail, hit_px
        return -1, hit_px

    def transfer(self, phi_k: tuple | None, source: Expert | None,
                 record: ContextRecord, gm: int) -> bool:
        """Transfer, second half (Alg.1 L17, moved): copy the source into phi_g once it has shown
        it can achieve the goal there: after its first success, or, with the transfer test, once its
        transfer_tests trials in phi_g succeeded at least transfer_threshold of the time."""
        if source is None:
            return False
        c = self.config
        if c.transfer_test:
            tests = record.source_tests.setdefault(phi_k, [])
            tests.append(gm)
            if len(tests) < c.transfer_tests or sum(tests) < c.transfer_threshold * len(tests):
                return False
        elif not gm:
            return False
        target = self._expert_of(record, source.arm)
        target.copy_policy_from(source, with_noise=c.transfer_noise)  # Alg.1 L17
        return True

    def update_expert_selector(self, record: ContextRecord, acting: Expert, gm: int,
                               trained: bool) -> None:
        """EMA of GM for the arm that acted; the expert's d (noise) if it was the learner."""
        c = self.config
        v = record.expert_values
        v[acting.arm] += c.expert_value_smoothing * (gm - v[acting.arm])
        if trained:
            acting.noise_decrease += c.noise_decrease_smoothing * (gm - acting.noise_decrease)

    def update_competence(self, g: int, phi_g: tuple, gm: int) -> tuple[float, float]:
        """chi from GM, posterior_prob, Delta C, and the goal selector's Q(g|phi_g).

        Algorithm 1 L35 sets Delta C to posterior_prob - prior_prob, one trial's change of
        chi; here Delta C is the Appendix's CB-IM equation (9), the change between two
        windows of CP predictions, and Q follows it by the Appendix's EMA (8;
        docs/design.md)."""
        c = self.config
        record = self.known_goals[g].contexts[phi_g]
        posterior_prob = record.add_outcome(gm, c.chi_window)         # Alg.1 L33, L34
        record.cp_history.append(posterior_prob)
        if len(record.cp_history) > 2 * c.delta_c_window:
            record.cp_history.popleft()
        _, _, delta_c = competence_improvement(record.cp_history, c.delta_c_window,  # Alg.1 L35
                                               self.engine.mean)
        # Alg.1 L35 departs: Delta C is the Appendix's change between two windows of CP
        # (equation (9), its window order read reversed: docs/design.md), not posterior_prob -
        # prior_prob. Not in Alg.1: Q(g|phi_g) follows by the Appendix's EMA (8), of
        # |Delta C| by default (motivation_signal, docs/deviations.md).
        signal = abs(delta_c) if c.motivation_signal == "absolute" else delta_c
        record.goal_value += c.goal_value_smoothing * (signal - record.goal_value)
        return posterior_prob, delta_c

    def exploration_trial(self, phi: np.ndarray) -> TrialRecord:
        """No goal known yet: a random arm's untrained expert explores with its noise."""
        expert = self.explorers[int(self.rng.integers(2))]
        attempt = self.act(expert, phi, learn=False)
        new_goal = self.discover_goal(self.camera_event(attempt), attempt.touched)
        return TrialRecord(
            trial=self.trial, goal=-1, goal_target=-1, context=bits_to_str(phi), phi_g="",
            arm=kin.ARMS[expert.arm], expert_id=expert.expert_id, steps=attempt.steps,
            outcome=attempt.label(0), gm=0, prior=0.0, posterior=0.0, delta_c=0.0,
            transfer_attempted=False, transfer_done=False, feature_added=-1, hit_px=-1.0,
            contexts_created=0, new_goal=new_goal, goal_value=0.0, transfer_from="")

    # ---------------------------------------------------------------- for tests and replays
    def best_expert(self, goal: "Goal", phi: np.ndarray, rng: np.random.Generator) -> Expert:
        """The expert the selector values most for ``goal`` in its context seen through phi;
        an untrained one (not stored) where that context was never met."""
        record = goal.contexts.get(CM(phi, goal.ucf))
        if record is not None:
            expert = record.experts[int(np.argmax(record.expert_values))]
            if expert is not None:
                return expert
        return Expert(int(rng.integers(2)), -1)

    # ---------------------------------------------------------------- helpers
    def _new_expert(self, arm: int) -> Expert:
        self.n_experts += 1
        return Expert(arm, self.n_experts - 1)

    def _expert_of(self, record: ContextRecord, arm: int) -> Expert:
        if record.experts[arm] is None:
            record.experts[arm] = self._new_expert(arm)
        return record.experts[arm]
