"""Where numba keeps the compiled kernels between runs, and what it does with a broken entry.

numba keys a cached kernel by its own file only, so a kernel that inlines another module's
(the step loop inlines the chain's and the world's) would outlive a change there and run
stale code. The cache lives instead in a folder named by the hash of every compiled module
(docs/performance.md); a ``NUMBA_CACHE_DIR`` that the caller sets is left as it is.
Importing this module (the package does it first) sets the folder, and makes an unreadable
entry (a truncated ``.nbi`` or ``.nbc`` file: a disk that filled up, a copy cut short) a
cache miss: the entry is discarded, one line says so, and the kernel is compiled afresh
(docs/robustness.md). Under ``NUMBA_DISABLE_JIT=1`` the kernels run as plain Python, about
a hundred times slower: one line says that too.
"""
from __future__ import annotations

import glob
import hashlib
import os
import pickle
import sys

import checks

if checks.numba_threads_problem(os.environ):     # numba's own import raises on it, unnamed
    raise ImportError(checks.numba_threads_problem(os.environ))

import numba  # noqa: E402  (after the check)
from numba.core import caching  # noqa: E402

PACKAGE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(PACKAGE)
# Every module with compiled kernels, relative to the repository's root.
COMPILED_MODULES = tuple(os.path.join("compiled", name) for name in
                         ("chain.py", "world.py", "step_loop.py")) + (
                            os.path.join("harness", "reachability.py"),)


def compiled_cache_dir(here: str = ROOT) -> str:
    """``__pycache__/numba-<hash of the compiled modules' sources>`` in the repository."""
    digest = hashlib.sha256()
    for name in COMPILED_MODULES:
        with open(os.path.join(here, name), "rb") as f:
            digest.update(f.read())
    return os.path.join(here, "__pycache__", f"numba-{digest.hexdigest()[:16]}")


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = compiled_cache_dir()


# What reading a damaged cache file raises inside numba (pickle's errors on a cut stream).
UNREADABLE = (EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError,
              IndexError, KeyError, ImportError)
_load_overload = caching.Cache._load_overload


def _load_or_discard(cache, sig, target_context):
    """numba's load of a cached kernel; an entry that cannot be read is deleted (its index
    and data files) and reported in one line, and None makes numba compile afresh."""
    try:
        return _load_overload(cache, sig, target_context)
    except UNREADABLE as exc:
        index = cache._cache_file._index_path
        for path in glob.glob(glob.escape(os.path.splitext(index)[0]) + ".*"):
            os.remove(path)                       # the .nbi and its numbered .nbc files
        print(f"compiled: numba's cache entry {os.path.basename(index)} could not be read "
              f"({type(exc).__name__}); discarded, compiling that kernel afresh", file=sys.stderr)
        return None


caching.Cache._load_overload = _load_or_discard

if numba.config.DISABLE_JIT:
    print("compiled: NUMBA_DISABLE_JIT is set: the compiled engine runs as plain Python, "
          "about 100x slower (the plain model, cgrail.PLAIN, is faster then)", file=sys.stderr)
