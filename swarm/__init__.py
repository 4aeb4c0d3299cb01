"""swarm: cooperative visual coverage with a team of robots (CAO / SPSA over Zenoh)."""

__version__ = "0.1.0"
__all__ = ["__version__"]
