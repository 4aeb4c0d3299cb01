"""The public surface of each package grows on purpose: these lists change with the API."""

import importlib

import pytest

EXPORTS = {
    "swarm": ["LogError", "Mission", "ProtocolError", "Scenario", "ScenarioError", "SwarmError", "TransportError", "__version__", "builtin_names", "load_scenario"],
    "transport": ["Bus", "Event", "MemoryBus", "RobotState", "Targets", "decode"],
    "coordinator": ["CoordinatorCore", "Feasibility", "OPTIMIZERS", "Optimizer", "make_optimizer", "register"],
    "robot_agent": ["LocalPlanner", "Motion", "Reading", "RobotAgent", "RobotCore", "Sensor", "SimMotion", "SimSensor"],
    "logs": ["Recorded", "Recorder", "Recording", "read_recording"],
}


@pytest.mark.parametrize("package", sorted(EXPORTS))
def test_exported_members(package):
    mod = importlib.import_module(package)
    assert sorted(mod.__all__) == sorted(EXPORTS[package])
    for name in mod.__all__:
        assert hasattr(mod, name), name


def test_registered_optimizers():
    from coordinator import OPTIMIZERS, make_optimizer
    from swarm import load_scenario

    make_optimizer(load_scenario("convex").mission())  # imports the plug-ins
    assert {"cao", "spsa", "hybrid"} <= set(OPTIMIZERS)
