"""The public surface of each package grows on purpose: these lists change with the API."""

import importlib

import pytest

GROUND = ["Feasibility", "LogError", "Mission", "Optimizer", "ProtocolError", "Scenario", "ScenarioError", "SwarmError", "TransportError"]
GROUND += ["__version__", "builtin_names", "load_scenario", "make_optimizer", "optimizer_names"]
EXPORTS = {
    "swarm": GROUND,
    "swarm.domain": GROUND,
    "transport": ["Bus", "Event", "MemoryBus", "RobotState", "Targets", "decode"],
    "coordinator": ["Baseline", "CAO", "CoordinatorCore", "Explorer", "Hybrid", "SPSA"],
    "robot_agent": ["LocalPlanner", "Motion", "Reading", "RobotAgent", "RobotCore", "Sensor", "SimMotion", "SimSensor"],
    "logs": ["Recorded", "Recorder", "Recording", "read_recording"],
}


@pytest.mark.parametrize("package", sorted(EXPORTS))
def test_exported_members(package):
    mod = importlib.import_module(package)
    assert sorted(mod.__all__) == sorted(EXPORTS[package])
    for name in mod.__all__:
        assert hasattr(mod, name), name


def test_builtin_optimizers_register_through_the_entry_point_group():
    from importlib import metadata

    from coordinator import CAO, SPSA, Baseline, Hybrid
    from swarm import load_scenario, make_optimizer, optimizer_names

    eps = {ep.name: ep for ep in metadata.entry_points(group="swarm.optimizers")}
    assert {"cao", "spsa", "hybrid", "baseline"} <= set(optimizer_names()) == set(eps)
    assert {n: eps[n].load() for n in ("cao", "spsa", "hybrid", "baseline")} == {"cao": CAO, "spsa": SPSA, "hybrid": Hybrid, "baseline": Baseline}
    assert isinstance(make_optimizer(load_scenario("convex").mission(), "spsa"), SPSA)


def test_an_unknown_algorithm_names_the_installed_ones():
    from swarm import SwarmError, load_scenario, make_optimizer

    with pytest.raises(SwarmError, match=r"unknown algorithm 'nope'; installed: baseline, cao, .*spsa"):
        make_optimizer(load_scenario("convex").mission(), "nope")
