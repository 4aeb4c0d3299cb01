import pytest


@pytest.mark.integration
def test_convex_swarm_covers_the_square(swarm_run):
    with swarm_run("convex", iterations=60, seed=1) as swarm:
        summary = swarm.wait()  # 1 recorder, 1 coordinator, 4 robot processes
    assert summary["J"][-1] > summary["J"][0] + 0.3
    states = [m for m in swarm.recording().messages if m.kind == "robot_state"]
    assert len(states) == 4 * 60  # one state per robot per step, all recorded
