"""Figures: the scene (``python -m harness.plots scene --out docs``) and the experiment's results
(``python -m harness.plots results RESULTS_DIR`` rewrites them, with summary.json and comparison.md).

The result figures follow the paper's: Fig. 3 (the four systems' performance on the three
goals, mean over seeds with a bootstrap 95% band), the per-context figures (the paper's Figs. 5, 7 and 9: C-Transfer, Smart C-Bandit, C-GRAIL) for one seed per system
(per combination of goal 1's own boxes: success, the IM signal Q, context discoveries and
transfers), the number of contexts per goal, and the held-out evaluation beside training
performance.
"""
from __future__ import annotations

import argparse
import os
import sys
import textwrap

import numpy as np

import kinematics as kin
from cgrail import SYSTEM_TITLES
from harness import analysis
from harness import reachability
from harness import experiment as ex
from harness.experiment import Experiment, load_run
from scene import MAIN_SCENE, N_OBSTACLES, N_TARGETS, SCENES, TARGET_NAMES, Scene, SceneConfig


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend, imported at the first figure: every
    run_paper.py that draws none (a run's workers, --no-figures, a refused command) starts
    0.4 s sooner."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: str, dpi: int) -> str:
    plt = pyplot()
    if fig.get_layout_engine() is None:           # a figure may bring its own layout
        fig.tight_layout()
    ex.save_atomically(path, lambda f: fig.savefig(f, format="png", dpi=dpi))  # never half
    plt.close(fig)
    return path


def _box_faces(lo, hi):
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [v[i] for i in idx]


def scene_figures(out_dir: str, scene: Scene | None = None, name: str = MAIN_SCENE) -> list[str]:
    """Write the camera frame (all obstacles present) and a 3-D view; return the paths
    (``scene_camera.png``, ``scene_3d.png``; ``scene_<name>_...`` for another scene)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    plt = pyplot()
    scene = scene or Scene()
    prefix = f"scene_{name}"
    os.makedirs(out_dir, exist_ok=True)
    context = np.ones(N_OBSTACLES, dtype=np.uint8)
    arms = kin.both_arms_points(0, scene.home, scene.home)

    frame = scene.render(context, np.array([True, False, False]), arms)
    fig, ax = plt.subplots(figsize=(4.8, 3.9))
    ax.imshow(frame, interpolation="nearest")
    ax.set_title(f"{name} scene, camera 80x60 (all 9 obstacles; left target on)", fontsize=9)
    ax.set_xlabel("column (+y, robot's right)")
    ax.set_ylabel("row (front at the top)")
    camera_path = _save(fig, os.path.join(out_dir, f"{prefix}_camera.png"), dpi=120)

    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False        # drawn in the order given: the labels last, never hidden
    u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
    for t in range(N_TARGETS):
        c, r = scene.target_centres[t], scene.target_radius
        ax.plot_surface(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                        c[2] + r * np.cos(v), color=GOAL_COLOURS[t], alpha=0.8, linewidth=0)
        ax.text(c[0], c[1], c[2] + r + 0.03, f"goal {t + 1} ({TARGET_NAMES[t]})", fontsize=8,
                ha="center", zorder=10, bbox=dict(facecolor="white", alpha=0.8, lw=0, pad=1))
    for k in range(N_OBSTACLES):
        ax.add_collection3d(Poly3DCollection(_box_faces(scene.box_lo[k], scene.box_hi[k]),
                                             facecolor="peru", edgecolor="saddlebrown",
                                             alpha=0.3))
    for points in arms:
        ax.plot(points[:, 0], points[:, 1], points[:, 2], "-o", color="0.15", ms=3, lw=3, zorder=5)
    ax.set_xlabel("x (m, robot faces -x)")
    ax.set_ylabel("y (m)")
    ax.zaxis.set_rotate_label(False)  # upright, not turned with the axis
    ax.set_zlabel("z (m)", rotation=90)
    ax.set_xlim(-0.46, 0.02)
    ax.set_ylim(-0.3, 0.3)
    ax.set_zlim(-0.2, 0.3)
    ax.view_init(elev=30, azim=20)    # from behind the robot: its left on the left, as the camera
    ax.set_title(f"{name} scene from behind the robot: targets, the 9 obstacles, both arms at "
                 "the start posture", fontsize=9)
    view_path = _save(fig, os.path.join(out_dir, f"{prefix}_3d.png"), dpi=110)
    return [camera_path, view_path]


# One palette for the goals, another for the systems: no colour stands for two things (the
# intrinsic-motivation signal is orange, a transfer purple, success in a context blue).
GOAL_COLOURS = ["tab:blue", "tab:green", "tab:red"]
SYSTEM_COLOURS = {"bandit": "tab:gray", "c_transfer": "tab:olive", "smart_c_bandit": "tab:cyan",
                  "c_grail": "tab:brown"}


def results_figures(out: str, exp: Experiment, summary: dict, dest: str | None = None) -> list[str]:
    """All result figures of one experiment folder ``out``, drawn into ``dest`` (default
    ``out``); returns their paths."""
    dest = dest or out
    paths = [performance_figure(dest, summary), contexts_figure(dest, summary),
             held_out_figure(dest, summary)]
    for system in summary["systems"]:
        run = load_run(out, system, exp.seeds[0])
        paths.append(goal1_figure(dest, system, exp.seeds[0], run, exp.trials))
    return paths


def write_outputs(out: str, exp: Experiment, figures: bool = True,
                  dest: str | None = None) -> list[str]:
    """summary.json, comparison.md and (``figures``) every figure of a finished folder
    ``out``, written into ``dest`` (default ``out``); their paths."""
    if dest:
        os.makedirs(dest, exist_ok=True)
    summary, paths = analysis.write_numbers(out, exp, dest)
    return paths + (results_figures(out, exp, summary, dest) if figures else [])


def _system_panels(summary):
    """One panel per system, two columns: (figure, its panels, the systems in order)."""
    plt = pyplot()
    systems = list(summary["systems"])
    cols = 2 if len(systems) > 1 else 1
    rows = int(np.ceil(len(systems) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.6 * rows), squeeze=False,
                             sharey=True)
    return fig, axes, systems


def _finish_panels(axes, systems, ylabel: str) -> None:
    """Each system's panel titled and labelled, the spare panels blank, the legend in the first."""
    for ax, system in zip(axes.flat, systems):
        ax.set_title(SYSTEM_TITLES.get(system, system))
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("trial")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(systems):]:
        ax.axis("off")
    if axes.flat[0].get_legend_handles_labels()[0]:     # nothing drawn: no empty legend
        axes.flat[0].legend(loc="lower right", fontsize=8)


