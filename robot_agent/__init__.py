"""A robot: sensing and motion behind Protocols, the lockstep agent loop, the local-planner hook."""

from robot_agent.agent import LocalPlanner, RobotAgent
from robot_agent.core import RobotCore
from robot_agent.motion import Motion, SimMotion
from robot_agent.sensor import Reading, Sensor, SimSensor

__all__ = ["RobotAgent", "RobotCore", "LocalPlanner", "Sensor", "SimSensor", "Reading", "Motion", "SimMotion"]
