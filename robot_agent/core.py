"""The robot's step logic, free of I/O: sense into a RobotState, act on Targets.

Both the single-process simulator and the robot agent process drive this class,
so the two produce bit-identical states.
"""

from __future__ import annotations

import numpy as np

from robot_agent.motion import Motion
from robot_agent.sensor import Sensor
from swarm.domain.clock import Clock, SystemClock
from transport.messages import RobotState, Targets

__all__ = ["RobotCore"]


class RobotCore:
    def __init__(self, robot_id: str, sensor: Sensor, motion: Motion, *, clock: Clock | None = None) -> None:
        self.robot_id = robot_id
        self.sensor = sensor
        self.motion = motion
        self.clock = clock or SystemClock()
        self.reported: np.ndarray | None = None
        self.distance = 0.0  # metres driven so far

    def sense(self, step: int) -> RobotState:
        reading = self.sensor.sense(self.motion.position(), step)
        self.reported = reading.pose
        return RobotState(
            robot_id=self.robot_id,
            step=step,
            pose=(float(reading.pose[0]), float(reading.pose[1])),
            polygon=reading.polygon,
            t_ns=self.clock.now_ns(),
        )

    def act(self, targets: Targets) -> bool:
        """Move towards this robot's target; False if the message has none for it.

        The robot drives the displacement target - reported pose: it believes
        its GPS, so pose noise shows up as a small error in where it ends.
        """
        target = targets.target_for(self.robot_id)
        if target is None or self.reported is None:
            return False
        d = np.asarray(target) - self.reported
        self.motion.move(d)
        self.distance += float(np.hypot(d[0], d[1]))
        return True
