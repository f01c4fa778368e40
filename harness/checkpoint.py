"""A run's state as data only: a checkpoint that cannot run code when it is read.

A checkpoint is a results folder's file, and results folders are shared; a pickle runs
whatever its ``__reduce__`` names as it is read, before any check. This file is instead a
numpy ``.npz`` read with ``allow_pickle=False``: one entry holds the state's structure as
JSON (:data:`STRUCTURE`), one the log's rows (JSON too), the others its arrays, stacked
by dtype and shape (each read back in its own memory order). The JSON
holds only plain values and a closed set of tagged ones (:func:`encode`); reading it makes
only this project's classes of :data:`CLASSES` (their fields set as data, no method
called but the dataclasses' own checks), numpy arrays, a ``Generator`` of a named bit
generator, and an engine chosen by name. Anything else is refused by name.
"""
from __future__ import annotations

import contextlib
import dataclasses
import gc
import io
import json
from collections import deque

import numpy as np

from actor_critic import Expert
from cgrail import Agent, Config, ContextRecord, Engine, Goal
from scene import Scene, SceneConfig

FORMAT = "c-grail checkpoint 1"    # the STRUCTURE entry's "format": a new layout, a new name
STRUCTURE = "structure"            # the npz entry of the JSON (as uint8 bytes)
# What a checkpoint may make, by name: the agent's own classes. Dataclasses are made by
# their constructor (their checks run), the others get their fields as data.
CLASSES = {cls.__name__: cls for cls in (Agent, Expert, Goal, ContextRecord, Config, SceneConfig)}
BIT_GENERATORS = {"PCG64": np.random.PCG64}   # numpy.random.default_rng's
SCALARS = {type(None), bool, int, float, str}   # JSON's own values
PLAIN = ("evaluation", "started_at")   # a state's values that are JSON as they are (and the log)


class FormatError(ValueError):
    """A checkpoint's content that this format does not admit, named."""


class _Writer:
    """:func:`encode`'s arrays, stacked by (dtype, shape) at the end (a run holds thousands
    of small ones: one zip entry each would cost more than their bytes)."""

    def __init__(self):
        self.groups: dict[tuple, list] = {}
        self.seen: dict[int, object] = {}   # id -> the object, held so that no id is reused

    def array(self, a: np.ndarray) -> dict:
        if a.dtype.hasobject:
            raise FormatError(f"an array of dtype {a.dtype} (objects) cannot be stored as data")
        key = (a.dtype.str, a.shape)
        group = self.groups.setdefault(key, [])
        group.append(a)
        # Its memory order too: numba compiles a kernel afresh for an F array read back as C.
        order = ["F"] if a.ndim > 1 and a.flags.f_contiguous and not a.flags.c_contiguous else []
        return {"array": [list(self.groups).index(key), len(group) - 1, *order]}

    def entries(self) -> dict[str, np.ndarray]:
        return {f"a{i}": np.stack(group) for i, group in enumerate(self.groups.values())}


def encode(value, writer: _Writer):
    """``value`` as JSON: None, bool, int, float, str and list as themselves; every other
    kind as a one-key object naming it (tuple, deque, dict as its pairs, array, numpy
    scalar, generator, engine, scene, object). An object met twice is refused: its copies
    would part when read back."""
    kind = type(value)
    if kind in SCALARS:
        return value
    if kind is not tuple:                                    # a tuple cannot change
        if id(value) in writer.seen:
            raise FormatError(f"a {kind.__name__} held twice in the state (its copies would part)")
        writer.seen[id(value)] = value
    if kind in (list, tuple, deque):
        if kind is deque and value.maxlen is not None:
            raise FormatError("a deque with a maxlen")
        # a run's windows and keys hold plain values: as they are, without a call each
        items = list(value) if set(map(type, value)) <= SCALARS else [encode(v, writer) for v in value]
        return items if kind is list else {kind.__name__: items}
    if kind is dict:
        return {"dict": [[encode(k, writer), encode(v, writer)] for k, v in value.items()]}
    if kind is np.ndarray:
        return writer.array(value)
    if isinstance(value, np.generic):
        return {"scalar": [value.dtype.str, value.item()]}
    if kind is np.random.Generator:
        state = value.bit_generator.state
        return {"generator": [state["bit_generator"], encode(state, writer)]}
    if kind is Engine:
        return {"engine": value.name}
    if kind is Scene:
        return {"scene": encode(value.config, writer)}
    if CLASSES.get(kind.__name__) is kind:
        return {"object": [kind.__name__, {k: encode(v, writer) for k, v in vars(value).items()}]}
    raise FormatError(f"a {kind.__module__}.{kind.__qualname__} cannot be stored as data")