def _suptitle(fig, text: str, fontsize: float) -> None:
    """The figure's title, each line wrapped to the figure's width (about 0.55 em a
    character): one system's panel is 6 inches wide, and a long title was clipped."""
    width = max(20, int(fig.get_figwidth() * 72 / (0.55 * fontsize)))
    fig.suptitle("\n".join(textwrap.fill(line, width) for line in text.split("\n")),
                 fontsize=fontsize)


def _full_from(goal: dict) -> int:
    """Where a goal's training curve starts: its first reading with 50 attempts in every seed
    (before, one early success would read 100%)."""
    return goal.get("performance_full_from", 0)


def performance_figure(out: str, summary: dict) -> str:
    """Fig. 3: performance of each system on the 3 goals (mean over seeds, 95% band)."""
    fig, axes, systems = _system_panels(summary)
    x = analysis.reading_trials(summary["trials"])
    for ax, system in zip(axes.flat, systems):
        for t, name in enumerate(analysis.PAPER_GOAL_NAMES):
            g = summary["systems"][system]["goals"][name]
            k = _full_from(g)
            ax.plot(x[k:], g["performance_mean"][k:], color=GOAL_COLOURS[t], label=name)
            ax.fill_between(x[k:], *(band[k:] for band in g["performance_ci95"]),
                            color=GOAL_COLOURS[t], alpha=0.2)
            blind = (summary.get("ceilings") or [{}] * N_TARGETS)[t].get("context_blind", 1.0)
            if blind < 1.0:            # what one context-blind path can achieve at most
                ax.axhline(blind, color=GOAL_COLOURS[t], ls=":", lw=1)
    _finish_panels(axes, systems, "performance")
    dotted = any(c["context_blind"] < 1.0 for c in summary.get("ceilings") or [])
    _suptitle(fig, f"Performance on the 3 goals (mean of {len(summary['seeds'])} seeds, 95% "
              "bootstrap band)" + ("\ndotted: the context-blind ceiling of the scene (one path "
                                   "for every context)" if dotted else ""), fontsize=10)
    return _save(fig, os.path.join(out, "fig3_performance.png"), dpi=110)


