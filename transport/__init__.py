"""The bus: message types, key expressions, and the Zenoh implementation of the Bus seam."""

from transport.bus import Bus, MemoryBus
from transport.messages import Event, RobotState, Targets, decode

__all__ = ["Bus", "MemoryBus", "RobotState", "Targets", "Event", "decode"]
