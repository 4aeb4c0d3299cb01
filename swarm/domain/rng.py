"""Seeded random streams: every random draw in the project comes from here.

A stream is identified by the scenario seed, a purpose, and optionally a robot
id and a step number::

    rng = stream(seed, "candidates", robot="r2", step=41)

The four parts are hashed into a :class:`numpy.random.SeedSequence`, so the
draws for (purpose, robot, step) do not depend on how many other draws were
made before, on the order processes start in, or on which process makes them.
That is what lets the single-process simulator and the multi-process runtime
produce bit-identical trajectories, and a replay re-derive every draw.

Purposes used by the project (documented here so none collide):

``"regressor"``    CAO monomial indices, drawn once (no robot, no step)
``"candidates"``   CAO perturbations zeta, per robot per step
``"spsa"``         SPSA Bernoulli perturbations, per robot per step
``"pose_noise"``   noise on the position a robot reports, per robot per step
``"range_noise"``  noise on the visibility boundary, per robot per step
``"baseline"``     the naive baseline's perturbations, per robot per step
``"oracle"``       the offline oracle's restarts (bench.oracle), per restart as ``step``
``"explore"``      the explore controller's sidestep when a robot is stuck, per robot per step
``"trips"``        a distributed robot's trips away from where it settled, per robot per step

A third-party optimizer (a plug-in, see :mod:`swarm.domain.plugins`) names its
own purposes ``"<its package>:<what>"``, e.g. ``"swarm_hillclimb:moves"``, so
it can never draw from one of the project's streams.
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["stream", "PURPOSES"]

PURPOSES = ("regressor", "candidates", "spsa", "pose_noise", "range_noise", "baseline", "oracle", "explore", "trips")


def _word(text: str) -> int:
    # A stable 64-bit integer for a string (Python's hash() is salted per process).
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little")


def _plugin_purpose(purpose: str) -> bool:
    package, sep, what = purpose.partition(":")
    return bool(sep) and package.isidentifier() and bool(what)


def stream(seed: int, purpose: str, *, robot: str | None = None, step: int | None = None) -> np.random.Generator:
    """The generator for one (seed, purpose, robot, step) combination."""
    if purpose not in PURPOSES and not _plugin_purpose(purpose):
        raise ValueError(f"unknown random stream purpose {purpose!r}; known: {', '.join(PURPOSES)}, or '<package>:<what>' for a plug-in")
    entropy = [
        seed & 0xFFFFFFFFFFFFFFFF,
        _word(purpose),
        _word(robot) if robot is not None else 0,
        (step + 1) if step is not None else 0,
    ]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy)))
