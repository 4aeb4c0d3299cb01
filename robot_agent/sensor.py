"""Robot-side sensing behind a Protocol, so a real sensor can replace the simulated one."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from swarm.domain.geometry import World, visibility_polygon
from swarm.domain.rng import stream
from swarm.domain.scenario import SensorSettings

__all__ = ["Sensor", "Reading", "SimSensor"]


class Reading:
    """One sensing result: reported pose (2,) and visibility polygon (n, 2), metres, world frame."""

    __slots__ = ("pose", "polygon")

    def __init__(self, pose: np.ndarray, polygon: np.ndarray) -> None:
        self.pose = pose
        self.polygon = polygon


class Sensor(Protocol):
    def sense(self, true_position: np.ndarray, step: int) -> Reading:
        """Sense at ``true_position`` ((2,) metres; a real robot ignores it)."""
        ...


class SimSensor:
    """A simulated omnidirectional camera with a range limit, plus a noisy GPS.

    The polygon is computed at the true position from the world model, range
    noise (std ``range_noise`` m) perturbs each boundary vertex radially, and
    the whole reading is placed at the reported pose, which is the true pose
    plus Gaussian noise (std ``pose_noise`` m): the robot sees relative to
    itself and believes it is where its GPS says. Noise is drawn from the
    robot's own stream for each step.
    """

    def __init__(self, world: World, robot_id: str, r: float, *, seed: int, noise: SensorSettings) -> None:
        self.world = world
        self.robot_id = robot_id
        self.r = r
        self.seed = seed
        self.noise = noise

    def sense(self, true_position: np.ndarray, step: int) -> Reading:
        p = np.asarray(true_position, dtype=float)
        poly = visibility_polygon(self.world, p, self.r)
        offset = np.zeros(2)
        if self.noise.pose_noise > 0:
            offset = self.noise.pose_noise * stream(self.seed, "pose_noise", robot=self.robot_id, step=step).standard_normal(2)
        if self.noise.range_noise > 0 and len(poly):
            rel = poly - p
            rho = np.hypot(rel[:, 0], rel[:, 1])
            eps = self.noise.range_noise * stream(self.seed, "range_noise", robot=self.robot_id, step=step).standard_normal(len(poly))
            scale = np.where(rho > 0, np.maximum(rho + eps, 0.0) / np.where(rho > 0, rho, 1.0), 0.0)
            poly = p + rel * scale[:, None]
        return Reading(pose=p + offset, polygon=poly + offset if len(poly) else poly)
