"""Key expressions, built in one place and namespaced by a run id.

    swarm/<run>/robot/<id>/state      RobotState, one per robot per step
    swarm/<run>/robot/<id>/decision   Decision, one per robot per step (distributed runs)
    swarm/<run>/coordinator/targets   Targets, one per step
    swarm/<run>/coordinator/coverage  Coverage, one per step (distributed runs: the monitor's J)
    swarm/<run>/event/<source>        Event (ready, done, lost, ...)
    swarm/<run>/alive/<role>[/<id>]   liveliness tokens
"""

from __future__ import annotations

import re

__all__ = [
    "ROOT",
    "valid_name",
    "check_name",
    "robot_space",
    "robot_state",
    "robot_states",
    "decision",
    "decisions",
    "coverage",
    "parse_decision",
    "targets",
    "event",
    "events",
    "alive",
    "alive_all",
    "run_space",
    "parse_robot_state",
    "parse_alive",
]

ROOT = "swarm"
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def valid_name(name: str) -> bool:
    """A run id or robot id usable as one key-expression chunk (no '/', '*', '$', '?', '#')."""
    return bool(_NAME.match(name))


def check_name(name: str, what: str) -> str:
    if not valid_name(name):
        raise ValueError(f"{what} {name!r} must be 1-64 letters, digits, '-' or '_'")
    return name


def run_space(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/**"


def robot_space(run: str, robot_id: str) -> str:
    """Every key of one robot: ``swarm/<run>/robot/<id>/**``."""
    return f"{ROOT}/{check_name(run, 'run id')}/robot/{check_name(robot_id, 'robot id')}/**"


def robot_state(run: str, robot_id: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/robot/{check_name(robot_id, 'robot id')}/state"


def robot_states(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/robot/*/state"


def decision(run: str, robot_id: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/robot/{check_name(robot_id, 'robot id')}/decision"


def decisions(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/robot/*/decision"


def coverage(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/coordinator/coverage"


def targets(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/coordinator/targets"


def event(run: str, source: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/event/{check_name(source, 'event source')}"


def events(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/event/*"


def alive(run: str, role: str, robot_id: str | None = None) -> str:
    base = f"{ROOT}/{check_name(run, 'run id')}/alive/{check_name(role, 'role')}"
    return f"{base}/{check_name(robot_id, 'robot id')}" if robot_id is not None else base


def alive_all(run: str) -> str:
    return f"{ROOT}/{check_name(run, 'run id')}/alive/**"


def parse_robot_state(key: str) -> str | None:
    """The robot id in a robot-state key, or None if the key is not one."""
    parts = key.split("/")
    if len(parts) == 5 and parts[0] == ROOT and parts[2] == "robot" and parts[4] == "state":
        return parts[3]
    return None


def parse_decision(key: str) -> str | None:
    """The robot id in a decision key, or None if the key is not one."""
    parts = key.split("/")
    if len(parts) == 5 and parts[0] == ROOT and parts[2] == "robot" and parts[4] == "decision":
        return parts[3]
    return None


def parse_event(key: str) -> str | None:
    """The source in an event key (``swarm/<run>/event/<source>``), or None.

    The key a message arrived on is who sent it (access control binds keys to
    certificates); a ``source`` field inside the message is only a claim.
    """
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[2] == "event":
        return parts[3]
    return None


def parse_alive(key: str) -> tuple[str, str | None] | None:
    """(role, robot id or None) of a liveliness key, or None."""
    parts = key.split("/")
    if len(parts) in (4, 5) and parts[0] == ROOT and parts[2] == "alive":
        return parts[3], (parts[4] if len(parts) == 5 else None)
    return None
