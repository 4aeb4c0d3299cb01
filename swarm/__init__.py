"""swarm: cooperative visual coverage with a team of robots (CAO / SPSA over Zenoh).

Two floors: :mod:`swarm.domain` is the ground everything stands on (scenario,
geometry, feasibility, optimizer protocol, seeded streams, errors);
:mod:`swarm.app` is the face that wires the roles together (CLI, launcher,
simulator, pytest plug-in, certificates). This package re-exports the ground's
public names.
"""

import os

# OpenBLAS (numpy's BLAS) keeps its idle worker threads spinning for about 2**28 cycles
# after every call. In a coordinator that calls BLAS at every step, that worker burnt
# 56% of a core while the main thread waited for the robots, on a machine of 2 cores
# shared by M + 3 processes. 4 (the least OpenBLAS accepts) makes idle workers sleep at
# once. The results do not change: the threads and their split of the work are the same.
# Set before numpy is first imported, and only if the user has not chosen otherwise.
os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "4")

from swarm.domain import *  # noqa: E402, F403
from swarm.domain import __all__ as _ground  # noqa: E402

__all__ = list(_ground)
