"""The feasibility rule every controller obeys, judged only from what the robots sensed.

It lives in the ground floor because two roles apply it: the coordinator (to
drop unsafe candidates) and each robot (to refuse an unsafe target).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from swarm.domain._kernels import feasible as _feasible
from swarm.domain._kernels import safe_points as _safe_points
from swarm.domain.scenario import Mission

__all__ = ["Feasibility"]


class Feasibility:
    """Which candidate configurations are safe, judged only from what robots sensed.

    A candidate position for robot i is feasible if it lies inside robot i's
    current visibility polygon shrunk by the body radius (so the straight path
    there is free and its surroundings were seen), and no two robots of a
    candidate are closer than ``separation`` (default: twice the radius; see
    :attr:`Mission.separation` for the margin kept under localisation noise).

    :meth:`limit` applies the motion limit (``max_step``, metres per step) to
    whatever a controller proposes. ``polygons`` keeps the reported polygons for
    controllers that learn from them.

    polygons: one (n, 2) vertex array per robot, metres; radius, separation, max_step: metres.
    """

    @classmethod
    def for_mission(cls, polygons: Sequence[np.ndarray], mission: Mission) -> Feasibility:
        return cls(polygons, mission.radius, separation=mission.separation, max_step=mission.max_step)

    def __init__(
        self, polygons: Sequence[np.ndarray], radius: float, *, separation: float | None = None, max_step: float = math.inf
    ) -> None:
        self.radius = radius
        self.separation = 2.0 * radius if separation is None else separation
        self.max_step = max_step
        self.polygons = [np.ascontiguousarray(p, dtype=float).reshape(-1, 2) for p in polygons]  # as reported, robot order
        self._packed: tuple[np.ndarray, np.ndarray] | None = None  # every ring in one array, and offsets: for __call__

    def robot_ok(self, i: int, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which of ``points`` ((n, 2) metres) robot i may move to.

        Exactly the polygon shrunk by the radius: inside the ring (even-odd) and
        farther than ``radius`` from each of its edges; compiled (``_kernels.c``).
        """
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        ok = _safe_points(self.polygons[i], pts, float(self.radius))
        return np.frombuffer(ok, dtype=np.uint8).astype(bool)

    def limit(self, positions: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """The motion limit, the same for every controller: where the robots really go.

        Each robot moves from ``positions`` straight towards ``wanted`` (both (M, 2),
        metres), at most ``max_step``; a robot whose shortened move would leave its
        safe region holds, and if the team's moves together break the separation,
        the robots that moved hold one by one (last first) until it holds. Holding
        everyone is always allowed.
        """
        x = np.asarray(positions, dtype=float)
        d = np.asarray(wanted, dtype=float) - x
        n = np.hypot(d[:, 0], d[:, 1])
        scale = np.where(n > self.max_step, self.max_step / np.maximum(n, 1e-300), 1.0)
        if np.all(scale == 1.0):
            return np.array(wanted, dtype=float)  # within the limit: untouched, bit for bit
        y = x + d * scale[:, None]
        for i in map(int, np.flatnonzero(scale < 1.0)):
            if not self.robot_ok(i, y[i : i + 1])[0]:
                y[i] = x[i]
        moved = [int(i) for i in np.flatnonzero(np.any(y != x, axis=1))]
        while moved and not self(y[None])[0]:
            i = moved.pop()
            y[i] = x[i]
        return y

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        """(N,) bool for candidates of shape (N, M, 2), metres."""
        c = np.ascontiguousarray(candidates, dtype=float)
        n, m, _ = c.shape
        if n == 0 or m == 0:
            return np.ones(n, dtype=bool)
        if m != len(self.polygons):
            raise ValueError(f"candidates are for {m} robots, the polygons for {len(self.polygons)}")
        if self._packed is None:
            starts = np.concatenate([[0], np.cumsum([len(r) for r in self.polygons])]).astype(np.int64)
            self._packed = (np.concatenate([*self.polygons, np.empty((0, 2))]), starts)
        rings, offsets = self._packed
        ok = _feasible(rings, offsets, c, float(self.radius), float(self.separation))
        return np.frombuffer(ok, dtype=np.uint8).astype(bool)
