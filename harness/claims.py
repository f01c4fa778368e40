"""The claims tables of the docs, written from the committed results folders, never typed.

``python -m harness.claims`` rewrites each block between ``<!-- generated: NAME ... -->``
and ``<!-- end: NAME -->`` in README.md and docs/results.md, and the comparison.md of each
folder below, from their summary.json and measures.json alone; ``--check`` writes nothing
and exits 1 naming each file that differs from what the folders give (a test runs it);
``--measure DIR`` writes DIR/measures.json from DIR's logs (a committed folder's after
``run_paper.py --regenerate DIR``). The run times the docs quote are blocks too, each a
record of docs/timings.json that :mod:`harness.timing` wrote when it measured it.

The main results are named once, by :data:`MAIN`: ``results/<MAIN>`` (the four systems,
seeds 0-9), ``results/<MAIN>-paper-text`` (C-GRAIL with our three additions off) and
``results/<MAIN>-seeds10-19`` (C-GRAIL and the Bandit on seeds never used for tuning).
Point it at another scene's runs, made into those three folders, and run
``python -m harness.claims``.
"""
from __future__ import annotations

import argparse
import os
import re
import sys

import numpy as np

from cgrail import SYSTEM_TITLES
from harness import ROOT
from harness import analysis as an
from harness import experiment as ex
from harness import plots
from harness import reading_path as rp
from harness import timing
from scene import N_TARGETS

MAIN = "sealed"                 # results/<MAIN>: the README's main results
OPEN = "open"                   # results/<OPEN>: where one path serves every context
UNSEEN_SUFFIX = "-seeds10-19"   # the same protocol on seeds never used for tuning
PAPER_TRANSFER_SUFFIX = "-paper-transfer"   # C-Transfer with the paper's transfer (ours off)
PAPER_TRANSFER_SWITCHES = ("transfer_test", "transfer_noise")
DOCS = ("README.md", os.path.join("docs", "results.md"), os.path.join("docs", "design.md"))
BLOCK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) [^>]*-->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)",
                   re.DOTALL)


def folder(name: str) -> str:
    return os.path.join(ROOT, "results", name)


def folders() -> dict:
    """The results folders the docs' blocks read, by role."""
    return {"main": folder(MAIN), "paper_text": folder(MAIN + an.PAPER_TEXT_SUFFIX),
            "unseen": folder(MAIN + UNSEEN_SUFFIX),
            "paper_transfer": folder(MAIN + PAPER_TRANSFER_SUFFIX), "open": folder(OPEN)}


def link(path: str, prefix: str) -> str:
    rel = os.path.relpath(path, ROOT)
    return f"[`{rel}`]({prefix}{rel})"


def pct(x, digits=1) -> str:
    return f"{x * 100:.{digits}f}"


def goal_row(numbers: dict, system: str) -> dict:
    """Per goal: held-out mean and interval, training (windowed), attempts share, trials
    to 95% (the mean curve stays there / at 95% of its final level), per-seed values."""
    s, m = numbers["summary"], numbers["measures"]
    cells = []
    for t, name in enumerate(an.PAPER_GOAL_NAMES):
        g = s["systems"][system]["goals"][name]
        cells.append({"held": g["held_out_final"], "training": g["final_performance"],
                      "attempts": an.attempt_share(m, system, name),
                      "to95": an.trials_to_95(s, system, t),
                      "transfers": float(np.mean(g["transfers_per_seed"]))})
    return cells


def triple(values, digits=0) -> str:
    return " / ".join(pct(v, digits) for v in values) + "%"


def readme_table(n: dict) -> list[str]:
    """The README's table: the main run's four systems and the two companion runs."""
    lines = ["| goal 1 (left) / 2 (centre) / 3 (right) | training | training, attempts | held-out |",
             "|---|---|---|---|"]

    def row(label, numbers, system):
        cells = goal_row(numbers, system)
        att = [c["attempts"] for c in cells]
        lines.append(f"| {label} | {triple([c['training'] for c in cells])} | "
                     + (triple(att, 1) if None not in att else "-") + " | "
                     + triple([c["held"]["mean"] for c in cells], 1) + " |")
    main = n["main"]
    for system in an.SYSTEM_ORDER[::-1]:
        if system in main["summary"]["systems"]:
            row(SYSTEM_TITLES[system], main, system)
    if n["paper_text"]:
        row(f"C-GRAIL, {' / '.join(f'`{s}`' for s in an.PAPER_TEXT_SWITCHES)} off "
            f"({link(n['paper_text']['folder'], '')})", n["paper_text"], "c_grail")
    if n["paper_transfer"]:
        row(f"C-Transfer, {' / '.join(f'`{s}`' for s in PAPER_TRANSFER_SWITCHES)} off: the paper's "
            f"transfer ({link(n['paper_transfer']['folder'], '')})", n["paper_transfer"], "c_transfer")
    if n["unseen"]:
        seeds = n["unseen"]["summary"]["seeds"]
        for system in ("bandit", "c_grail"):
            row(f"{SYSTEM_TITLES[system]}, seeds {seeds[0]}-{seeds[-1]}, never used for tuning "
                f"({link(n['unseen']['folder'], '')})", n["unseen"], system)
    return lines


