"""Where numba keeps the compiled kernels between runs, and what it does with a broken entry.

numba keys a cached kernel by its own file only, so a kernel that inlines another module's
(the step loop inlines the chain's and the world's) would outlive a change there and run
stale code. The cache lives instead in a folder named by the hash of every compiled module
(docs/performance.md); a ``NUMBA_CACHE_DIR`` that the caller sets is left as it is.
Importing this module (the package does it first) sets the folder.
"""
from __future__ import annotations

import hashlib
import os

import numba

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
