"""The compiled engine: the model's hot paths as numba kernels, behind one seam.

The model (``cgrail.py``, ``actor_critic.py``, ``kinematics.py``, ``scene.py``) is plain
Python, numpy and Pinocchio, and runs as it is: ``Agent(config, rng)``. This package runs
the same model fast: ``Agent(config, rng, engine=compiled.ENGINE)`` (``run_paper.py
--engine``, compiled by default). What it replaces is the four fields of ``cgrail.Engine``
(``compiled/engine.py``); tests/test_engines.py holds the two engines equal, per-trial log
for log, for the four systems, and tests/test_compiled.py each kernel against the plain
function it replaces. A reader of the algorithm can skip this package.

- ``cache.py``: where numba keeps the compiled kernels;
- ``chain.py``: the arms' forward kinematics and velocity integration;
- ``world.py``: swept contact, the camera's rasteriser and touch events;
- ``step_loop.py``: the expert's equations and the world's step, fused into one kernel;
- ``engine.py``: the engine itself, and the selectors' softmax draw in Python floats.
"""
from compiled import cache  # noqa: F401  (first: numba's cache folder)
from compiled.engine import ENGINE

__all__ = ["ENGINE"]
