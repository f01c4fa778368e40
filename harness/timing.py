"""The run times the docs quote, as measured: records of ``docs/timings.json``, each written by
the command that measured it, never typed.

    python -m harness.timing record NAME [--note TEXT] [--cwd DIR] [--size DIR] -- COMMAND [ARG ...]
    python -m harness.timing show

``record`` runs COMMAND once and keeps under NAME its wall time, its CPU time (the OS's own
accounting of the command and every process it waited for: ``getrusage(RUSAGE_CHILDREN)``
before and after), the machine (processor model, cores, the load average before it started)
and the date (and, with ``--size``, how much a folder holds after it). A command that fails is reported and nothing is kept. The docs quote a record
in a block ``<!-- generated: timing-NAME ... -->`` that ``python -m harness.claims`` writes
(:func:`quote`), so that a figure and its measurement cannot part. Comparing two versions is
another job: alternate them on the same machine (docs/performance.md), since these machines'
speed drifts by up to 2x from one session to the next.
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import resource
import subprocess
import sys
import time

from harness import ROOT
from harness import experiment as ex

TIMINGS = os.path.join(ROOT, "docs", "timings.json")
FIELDS = ("command", "wall_s", "cpu_s", "machine", "cores", "load_before", "date", "note", "size_mb")


def machine() -> str:
    """The processor's model name (``/proc/cpuinfo``; the platform's word elsewhere)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def measure(command: list[str], cwd: str | None = None) -> tuple[int, dict]:
    """Run ``command`` once: (its exit code, its record but for the note)."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    code = subprocess.call(command, cwd=cwd)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return code, {"command": " ".join(command), "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
                  "machine": machine(), "cores": os.cpu_count(), "load_before": round(load, 2),
                  "date": datetime.date.today().isoformat()}


def read(path: str | None = None) -> dict:
    """The records by name ({} where the file is not there); a ValueError naming a record
    that lacks a field."""
    path = path or TIMINGS
    if not os.path.exists(path):
        return {}
    held = ex.read_json(path)
    if not isinstance(held, dict):
        raise ValueError(f"{path}: not an object of records by name")
    for name, record in held.items():
        missing = [k for k in FIELDS if not isinstance(record, dict) or k not in record]
        if missing:
            raise ValueError(f"{path}: record {name!r} lacks {', '.join(missing)}")
    return held


def folder_mb(path: str) -> float:
    """The bytes of the regular files below ``path``, in MB (links not followed)."""
    total = 0
    for parent, _, names in os.walk(path):
        for name in names:
            full = os.path.join(parent, name)
            if not os.path.islink(full):
                total += os.path.getsize(full)
    return round(total / 1e6, 1)


def minutes(seconds: float) -> str:
    """A wall time as the docs quote it, rounded to the second: "2:59", or "42 s" under a
    minute (119.6 s is 2:00, not 1:60)."""
    s = round(seconds)
    return f"{s // 60}:{s % 60:02d}" if s >= 60 else f"{s} s"


def quote(name: str, path: str | None = None) -> str:
    """A record as the docs quote it: the time, where and when it was measured, and its note."""
    path = path or TIMINGS
    records = read(path)
    if name not in records:
        raise SystemExit(f"harness.timing: error: {path} holds no record {name!r} (it holds: "
                         f"{', '.join(sorted(records)) or 'none'}); measure it with "
                         f"python -m harness.timing record {name} -- COMMAND")
    r = records[name]
    note = f", {r['note']}" if r["note"] else ""
    if r["size_mb"] is not None:
        note += f", writing {r['size_mb']:,.0f} MB"
    return (f"{minutes(r['wall_s'])} wall, {r['cpu_s']:.0f} s of CPU, measured on {r['date']} on "
            f"{r['cores']} cores of an {r['machine']} (load {r['load_before']} before it){note}: "
            f"`{r['command']}`")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.timing", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    rec = sub.add_parser("record", help="run COMMAND once and keep its times under NAME")
    rec.add_argument("name", help="the record's name, as the docs' timing-NAME block names it")
    rec.add_argument("--note", default="", help="what the figure is of (a fresh clone, a cache emptied, ...)")
    rec.add_argument("--cwd", help="the folder COMMAND runs in (default: this one)")
    rec.add_argument("--size", metavar="DIR", help="also keep how much DIR holds after it (relative to --cwd)")
    sub.add_parser("show", help="print every record as the docs quote it")
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[argv.index("--") + 1:] if "--" in argv else []     # -- COMMAND [ARG ...]
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if args.what == "show":
        for name in read():
            print(f"{name}: {quote(name)}")
        return 0
    if not command:
        parser.error("record needs a command after --")
    if args.cwd and not os.path.isdir(args.cwd):
        parser.error(f"--cwd {args.cwd!r} is not a folder")
    try:
        code, record = measure(command, args.cwd)
    except OSError as exc:
        print(f"harness.timing: error: cannot run {command[0]!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if code != 0:
        print(f"harness.timing: error: {' '.join(command)} exited {code}; nothing kept", file=sys.stderr)
        return 2
    records = read()
    size = None
    if args.size:
        where = os.path.join(args.cwd or ".", args.size)
        if not os.path.isdir(where):
            print(f"harness.timing: error: --size {where}: no such folder after the command; nothing kept",
                  file=sys.stderr)
            return 2
        size = folder_mb(where)
    records[args.name] = {**record, "note": args.note, "size_mb": size}
    ex.write_json(TIMINGS, records)     # the module's, read when it is called (a test sets it)
    print(f"{args.name}: {quote(args.name)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
