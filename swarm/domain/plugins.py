"""Optimizers installed in this environment, found through an entry-point group.

The group is ``swarm.optimizers``: each entry point maps an algorithm name to a
factory taking the :class:`~swarm.domain.scenario.Mission` and returning an
object with the :class:`~swarm.domain.optimizer.Optimizer` protocol's methods.
The built-ins register there in this project's ``pyproject.toml``; any
installed package can add its own the same way (see the README). This module
imports nothing of ours but the errors: it loads what the group names, so the
registry never imports the modules that register in it.
"""

from __future__ import annotations

from functools import cache
from importlib import metadata
from typing import Any

from swarm.domain.errors import SwarmError

__all__ = ["ENTRY_POINT_GROUP", "UnknownOptimizer", "optimizer_names", "describe", "load_factory"]

ENTRY_POINT_GROUP = "swarm.optimizers"
_OWN_DISTRIBUTION = "swarm-coverage"  # this project: its entry points are the built-ins


class UnknownOptimizer(SwarmError):
    """An algorithm name that no installed package registers."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        self.known = known
        super().__init__(f"unknown algorithm {name!r}; installed: {', '.join(known) or 'none'} (see the entry-point group {ENTRY_POINT_GROUP!r})")


@cache
def _entry_points() -> dict[str, metadata.EntryPoint]:
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)  # the first distribution on sys.path wins, as for console scripts
    return found


def optimizer_names() -> list[str]:
    """The algorithm names installed in this environment, sorted."""
    return sorted(_entry_points())


@cache
def describe(name: str) -> str:
    """Where a third-party ``name`` comes from, ``"module:attr (distribution version)"``; ``""`` for a built-in."""
    ep = _entry_points()[name]
    dist = ep.dist
    if dist is not None and dist.name == _OWN_DISTRIBUTION:
        return ""
    return f"{ep.value} ({dist.name} {dist.version})" if dist is not None else ep.value


def load_factory(name: str) -> Any:
    """The callable registered as ``name``; :class:`UnknownOptimizer` names the installed ones."""
    eps = _entry_points()
    if name not in eps:
        raise UnknownOptimizer(name, optimizer_names())
    try:
        factory = eps[name].load()
    except Exception as exc:  # a broken third-party package must not look like our bug
        raise SwarmError(f"optimizer {name!r} ({eps[name].value}) failed to load: {type(exc).__name__}: {exc}") from exc
    if not callable(factory):
        raise SwarmError(f"optimizer {name!r} ({eps[name].value}) is not callable")
    return factory
