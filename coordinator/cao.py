"""Cognitive-based Adaptive Optimization (CAO), eq. (5)-(8) and section IV.

J_hat(x) = theta^T phi(x), with phi a constant plus (L-1)/2 random 2nd-order
and (L-1)/2 random 3rd-order monomials of the stacked, normalised coordinates.
At step k, theta is fitted by least squares on the window of the last
L + T_h measurements, N random candidates x + alpha_k * zeta are drawn, the
infeasible ones are dropped, and the robots go to the candidate with the
largest J_hat.
"""

from __future__ import annotations

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.rng import stream
from swarm.domain.scenario import Mission, OptimizerSettings

__all__ = ["CAO", "Regressor", "step_size", "perturbations"]


class Regressor:
    """phi(x): the L-term random polynomial regressor of eq. (5).

    Coordinates are mapped to u = 1 + (x - lo) / span (u in [1, 2] over the
    operating area) so every monomial has a non-zero gradient and the fit is
    well conditioned whatever the area's size.
    """

    def __init__(self, mission: Mission) -> None:
        dim = 2 * len(mission.robots)
        L = mission.optimizer.L
        rng = stream(mission.seed, "regressor")
        half = (L - 1) // 2
        self.pairs = np.sort(rng.integers(0, dim, size=(half, 2)), axis=1)
        self.triples = np.sort(rng.integers(0, dim, size=(half, 3)), axis=1)
        xmin, ymin, xmax, ymax = mission.bounds
        self.lo = np.tile([xmin, ymin], len(mission.robots))
        self.span = max(xmax - xmin, ymax - ymin, 1e-9)
        self.L = L

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """x: (n, 2M) stacked coordinates, metres -> (n, L) features."""
        u = 1.0 + (x - self.lo) / self.span
        quad = u[:, self.pairs[:, 0]] * u[:, self.pairs[:, 1]]
        cubic = u[:, self.triples[:, 0]] * u[:, self.triples[:, 1]] * u[:, self.triples[:, 2]]
        return np.concatenate([np.ones((len(x), 1)), quad, cubic], axis=1)


def fit_theta(phi: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (6): least squares theta on a window, on standardised features.

    Non-constant columns are centred and scaled over the window (an affine
    change of each feature that the constant absorbs), which keeps the problem
    well conditioned when the window is a small cloud of nearby points. With
    fewer points than terms, lstsq returns the minimum-norm solution.
    Returns (theta, mean, scale) so that J_hat(phi) = theta . [(phi - mean) / scale].
    """
    mean = phi.mean(axis=0)
    mean[0] = 0.0
    scale = phi.std(axis=0)
    scale[0] = 1.0
    scale = np.where(scale > 1e-12, scale, 1.0)
    theta, *_ = np.linalg.lstsq((phi - mean) / scale, J, rcond=None)
    return theta, mean, scale


def step_size(settings: OptimizerSettings, step: int) -> float:
    """Eq. (7): alpha_k = c / (k + 1)^eta, metres."""
    return settings.c / (step + 1) ** settings.eta


def perturbations(mission: Mission, purpose: str, ids: tuple[str, ...], step: int, base: np.ndarray) -> np.ndarray:
    """(N, M, 2): base + alpha_k * zeta, zeta ~ N(0, 1) from each robot's own stream for ``step``."""
    N = mission.optimizer.N
    zeta = np.stack([stream(mission.seed, purpose, robot=rid, step=step).standard_normal((N, 2)) for rid in ids], axis=1)
    return base[None, :, :] + step_size(mission.optimizer, step) * zeta


class CAO:
    """The CAO controller for a fixed team (see module docstring)."""

    name = "cao"

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.settings = mission.optimizer
        self.ids = tuple(r.id for r in mission.robots)
        self.phi = Regressor(mission)
        # The window of eq. (6): stacked (2M,) positions and J, one per observed step, the newest
        # last. Only the last L + T_h are ever read (and at least 2, to know a fit is possible),
        # so older ones are dropped: memory stays flat over a run of any length.
        self.xs: list[np.ndarray] = []
        self.Js: list[float] = []
        self.keep = max(2, self.settings.L + self.settings.T_h)

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        self.xs.append(np.asarray(positions, dtype=float).reshape(-1).copy())
        self.Js.append(float(J))
        if len(self.Js) > self.keep:
            del self.xs[: -self.keep], self.Js[: -self.keep]

    def alpha(self, step: int) -> float:
        """Eq. (7): alpha_k = c / (k + 1)^eta, metres."""
        return step_size(self.settings, step)

    def candidates(self, step: int, positions: np.ndarray) -> np.ndarray:
        """(N, M, 2): x + alpha_k * zeta, zeta ~ N(0, 1) drawn per robot per step."""
        return perturbations(self.mission, "candidates", self.ids, step, positions)

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        x = np.asarray(positions, dtype=float)
        cand = self.candidates(step, x)
        ok = feasible(cand)
        if not ok.any():
            return x.copy()  # nothing safe: hold position
        cand = cand[ok]
        if len(self.Js) < 2:
            return cand[0]  # nothing to fit yet: explore
        # Window l = max(0, k+1-L-T_h) .. k, i.e. eq. (6) with k the step being chosen.
        w = self.settings.L + self.settings.T_h
        X = np.array(self.xs[-w:])
        J = np.array(self.Js[-w:])
        theta, mean, scale = fit_theta(self.phi(X), J)
        J_hat = ((self.phi(cand.reshape(len(cand), -1)) - mean) / scale) @ theta
        return cand[int(np.argmax(J_hat))]
