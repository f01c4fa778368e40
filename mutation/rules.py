"""The sixteen rules of docs/robustness.md: make each rule's change, one at a time, run the
test named for it, and put the file back.

    python mutation/rules.py              # every change
    python mutation/rules.py transfer     # the changes whose name contains a word

Each change is one line replaced by another; the line must be in the code exactly once, so a
rule whose code was rewritten fails loudly here and its change is to be written anew. numba's
cache goes to a fresh folder for each change, so that every kernel is compiled from the
changed source. A change its test does not notice prints "passed": that rule has lost its test.
"""
import os
import signal
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# (name, file, the line's text, the changed text, the test that must fail)
CHANGES = [
    ("transfer source: the most competent", "cgrail.py",
     "phi_k, source = candidates[int(self.rng.integers(len(candidates)))]",
     "phi_k, source = max(candidates, key=lambda item: item[1].chi)",
     "test_rule_the_transfer_source_is_drawn_uniformly_not_the_most_competent"),
    ("source learns in its steps", "cgrail.py",
     "attempt = self.act(acting, phi, learn=source is None)",
     "attempt = self.act(acting, phi, learn=True)",
     "test_rule_the_borrowed_source_expert_does_not_learn_in_a_transfer_trial"),
    ("source learns its last step", "cgrail.py",
     "self.learn_last_step(acting, attempt, gm, learn=source is None)",
     "self.learn_last_step(acting, attempt, gm, learn=True)",
     "test_rule_the_borrowed_source_expert_does_not_learn_in_a_transfer_trial"),
    ("transfer updates the source's d", "cgrail.py",
     "trained=source is None)           # and the noise's d",
     "trained=True)",
     "test_rule_a_transfer_trial_leaves_the_source_experts_noise_state_d"),
    ("per-box table keyed by the goal's index", "harness/experiment.py",
     "t = trial.goal.target", "t = trial.goal.index",
     "test_rule_the_final_evaluation_tables_a_goal_by_its_own_targets_boxes"),
    ("held-out trials discover goals", "harness/experiment.py",
     "event = agent.camera_event(attempt)",
     "event = agent.camera_event(attempt); agent.discover_goal(event, attempt.touched)",
     "test_rule_held_out_trials_discover_no_goal"),
    ("detector reads the learning threshold", "cgrail.py",
     "prior_prob > c.competence_threshold", "prior_prob > c.learning_threshold",
     "test_rule_the_detector_compares_prior_prob_with_the_competence_threshold"),
    ("goal selector at the expert's temperature", "cgrail.py",
     "softmax_draw(self.rng, q, self.config.goal_tau)",
     "softmax_draw(self.rng, q, self.config.expert_tau)",
     "test_rule_the_goal_selector_draws_with_the_goal_temperature"),
    ("last step: rates swapped", "cgrail.py",
     "c.gamma, c.lr_critic, c.lr_actor)",
     "c.gamma, c.lr_actor, c.lr_critic)",
     "test_rule_the_last_step_learns_at_the_critic_and_actor_rates"),
    ("last step: V_t = V_{t-1}, not 0", "cgrail.py",
     "trial_reward(c, attempt.touched, gm), 0.0,",
     "trial_reward(c, attempt.touched, gm), attempt.last_step.v,",
     "test_rule_the_last_step_bootstraps_from_a_zero_value"),
    ("noise factor (1 + d)", "actor_critic.py",
     "return noise_sd * (1.0 - d)",
     "return noise_sd * (1.0 + d)",
     "test_rule_the_exploration_noise_is_scaled_by_1_minus_d"),
    ("camera: acting arm drawn at home", "compiled/step_loop.py",
     "_arm_touch_change(objects, camera, present, hit, chain, q_log[t], q, buffers.change)",
     "_arm_touch_change(objects, camera, present, hit, chain, q_log[0], q_log[0], buffers.change)",
     "test_rule_the_step_loop_sees_a_touch_with_the_arm_in_its_last_two_postures"),
    ("contact tested at the new point only", "compiled/world.py",
     "hit = _first_contact(p_prev, points[4], objects.centres,",
     "hit = _first_contact(points[4], points[4], objects.centres,",
     "test_rule_contact_is_swept_from_the_previous_scoop_point"),
    ("GM against any known goal", "cgrail.py",
     "gm = GM(event, goal.goal_map)",
     "gm = int(any(GM(event, k.goal_map) for k in self.known_goals))",
     "test_rule_goal_matching_is_against_the_selected_goal_only"),
    ("expert selector greedy (argmax)", "cgrail.py",
     "arm = self.engine.softmax_draw(self.rng, record.expert_values, self.config.expert_tau)",
     "arm = int(np.argmax(record.expert_values))",
     "test_rule_the_expert_selector_draws_at_its_temperature_not_the_greedy_arm"),
    ("held-out trials learn", "harness/experiment.py",
     "attempt = agent.act(agent.best_expert(goal, phi, rng), phi, learn=False, rng=rng)",
     "attempt = agent.act(agent.best_expert(goal, phi, rng), phi, learn=True, rng=rng)",
     "test_rule_held_out_trials_leave_the_experts_weights_untouched"),
    ("compiled loop: TD error's sign flipped", "compiled/step_loop.py",
     "c.gamma, c.lr_critic, c.lr_actor, actor_w, actor_b,",
     "c.gamma, -c.lr_critic, -c.lr_actor, actor_w, actor_b,",
     "test_rule_the_compiled_loop_learns_each_step_by_the_plain_td_update"),
]


def try_change(name: str, file: str, old: str, new: str, test: str) -> bool:
    """Make the change, run its test, put the file back; whether the test failed."""
    path = os.path.join(ROOT, file)
    with open(path) as f:
        text = f.read()
    if text.count(old) != 1:
        sys.exit(f"{name}: the line is in {file} {text.count(old)} times, not once: "
                 "write this change anew")
    with open(path, "w") as f:
        f.write(text.replace(old, new))
    try:
        env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp())
        result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                 f"tests/test_rules.py::{test}"], cwd=ROOT, env=env,
                                capture_output=True, text=True)
    finally:
        with open(path, "w") as f:
            f.write(text)
    first = next((line for line in result.stdout.splitlines() if line.startswith("E ")), "")
    print(f"{name:45s} {'FAILED' if result.returncode else 'passed'}  {first[:120]}", flush=True)
    return result.returncode != 0


if __name__ == "__main__":
    # stopped (SIGTERM), it still puts the changed file back: try_change's ``finally``
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    words = sys.argv[1:]
    chosen = [c for c in CHANGES if not words or any(w in c[0] for w in words)]
    caught = [try_change(*change) for change in chosen]
    sys.exit(0 if all(caught) else 1)