def verdicts_table(n: dict) -> list[str]:
    """C-GRAIL against each system, per goal and measure, with each interval."""
    lines = ["| C-GRAIL against | measure | " + " | ".join(an.PAPER_GOAL_NAMES) + " |",
             "|---|---|---|---|---|"]

    def rows(label, numbers, other, other_numbers=None, system="c_grail"):
        s = numbers["summary"]
        v = an.goal_verdicts(s, system, other, other_numbers["summary"] if other_numbers else None)
        for measure, cs in v.items():
            lines.append(f"| {label} | {measure} | " + " | ".join(
                f"{c['word']} ({an.interval_points(c)})" for c in cs) + " |")
    main = n["main"]
    for other in ("bandit", "smart_c_bandit", "c_transfer"):
        if other in main["summary"]["systems"]:
            note = " (keeps `transfer_test`, `transfer_noise` on)" if other == "c_transfer" else ""
            rows(SYSTEM_TITLES[other] + note, main, other)
    if n["paper_transfer"]:
        rows("C-Transfer with the paper's transfer (`transfer_test`, `transfer_noise` off)", main,
             "c_transfer", n["paper_transfer"])
    if n["unseen"]:
        seeds = n["unseen"]["summary"]["seeds"]
        rows(f"the Bandit, both on seeds {seeds[0]}-{seeds[-1]}", n["unseen"], "bandit")
    if n["paper_text"]:
        merged = {"summary": {**main["summary"], "systems": {
            **main["summary"]["systems"],
            "paper_text": n["paper_text"]["summary"]["systems"]["c_grail"]}}}
        for other in ("bandit", "smart_c_bandit"):
            rows(f"{SYSTEM_TITLES[other]} (*C-GRAIL with our three additions off*)", merged, other,
                 system="paper_text")
    return lines


def goals_by_word(cs: list) -> str:
    """"above on goals 2, 3; level on goal 1" from one measure's :func:`analysis.compare`s."""
    parts = []
    for word in ("above", "level", "below"):
        goals = [str(t + 1) for t, c in enumerate(cs) if c["word"] == word]
        if goals:
            parts.append(f"{word} on goal{'s' if len(goals) > 1 else ''} {', '.join(goals)}")
    return "; ".join(parts)


def verdict_sentences(n: dict) -> list[str]:
    """The verdicts of the main run in words, one line per other system."""
    s = n["main"]["summary"]
    lines = []
    for other in ("bandit", "smart_c_bandit", "c_transfer"):
        if other in s["systems"] and "c_grail" in s["systems"]:
            v = an.goal_verdicts(s, "c_grail", other)
            lines.append(f"- C-GRAIL against {SYSTEM_TITLES[other]}: "
                         + "; ".join(f"{m}, {goals_by_word(cs)}" for m, cs in v.items()) + ".")
    return lines


def unseen_against_tuning(n: dict) -> list[str]:
    """Each system of the unseen seeds against itself on the tuning seeds (results/<MAIN>)."""
    if not n["unseen"]:
        return []
    seeds = n["unseen"]["summary"]["seeds"]
    lines = []
    for system in n["unseen"]["summary"]["systems"]:
        v = an.goal_verdicts(n["unseen"]["summary"], system, system, n["main"]["summary"])
        lines.append(f"- {SYSTEM_TITLES[system]} on seeds {seeds[0]}-{seeds[-1]} against seeds "
                     f"{n['main']['summary']['seeds'][0]}-{n['main']['summary']['seeds'][-1]}: "
                     + an.verdict_words(v) + ".")
    return lines