def decode(value, arrays: dict, engines: dict):
    """What :func:`encode` made, back; FormatError naming anything else."""
    if value is None or type(value) in (bool, int, float, str):
        return value
    if type(value) is list:
        return [decode(v, arrays, engines) for v in value]
    if type(value) is not dict or len(value) != 1:
        raise FormatError(f"a JSON {type(value).__name__} that is no tagged value")
    (tag, held), = value.items()
    items = lambda: [decode(v, arrays, engines) for v in held]  # noqa: E731
    if tag == "tuple":
        return tuple(items())
    if tag == "deque":
        return deque(items())
    if tag == "dict":
        return {decode(k, arrays, engines): decode(v, arrays, engines) for k, v in held}
    if tag == "array":
        group, index, *order = held
        if order not in ([], ["F"]):
            raise FormatError(f"an array of memory order {order}")
        return np.array(arrays[f"a{int(group)}"][int(index)], order=(order or ["C"])[0])  # its own copy
    if tag == "scalar":
        dtype, number = held
        kind = np.dtype(dtype)
        if kind.hasobject or type(number) not in (bool, int, float):
            raise FormatError(f"a scalar of dtype {dtype}")
        return kind.type(number)
    if tag == "generator":
        name, state = held
        if name not in BIT_GENERATORS:
            raise FormatError(f"bit generator {name!r} (admitted: {', '.join(BIT_GENERATORS)})")
        bits = BIT_GENERATORS[name]()
        bits.state = decode(state, arrays, engines)
        return np.random.Generator(bits)
    if tag == "engine":
        if held not in engines:
            raise FormatError(f"engine {held!r} (admitted: {', '.join(engines)})")
        return engines[held]
    if tag == "scene":
        config = decode(held, arrays, engines)
        if type(config) is not SceneConfig:
            raise FormatError("a scene whose settings are not a SceneConfig")
        return Scene(config)
    if tag == "object":
        name, fields = held
        if name not in CLASSES:
            raise FormatError(f"class {name!r} (admitted: {', '.join(CLASSES)})")
        cls, fields = CLASSES[name], {str(k): decode(v, arrays, engines) for k, v in fields.items()}
        if dataclasses.is_dataclass(cls):
            return cls(**fields)
        made = cls.__new__(cls)
        made.__dict__.update(fields)
        return made
    raise FormatError(f"tag {tag!r}")


class LogText:
    """The log's rows as a JSON array, encoded as they come: a run's checkpoints hold its
    whole log, and each encodes only the rows added since the last (a log only grows)."""

    def __init__(self):
        self.rows, self.parts = 0, []

    def __call__(self, log: list) -> bytes:
        if len(log) < self.rows:
            raise ValueError("the log shrank since its last checkpoint")
        if len(log) > self.rows:
            self.parts.append(json.dumps(log[self.rows:], separators=(",", ":"))[1:-1])
            self.rows = len(log)
        return ("[" + ",".join(self.parts) + "]").encode()


@contextlib.contextmanager
def gc_paused():
    """The cyclic garbage collector off: encoding or decoding a run's state makes some 10^5
    small containers, and the collector's passes over the run's heap they set off took
    most of the time (0.26 s of 0.30 for a C-Transfer checkpoint at 15,000 trials)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def dumps(state: dict, log_text: LogText | None = None) -> bytes:
    """The checkpoint file's bytes for a run's ``state`` (``log_text``: the run's own, so
    that each checkpoint encodes only its new rows). The log, the evaluations and the
    trials started from are plain JSON already; the rest is :func:`encode`'d."""
    writer = _Writer()
    with gc_paused():
        structure = {"format": FORMAT, **{k: v if k in PLAIN else encode(v, writer)
                                          for k, v in state.items() if k != "log"}}
    entries = {STRUCTURE: json.dumps(structure, separators=(",", ":")).encode(),
               "log": (log_text or LogText())(state["log"])}
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.frombuffer(v, np.uint8) for k, v in entries.items()},
             **writer.entries())
    return buffer.getvalue()


def load(file, engines: dict) -> dict:
    """A run's state from a checkpoint file (a path or a binary file); FormatError or
    numpy's and json's own errors for anything else (a pickle is refused unread)."""
    try:
        with np.load(file, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except ValueError as exc:
        if "pickle" not in str(exc):
            raise
        raise FormatError("it holds pickled objects, refused unread (reading a pickle can run "
                          "any code)") from None
    if not isinstance(arrays, dict):
        raise FormatError("a single array, not this format's entries")
    texts = {}
    for name in (STRUCTURE, "log"):
        if name not in arrays or arrays[name].dtype != np.uint8 or arrays[name].ndim != 1:
            raise FormatError(f"no {name!r} entry of bytes")
        texts[name] = json.loads(arrays.pop(name).tobytes())
    structure = texts[STRUCTURE]
    if type(structure) is not dict or structure.pop("format", None) != FORMAT:
        raise FormatError(f"not a {FORMAT!r} file")
    if type(texts["log"]) is not list or any(type(row) is not list for row in texts["log"]):
        raise FormatError("a log that is not a list of rows")
    with gc_paused():
        state = {k: v if k in PLAIN else decode(v, arrays, engines) for k, v in structure.items()}
        state["log"] = [tuple(row) for row in texts["log"]]
    return state
