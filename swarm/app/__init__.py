"""The face: the ``swarm`` CLI, the launcher, the single-process simulator, the pytest plug-in, certificates.

It is the only place that wires the roles (robot agents, coordinator, recorder) together.
"""
