"""Robot-side motion behind a Protocol, so a real drive can replace the simulated one."""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["Motion", "SimMotion"]


class Motion(Protocol):
    def position(self) -> np.ndarray:
        """(2,) where the robot truly is, metres (simulation only; hardware may estimate)."""
        ...

    def move(self, displacement: np.ndarray) -> None:
        """Drive by ``displacement`` ((2,) metres, world frame) in a straight line."""
        ...


class SimMotion:
    """Perfect straight-line motion: the robot ends exactly where it was told."""

    def __init__(self, start: np.ndarray) -> None:
        self._x = np.asarray(start, dtype=float).copy()

    def position(self) -> np.ndarray:
        return self._x.copy()

    def move(self, displacement: np.ndarray) -> None:
        self._x = self._x + np.asarray(displacement, dtype=float)
