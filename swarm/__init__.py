"""swarm: cooperative visual coverage with a team of robots (CAO / SPSA over Zenoh).

Two floors: :mod:`swarm.domain` is the ground everything stands on (scenario,
geometry, feasibility, optimizer protocol, seeded streams, errors);
:mod:`swarm.app` is the face that wires the roles together (CLI, launcher,
simulator, pytest plug-in, certificates). This package re-exports the ground's
public names.
"""

from swarm.domain import *  # noqa: F403
from swarm.domain import __all__ as _ground

__all__ = list(_ground)