def results_table(numbers: dict, ceilings: bool = True) -> list[str]:
    """docs/results.md's table of a folder: held-out [interval]; training (attempts); trials
    after which the mean training curve stays at or above 95%."""
    s = numbers["summary"]
    lines = ["| held-out [95% interval]; training (attempts); stays >= 95% from | "
             + " | ".join(an.PAPER_GOAL_NAMES) + " |", "|---|---|---|---|"]
    if ceilings and s.get("ceilings"):
        lines.append("| ceiling: context-blind / context-aware | " + " | ".join(
            f"{pct(c['context_blind'])} / {pct(c['context_aware'])}%" for c in s["ceilings"]) + " |")
    for system in an.SYSTEM_ORDER[::-1]:
        if system not in s["systems"]:
            continue
        cells = []
        for c in goal_row(numbers, system):
            h = c["held"]
            cells.append(f"{pct(h['mean'])}% [{pct(h['ci95'][0])}, {pct(h['ci95'][1])}]; "
                         f"{pct(c['training'], 0)}%"
                         + (f" ({pct(c['attempts'])}%)" if c["attempts"] is not None else "")
                         + f"; {an.trials_text(c['to95'][0])}")
        lines.append(f"| {SYSTEM_TITLES[system]} | " + " | ".join(cells) + " |")
    return lines


def ablation_table(n: dict) -> list[str]:
    """The committed rows of the ablation: C-GRAIL as committed, with our three additions
    off, Smart C-Bandit and the Bandit."""
    lines = ["| run | held-out, goals 1 / 2 / 3 | training | mean curve stays >= 95% / >= 95% of "
             "its final level from | goal 1 per split context (box absent; present; change) "
             "| transfers per run |", "|---|---|---|---|---|---|"]

    def row(label, numbers, system):
        cells = goal_row(numbers, system)
        split = an.split_verdict(numbers["measures"], system, 0)
        split = an.split_text(split) if split else "-"
        lines.append(
            f"| {label} | {triple([c['held']['mean'] for c in cells], 1)} | "
            f"{triple([c['training'] for c in cells])} | "
            + " / ".join(an.trials_text(c["to95"][0]) for c in cells) + "; "
            + " / ".join(an.trials_text(c["to95"][1]) for c in cells) + f" | {split} | "
            + " / ".join(f"{c['transfers']:.1f}" for c in cells) + " |")
    main = n["main"]
    row(f"C-GRAIL as committed ({link(main['folder'], '../')})", main, "c_grail")
    if n["paper_text"]:
        row(f"C-GRAIL, our three additions off ({link(n['paper_text']['folder'], '../')})",
            n["paper_text"], "c_grail")
    for system in ("smart_c_bandit", "bandit"):
        if system in main["summary"]["systems"]:
            row(f"{SYSTEM_TITLES[system]} ({link(main['folder'], '../')})", main, system)
    return lines


def ceiling_table(n: dict) -> list[str]:
    """Per run and goal: the windowed training reading against the attempts' share, the
    held-out success, each with its interval over seeds, beside the context-blind ceiling;
    the practice's correlation with success; the attempts with the goal's three boxes
    present and their successes (:mod:`harness.analysis`, measures.json)."""
    lines = ["| run | goal | ceiling | training (windowed) | attempts [95%] | held-out [95%] | "
             "practice-success correlation (seeds below 0) | three own boxes present: successes / attempts |",
             "|---|---|---|---|---|---|---|---|"]
    for role in ("main", "unseen"):
        entry = n[role]
        if not entry or not entry["measures"]:
            continue
        s, m = entry["summary"], entry["measures"]
        for system in ("bandit", "c_grail"):
            if system not in m["systems"]:
                continue
            for t, name in enumerate(an.PAPER_GOAL_NAMES):
                g, mg = s["systems"][system]["goals"][name], m["systems"][system][name]
                att = an.mean_interval([v or 0.0 for v in mg["attempt_success_per_seed"]])
                held = g["held_out_final"]
                corr = [c for c in mg["practice_correlation_per_seed"] if c is not None]
                sealed = np.sum(mg["sealed_attempts_per_seed"], axis=0)
                lines.append(
                    f"| {SYSTEM_TITLES[system]}, {link(entry['folder'], '../')} | {t + 1} | "
                    f"{pct(s['ceilings'][t]['context_blind'])}% | {pct(g['final_performance'])}% | "
                    f"{pct(att[0])}% [{pct(att[1])}, {pct(att[2])}] | {pct(held['mean'])}% "
                    f"[{pct(held['ci95'][0])}, {pct(held['ci95'][1])}] | "
                    f"{np.mean(corr):+.2f} ({sum(c < 0 for c in corr)} of {len(corr)}) | "
                    f"{sealed[1]} / {sealed[0]} |")
    return lines


def reading_path_text() -> list[str]:
    """The reading path's line counts (:mod:`harness.reading_path`), as the docs quote them."""
    algo = {name: rp.lines_of_code(name) for name in rp.ALGORITHM}
    world = {name: rp.lines_of_code(name) for name in rp.WORLD}
    files = lambda counts: " and ".join(f"`{k}` ({v})" for k, v in counts.items())  # noqa: E731
    return [f"Algorithm 1 and its expert are **{sum(algo.values())} lines of code** in two files,",
            f"{files(algo)}, docstrings and comments apart; the world they act",
            f"in, {files(world)}, another {sum(world.values())} lines of code",
            "(`python -m harness.reading_path` counts them)."]


