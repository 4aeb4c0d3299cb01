"""swarm: cooperative visual coverage with a team of robots (CAO / SPSA over Zenoh).

Two floors: :mod:`swarm.domain` is the ground everything stands on (scenario,
geometry, feasibility, optimizer protocol, seeded streams, errors);
:mod:`swarm.app` is the face that wires the roles together (CLI, launcher,
simulator, pytest plug-in, certificates). This package re-exports the ground's
most used names.
"""

from swarm.domain import (
    Feasibility,
    LogError,
    Mission,
    Optimizer,
    ProtocolError,
    Scenario,
    ScenarioError,
    SwarmError,
    TransportError,
    __version__,
    builtin_names,
    load_scenario,
    make_optimizer,
    optimizer_names,
)

__all__ = [
    "__version__",
    "SwarmError",
    "ScenarioError",
    "ProtocolError",
    "TransportError",
    "LogError",
    "Scenario",
    "Mission",
    "load_scenario",
    "builtin_names",
    "Feasibility",
    "Optimizer",
    "make_optimizer",
    "optimizer_names",
]