def contexts_figure(out: str, summary: dict) -> str:
    """Number of contexts per goal at the end of the runs (mean over seeds, per-seed dots)."""
    plt = pyplot()
    systems = list(summary["systems"])
    fig, ax = plt.subplots(figsize=(7.5, 4))
    width = 0.8 / N_TARGETS
    for t, name in enumerate(analysis.PAPER_GOAL_NAMES):
        for i, system in enumerate(systems):
            per_seed = summary["systems"][system]["goals"][name]["live_contexts_per_seed"]
            pos = i + (t - 1) * width
            ax.bar(pos, np.mean(per_seed), width, color=GOAL_COLOURS[t],
                   label=name if i == 0 else None)
            ax.plot([pos] * len(per_seed), per_seed, "k.", ms=4,
                    label="one seed" if i == 0 and t == 0 else None)
    ax.set_xticks(range(len(systems)), [SYSTEM_TITLES.get(s, s) for s in systems])
    ax.set_xlabel("system")
    ax.set_ylim(0.8, 1024)            # first: no goal yet (all 0) warned on the log scale
    ax.set_yscale("log", base=2)
    ticks = [2 ** k for k in range(0, 10)]
    ax.set_yticks(ticks, [str(v) for v in ticks])
    ax.set_ylabel("contexts met through the final ucf_g")
    ax.set_title("Contexts per goal at the end (bars: mean over seeds, dots: seeds)\n"
                 "paper, goal 1: C-GRAIL 4, Smart C-Bandit 16, C-Transfer 512", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, os.path.join(out, "contexts_per_goal.png"), dpi=110)


def held_out_figure(out: str, summary: dict) -> str:
    """Held-out evaluation (learning off, random contexts) beside training performance; the
    final agents' evaluation as a point with its 95% interval at the end."""
    return _save(held_out_plot(summary), os.path.join(out, "held_out_evaluation.png"), dpi=110)


def held_out_caption(evaluation: dict, trials: int | None = None) -> str:
    """The held-out figure's title: what the dashed lines and the squares are, or that
    there are none (``--eval-every 0`` said "every 0 trials", and an interval longer than
    the run's ``trials`` "every 1,000 trials" with no evaluation drawn)."""
    every, final = evaluation.get("every", 0), evaluation.get("final_attempts_per_goal", 0)
    periodic = (f"dashed: {evaluation.get('attempts_per_goal', '?')} attempts per goal every "
                f"{every:,} trials")
    if not every:
        periodic = "no periodic evaluation (--eval-every 0)"
    elif trials is not None and every > trials:
        periodic = f"no periodic evaluation (every {every:,} trials, the run {trials:,})"
    parts = [periodic,
             f"square: the final agent, {final:,} attempts per goal, with its 95% interval"
             if final else "no final evaluation (--final-eval-trials 0)"]
    return f"Held-out evaluation ({'; '.join(parts)}) over training performance (faint)"


def held_out_plot(summary: dict):
    """:func:`held_out_figure`'s figure."""
    fig, axes, systems = _system_panels(summary)
    x = analysis.reading_trials(summary["trials"])
    for ax, system in zip(axes.flat, systems):
        held = summary["systems"][system]["held_out"]
        for t, name in enumerate(analysis.PAPER_GOAL_NAMES):
            goal = summary["systems"][system]["goals"][name]
            k = _full_from(goal)
            ax.plot(x[k:], goal["performance_mean"][k:], color=GOAL_COLOURS[t], alpha=0.45, lw=1)
            if held:
                ax.plot(held["trials"], held[name], "o--", ms=3, lw=1, color=GOAL_COLOURS[t],
                        label=name)
            final = goal.get("held_out_final")
            if final:
                end = summary["trials"] * (1.02 + 0.02 * t)
                ax.errorbar([end], [final["mean"]], yerr=[[final["mean"] - final["ci95"][0]],
                                                          [final["ci95"][1] - final["mean"]]],
                            fmt="s", ms=5, color=GOAL_COLOURS[t], capsize=3,
                            label=None if held else name)
    _finish_panels(axes, systems, "success")
    _suptitle(fig, held_out_caption(summary.get("evaluation", {}), summary["trials"]), fontsize=9)
    return fig


