"""The project's exception hierarchy.

Every error a user can cause derives from :class:`SwarmError` and formats its
own message naming the offending file, field and value, so the CLI can print
it as-is and exit with status 2 instead of a traceback.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["SwarmError", "ScenarioError", "ProtocolError", "TransportError", "LogError"]


class SwarmError(Exception):
    """Root of every error this project raises on purpose."""


class ScenarioError(SwarmError):
    """A scenario file (or built-in name) that cannot be used.

    ``problems`` holds one line per problem found, each already naming the
    field and the value; ``source`` is the file (or built-in name).
    """

    def __init__(self, source: str, problems: Sequence[str]) -> None:
        self.source = source
        self.problems = list(problems)
        if len(self.problems) == 1:  # one problem, one line
            super().__init__(f"{source}: {self.problems[0]}")
            return
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problems:\n{lines}")


class ProtocolError(SwarmError):
    """A message on the bus that does not decode or validate.

    ``reason`` is a short stable tag (``"garbage"``, ``"schema_version"``,
    ``"non_finite"``, ...) used to count rejected messages by cause.
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


class TransportError(SwarmError):
    """The bus could not be opened or configured (bad endpoint, config file)."""


class LogError(SwarmError):
    """A recording that cannot be read or does not hold what is needed."""
