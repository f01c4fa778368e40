"""How often the two engines' rounding differences change what a trial does.

The compiled engine reassociates and fuses the expert's 625-term sums (``compiled/
step_loop.py``) and walks the arm's chain in its own order, where the plain model uses numpy
and Pinocchio: the weights, values and postures differ in their last bits. A trial's outcome
(its length, the object touched, the camera's change map) can differ only if a path passes
within such a difference of a surface or a pixel's edge. This command measures how often:
one run of the compiled agent, in which every attempt is also run by the plain engine from
the same expert and the same random state, and the two attempts compared.

    python -m harness.engine_check --system c_grail --trials 10000 --seed 0
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import time

import numpy as np

import actor_critic
import compiled
from cgrail import SYSTEMS, Agent, Config, Engine


@dataclasses.dataclass
class Tally:
    attempts: int = 0
    learning: int = 0
    differing: list = dataclasses.field(default_factory=list)   # (trial, what differed)
    largest_posture_gap: float = 0.0                           # rad, at the trial's end


def paired_engine(agent_of, tally: Tally) -> Engine:
    """The compiled engine, each of whose attempts is also run by the plain one on copies."""

    def run_steps(expert, rbf, scene, phi, q, constants, rng):
        twin, twin_rng = copy.deepcopy(expert), copy.deepcopy(rng)
        attempt = compiled.ENGINE.run_steps(expert, rbf, scene, phi, q.copy(), constants, rng)
        plain = actor_critic.run_steps(twin, rbf, scene, phi, q.copy(), constants, twin_rng)
        tally.attempts += 1
        tally.learning += bool(constants.learn)
        what = [name for name, same in (
            ("steps", plain.steps == attempt.steps), ("touched", plain.touched == attempt.touched),
            ("change", (plain.change is None) == (attempt.change is None) and (
                plain.change is None or np.array_equal(plain.change, attempt.change))),
            ("draws", twin_rng.bit_generator.state == rng.bit_generator.state)) if not same]
        if what:
            tally.differing.append((agent_of().trial, what))
        elif plain.steps == attempt.steps:
            gap = float(np.abs(plain.q_trajectory[-1] - attempt.q_trajectory[-1]).max())
            tally.largest_posture_gap = max(tally.largest_posture_gap, gap)
        return attempt

    return Engine("paired", run_steps, compiled.ENGINE.td_update, compiled.ENGINE.softmax_draw,
                  compiled.ENGINE.mean)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.engine_check",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--system", default="c_grail", choices=SYSTEMS)
    parser.add_argument("--trials", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error(f"--trials must be a positive integer, got {args.trials}")
    if args.seed < 0:
        parser.error(f"--seed must be 0 or more (numpy's seeds are), got {args.seed}")
    tally, holder = Tally(), {}
    agent = Agent(Config.preset(args.system), np.random.default_rng(args.seed),
                  engine=paired_engine(lambda: holder["agent"], tally))
    holder["agent"] = agent
    start = time.perf_counter()
    for _ in range(args.trials):
        agent.run_trial()
    print(f"{args.system}, seed {args.seed}, {args.trials} trials: {tally.attempts} attempts "
          f"({tally.learning} learning), {len(tally.differing)} differing "
          f"{tally.differing[:10]}; largest gap of the final postures {tally.largest_posture_gap:.2e} rad "
          f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