Q_COLOUR = "tab:orange"        # the intrinsic-motivation signal, orange as in the paper
SUCCESS_COLOUR = GOAL_COLOURS[0]   # goal 1's colour: the goal these figures show
# Q is an EMA of |Delta C| (at most 1); 0.6 holds every value of the reference runs, and one
# scale for every system lets their figures be compared (a larger value is drawn clipped).
Q_RANGE = (0.0, 0.6)


def thousands(x: float, _pos=None) -> str:
    """A trial count as an axis label: 20000 -> 20k."""
    return f"{x / 1000:g}k" if x else "0"


def goal1_figure(out: str, system: str, seed: int, run: dict, trials: int) -> str:
    """Goal 1 (left target) in one run, as the paper's per-context figures draw it (Fig. 5 C-Transfer, 7 Smart C-Bandit, 9 C-GRAIL): one panel per
    combination of its own three boxes (bits 0-2 of the log's context), each with the
    success of the attempts made in it (the last 50 of them, drawn from the 50th attempt
    on), the features the smart detector added to goal 1's ucf (vertical lines: a context
    discovery splits them all) and the transfers that copied a source expert into it
    (ticks); beneath each, on its own row and one scale for every system, the goal
    selector's intrinsic-motivation signal Q there."""
    plt = pyplot()
    n = analysis.ATTEMPTS_WINDOW
    sel = run["target"] == 0
    trial, gm, q = run["trial"][sel], run["gm"][sel], run["motivation"][sel]
    own = np.array([tuple(int(b) for b in c[:3]) for c in np.asarray(run["context"])[sel]]
                   ).reshape(-1, 3)
    copied = run["transfer_done"][sel]
    added = run["feature_added"][sel]
    fig, axes = plt.subplots(4, 4, figsize=(13, 7.6), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [3, 1.1, 3, 1.1]})
    full = analysis.moving_mean(gm, n)
    for i, combo in enumerate(reachability.combinations()):
        ax, signal = axes[2 * (i // 4), i % 4], axes[2 * (i // 4) + 1, i % 4]
        here = (own == combo).all(axis=1)
        ax.plot(trial[n - 1:], full[n - 1:], color="0.75", lw=0.8)
        ax.plot(trial[here][n - 1:], analysis.moving_mean(gm[here], n)[n - 1:],
                color=SUCCESS_COLOUR, lw=1.2)
        for t, k in zip(trial[added >= 0], added[added >= 0]):
            ax.axvline(t, color="black" if k in analysis.LOCAL else "0.6", ls=":", lw=1.2)
        ax.plot(trial[here & copied], np.full(int((here & copied).sum()), 0.02), "|",
                color="tab:purple", ms=9, mew=1.2)
        signal.plot(trial[here], q[here], color=Q_COLOUR, lw=0.9)
        signal.set_ylim(*Q_RANGE)
        signal.set_title("Q, the goal selector's signal there", fontsize=7, color=Q_COLOUR)
        ax.set_title(f"{reachability.boxes_in_words(combo)} ({int(here.sum()):,} attempts)", fontsize=9)
        ax.set_ylim(0, 1.02)
        for a in (ax, signal):
            a.set_xlim(0, trials)
            a.xaxis.set_major_formatter(plt.FuncFormatter(thousands))  # no labels run together
            a.grid(alpha=0.3)
            a.tick_params(labelsize=7)
        ax.set_ylabel(f"success (last {n})", fontsize=8)
        signal.set_ylabel("Q", fontsize=8, color=Q_COLOUR)
    for ax in axes[3]:
        ax.set_xlabel("trial")
    legend = [plt.Line2D([], [], color=SUCCESS_COLOUR, lw=1.2, label="success in this context"),
              plt.Line2D([], [], color="0.75", lw=0.8, label="success in all contexts"),
              plt.Line2D([], [], color=Q_COLOUR, lw=0.9,
                         label=f"Q, the goal selector's signal ({Q_RANGE[0]:g}-{Q_RANGE[1]:g} for every system)"),
              plt.Line2D([], [], color="black", ls=":", label="feature added: an own box"),
              plt.Line2D([], [], color="0.6", ls=":", label="feature added: another box"),
              plt.Line2D([], [], color="tab:purple", ls="", marker="|", ms=9,
                         label=f"transfer: a source copied here ({int(copied.sum())} in all)")]
    fig.legend(handles=legend, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"{SYSTEM_TITLES.get(system, system)}, seed {seed}: goal 1 (left) in "
                 "each combination of its own three boxes", fontsize=11)
    return _save(fig, os.path.join(out, f"goal1_{system}.png"), dpi=110)


def main(argv=None) -> int:
    """``python -m harness.plots scene [--scene NAME] [--out DIR]``: the scene pictures;
    ``python -m harness.plots results DIR``: rewrite summary.json, comparison.md and the figures of a
    finished results folder."""
    parser = argparse.ArgumentParser(prog="python -m harness.plots", description=main.__doc__)
    parser.add_argument("what", choices=["scene", "results"])
    parser.add_argument("folder", nargs="?", help="with 'results': a folder of run_paper.py")
    parser.add_argument("--scene", choices=sorted(SCENES),
                        help=f"with 'scene': the scene drawn (default {MAIN_SCENE})")
    parser.add_argument("--out", help="where the pictures go (with 'scene', default docs; "
                        "with 'results', default the folder itself)")
    args = parser.parse_args(argv)
    problem = (out_folder_problem(args.out) if args.out else None) or (
        results_problem(args.folder) if args.what == "results" else None)
    if args.what == "results" and not problem and args.scene:
        held = Experiment.load(args.folder).scene
        if args.scene != held:
            problem = (f"--scene {args.scene}: {args.folder} is a run of the {held} scene (its "
                       "experiment.json); 'results' draws the folder's own scene")
    if args.what == "scene" and args.folder:
        problem = f"'scene' takes no folder (got {args.folder}); write --out DIR"
    if problem:
        print(f"harness.plots: error: {problem}", file=sys.stderr)
        return 2
    if args.what == "scene":
        scene = args.scene or MAIN_SCENE
        paths = scene_figures(args.out or "docs", Scene(SceneConfig.preset(scene)), scene)
    else:
        paths = write_outputs(args.folder, Experiment.load(args.folder), dest=args.out)
    for path in paths:
        print(path)
    return 0


def out_folder_problem(out: str) -> str | None:
    """Why the pictures cannot go into the folder ``out`` (None if they can: it is one, or
    can be made)."""
    if os.path.exists(out) and not os.path.isdir(out):
        return f"--out {out} is a file, not a folder"
    parent = os.path.dirname(os.path.abspath(out))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        return f"--out {out}: {parent} is a file, not a folder"
    return None


def results_problem(folder: str | None) -> str | None:
    """Why ``folder`` cannot be reported on (None if it can)."""
    if not folder:
        return "'results' needs a folder written by run_paper.py"
    if not os.path.isdir(folder):
        return f"{folder} is not a folder (a results folder of run_paper.py)"
    if not os.path.exists(ex.experiment_path(folder)):
        return f"{folder} holds no experiment.json"
    try:
        exp = Experiment.load(folder)
    except (OSError, ValueError, KeyError) as exc:
        return f"{ex.experiment_path(folder)} is unreadable ({exc!r})"
    missing = [f"{s}-seed{k}" for s, k in exp.runs() if not ex.run_finished(folder, s, k)]
    if missing:
        return (f"unfinished runs in {folder}: {', '.join(missing)}; run the same "
                "run_paper.py command again to finish them")
    try:
        ex.check_logs_present(folder, exp)     # a fresh clone's committed folder has none
    except ex.ResultsError as exc:
        return str(exc)
    return None


if __name__ == "__main__":
    raise SystemExit(main())