def numbers() -> dict:
    """Every folder's :func:`analysis.folder_numbers` (None for a folder not there)."""
    out = {}
    for role, path in folders().items():
        if os.path.exists(os.path.join(path, "summary.json")):
            out[role] = {**an.folder_numbers(path), "folder": path}
        else:
            out[role] = None
    return out


def blocks(n: dict) -> dict:
    """Every generated block's markdown, by name."""
    out = {"reading-path": reading_path_text(), "readme-table": readme_table(n),
           "main-table": results_table(n["main"]), "main-verdicts": verdicts_table(n),
           "main-summary": verdict_sentences(n),
           "ablation": ablation_table(n), "ceiling": ceiling_table(n),
           "claims": an.claims_table(n["main"]["summary"], n["main"]["measures"],
                                     n["main"]["variant"], n["main"]["variant_measures"],
                                     n["main"]["variant_name"])}
    if n["unseen"]:
        out["unseen-table"] = results_table(n["unseen"], ceilings=False)
        out["unseen-vs-tuning"] = unseen_against_tuning(n)
    if n["open"]:
        out["open-table"] = results_table(n["open"])
    out.update({f"timing-{name}": [f"- {timing.quote(name)}"] for name in timing.read()})
    for name in quoted_timings():      # a doc's block before its first measurement says so
        out.setdefault(f"timing-{name}", [f"- {name}: not measured on this code yet "
                                          f"(`python -m harness.timing record {name} -- COMMAND`)"])
    return {k: "\n".join(v) + "\n" for k, v in out.items()}


def quoted_timings() -> list[str]:
    """The names of the run-time blocks (``timing-NAME``) the docs hold."""
    names = []
    for doc in DOCS:
        with open(os.path.join(ROOT, doc)) as f:
            names += [m.group("name")[len("timing-"):] for m in BLOCK.finditer(f.read())
                      if m.group("name").startswith("timing-")]
    return names


def rewritten(text: str, made: dict, path: str) -> str:
    """``text`` with each generated block's body replaced; a block name the code does not
    make is an error naming it."""
    def body(match):
        name = match.group("name")
        if name not in made:
            raise SystemExit(f"harness.claims: error: {path} has a block {name!r} that the code "
                             f"does not make (it makes: {', '.join(sorted(made))})")
        return match.group(1) + made[name] + match.group(4)
    return BLOCK.sub(body, text)


def outputs() -> dict:
    """{path: the text the committed results give it}: the docs with their blocks, and
    each folder's comparison.md."""
    n = numbers()
    made = blocks(n)
    out = {}
    for doc in DOCS:
        path = os.path.join(ROOT, doc)
        with open(path) as f:
            out[path] = rewritten(f.read(), made, doc)
    for entry in n.values():
        if entry:
            out[os.path.join(entry["folder"], "comparison.md")] = an.comparison_markdown(entry)
    return out


def stale() -> list[str]:
    """The files that differ from what the results give (relative paths)."""
    found = []
    for path, text in outputs().items():
        with open(path) as f:
            if f.read() != text:
                found.append(os.path.relpath(path, ROOT))
    return found


def measure(out: str) -> str:
    """Write ``out``/measures.json from its logs (a folder plots.results_problem passes);
    its path."""
    exp = ex.Experiment.load(out)
    path = os.path.join(out, an.MEASURES)
    ex.write_json(path, an.measures(out, exp))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.claims", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 naming each file the results would change")
    parser.add_argument("--measure", metavar="DIR",
                        help="write DIR/measures.json from DIR's logs (run_paper.py --regenerate DIR first)")
    args = parser.parse_args(argv)
    if args.measure:
        problem = plots.results_problem(args.measure)      # its experiment, runs and logs
        if problem:
            print(f"harness.claims: error: {problem}", file=sys.stderr)
            return 2
        print(measure(args.measure))
        return 0
    main_folder = folders()["main"]
    if not os.path.exists(os.path.join(main_folder, "summary.json")):
        print(f"harness.claims: error: {os.path.relpath(main_folder, ROOT)} holds no summary.json "
              f"(harness.claims.MAIN = {MAIN!r} names the main results folder: run it there, or "
              "name a folder that holds one)", file=sys.stderr)
        return 2
    if args.check:
        found = stale()
        for path in found:
            print(f"{path}: differs from what the results give (python -m harness.claims rewrites it)")
        return 1 if found else 0
    for path, text in outputs().items():
        with open(path) as f:
            same = f.read() == text
        if not same:
            ex.save_atomically(path, lambda f: f.write(text.encode()))
            print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
