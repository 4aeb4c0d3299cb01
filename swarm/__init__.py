"""swarm: cooperative visual coverage with a team of robots (CAO / SPSA over Zenoh)."""

__version__ = "0.1.0"

from swarm.errors import LogError, ProtocolError, ScenarioError, SwarmError, TransportError  # noqa: E402
from swarm.scenario import Mission, Scenario, builtin_names, load_scenario  # noqa: E402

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
]
