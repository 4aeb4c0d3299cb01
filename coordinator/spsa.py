"""Simultaneous Perturbation Stochastic Approximation (SPSA), eq. (9).

One SPSA iteration takes two steps of the robots, because J can only be
measured where the robots are: on even steps the team moves to the perturbed
configuration x + c_m * Delta (Delta a random +-1 vector per robot), on odd
steps it moves along the one-sided gradient estimate

    g = (J(x + c_m Delta) - J(x)) / c_m * Delta^-1,   x <- x + a_m * g.

Gains follow Spall's guidelines: c_m = c / (m+1)^0.101 and
a_m = a / (m+1+A)^0.602, with A = 10% of the iterations and a calibrated on
the first gradient estimate so the first move is about c metres. Moves are
clipped to 3c per robot and shortened (halved, up to 6 times) until feasible;
otherwise the team holds.
"""

from __future__ import annotations

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.rng import stream
from swarm.domain.scenario import Mission

__all__ = ["SPSA"]

_ALPHA, _GAMMA = 0.602, 0.101


class SPSA:
    name = "spsa"

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.c = mission.optimizer.c
        self.A = 0.1 * mission.optimizer.iterations / 2
        self.ids = tuple(r.id for r in mission.robots)
        self.a: float | None = None
        self.base: np.ndarray | None = None  # (M, 2) configuration being improved
        self.J_base = 0.0
        self.delta: np.ndarray | None = None  # (M, 2) +-1, the pending perturbation
        self.c_used = 0.0
        self.m = 0  # SPSA iteration
        self.last_J = 0.0

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        self.last_J = float(J)

    def _shorten(self, x: np.ndarray, move: np.ndarray, feasible: Feasibility) -> np.ndarray:
        for _ in range(7):
            cand = x + move
            if feasible(cand[None])[0]:
                return cand
            move = move / 2.0
        return x.copy()

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        x = np.asarray(positions, dtype=float)
        if self.delta is None:
            # Perturbation step: measure J here, then probe x + c_m * Delta.
            self.base, self.J_base = x.copy(), self.last_J
            c_m = self.c / (self.m + 1) ** _GAMMA
            self.delta = np.stack(
                [stream(self.mission.seed, "spsa", robot=rid, step=step).choice([-1.0, 1.0], size=2) for rid in self.ids]
            )
            for sign in (1.0, -1.0):
                cand = x + sign * c_m * self.delta
                if feasible(cand[None])[0]:
                    self.delta = sign * self.delta
                    self.c_used = c_m
                    return cand
            self.delta = None  # cannot probe: hold and try a new Delta next step
            return x.copy()
        # Update step: move from the base along the measured difference.
        assert self.base is not None
        g = (self.last_J - self.J_base) / self.c_used * self.delta  # Delta^-1 == Delta for +-1
        gnorm = float(np.max(np.abs(g)))
        if self.a is None and gnorm > 0:
            self.a = self.c * (self.A + 1) ** _ALPHA / gnorm
        a_m = (self.a or 0.0) / (self.m + 1 + self.A) ** _ALPHA
        move = self.base + a_m * g - x
        length = np.linalg.norm(move, axis=1, keepdims=True)
        move = move * np.minimum(1.0, 3.0 * self.c / np.maximum(length, 1e-12))
        self.delta = None
        self.m += 1
        return self._shorten(x, move, feasible)
