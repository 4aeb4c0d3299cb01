"""The distributed variant's step logic and loops, over the in-memory bus (no processes)."""

from __future__ import annotations

import dataclasses
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from coordinator.monitor import MonitorNode
from logs.replay import RunLog
from robot_agent.distributed import DistributedPlanner, NeighbourFeasibility, neighbours_within, per_robot_algorithm
from robot_agent.peer import PeerAgent
from swarm.app.sim import make_robot, simulate_distributed
from swarm.app.verify import check_distributed
from swarm.domain.clock import FakeClock
from swarm.domain.geometry import own_share
from swarm.domain.scenario import load_scenario
from transport.bus import MemoryBus, key_matches
from transport.messages import Coverage, Decision, Event, RobotState, decode

SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


def _state(rid: str, step: int, pose: tuple[float, float], polygon: np.ndarray = SQUARE) -> RobotState:
    return RobotState(robot_id=rid, step=step, pose=pose, polygon=polygon, t_ns=0)


def test_own_share_is_what_no_other_polygon_covers() -> None:
    right = SQUARE + [2.0, 0.0]  # overlaps the right half
    far = SQUARE + [100.0, 0.0]  # its bounding box misses: it takes no part
    assert own_share(SQUARE, []) == 16.0
    assert own_share(SQUARE, [right]) == pytest.approx(8.0)
    assert own_share(SQUARE, [right, far]) == pytest.approx(8.0)
    assert own_share(SQUARE, [SQUARE]) == pytest.approx(0.0)
    assert own_share(np.empty((0, 2)), [right]) == 0.0


def test_a_candidate_too_close_to_a_neighbour_is_infeasible() -> None:
    mission = load_scenario("convex").mission()
    keep = mission.separation + mission.max_step
    feasible = NeighbourFeasibility(SQUARE, mission, np.array([[2.0, 2.0]]), np.array([keep]))
    cands = np.array([[[2.0 + keep * 0.99, 2.0]], [[2.0 + keep * 1.01, 2.0]], [[0.05, 2.0]]])  # near, far enough, too near a wall
    assert feasible(cands).tolist() == [False, True, False]


def test_the_margin_grows_with_how_far_behind_a_neighbours_state_is() -> None:
    mission = load_scenario("convex").mission()
    s = mission.max_step
    assert DistributedPlanner(mission, "r1", lag=0).margin(10, 10) == s
    async_ = DistributedPlanner(mission, "r1", lag=1)
    assert [async_.margin(10, m) for m in (11, 10, 9)] == [s, 2 * s, 3 * s]


def test_neighbours_are_the_others_within_the_radius() -> None:
    own = _state("r1", 3, (0.0, 0.0))
    states = {"r1": own, "r2": _state("r2", 3, (3.0, 4.0)), "r3": _state("r3", 3, (6.0, 8.0))}
    assert sorted(neighbours_within(own, states, 5.0)) == ["r2"]
    assert sorted(neighbours_within(own, states, float("inf"))) == ["r2", "r3"]


def test_explore_has_no_per_robot_form() -> None:
    assert per_robot_algorithm("explore", explicit=False) == "cao"
    assert per_robot_algorithm("spsa", explicit=True) == "spsa"
    with pytest.raises(ValueError, match="no per-robot form"):
        per_robot_algorithm("explore", explicit=True)


def test_the_plan_does_not_depend_on_the_order_neighbours_arrived_in() -> None:
    mission = load_scenario("convex").mission()
    own = _state("r1", 0, (1.0, 1.0))
    a, b = _state("r2", 0, (3.0, 1.0), SQUARE + 1.0), _state("r3", 0, (1.0, 3.0), SQUARE - 0.5)
    one = DistributedPlanner(mission, "r1").plan(0, own, {"r2": a, "r3": b})
    two = DistributedPlanner(mission, "r1").plan(0, own, {"r3": b, "r2": a})
    assert np.array_equal(one[0], two[0]) and one[1] == two[1]


def _run_over_memory_bus(sc: Any) -> tuple[list[float], list[tuple[str, bytes]]]:
    hub = MemoryBus()
    seen: list[tuple[str, bytes]] = []
    hub.peer().subscribe("swarm/t/**", lambda key, payload: seen.append((key, payload)))
    mission, world = sc.mission(), sc.world()
    monitor = MonitorNode(mission, hub.peer(), run="t", startup_timeout=10)
    agents = [
        PeerAgent(
            make_robot(sc, i, world, clock=FakeClock()), DistributedPlanner(mission, r.id, lag=0), hub.peer(), run="t", team=sc.ids,
            iterations=sc.optimizer.iterations, lockstep=True, comm_radius=sc.comm_radius, wait_for=("coordinator",), startup_timeout=10, linger=0.1,
        )  # fmt: skip
        for i, r in enumerate(sc.robots)
    ]
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents]
    for t in threads:
        t.start()
    J = monitor.run()
    for t in threads:
        t.join(timeout=20)
        assert not t.is_alive()
    assert all(a.steps_done == sc.optimizer.iterations - 1 for a in agents)
    return J, seen


def _log_of(seen: list[tuple[str, bytes]]) -> RunLog:
    log = RunLog()
    for _, payload in seen:
        msg = decode(payload)
        if isinstance(msg, RobotState):
            log.states.setdefault(msg.step, {})[msg.robot_id] = msg
        elif isinstance(msg, Decision):
            log.decisions.setdefault(msg.robot_id, {})[msg.step] = msg
        elif isinstance(msg, Coverage):
            log.coverage[msg.step] = msg
    return log


def test_lockstep_peers_and_their_monitor_over_the_memory_bus_are_simulate_distributed_and_verify() -> None:
    sc = load_scenario("obstacles3").replace(algorithm="cao", iterations=30, seed=2)
    J, seen = _run_over_memory_bus(sc)
    assert J == simulate_distributed(sc).J
    log = _log_of(seen)
    rec = SimpleNamespace(path="memory", metadata={"scenario": {"toml": sc.text}, "run": {"seed": "2", "algorithm": "cao", "iterations": "30"}})
    result = check_distributed(rec, log)  # type: ignore[arg-type]
    assert result.ok and result.verified == 3 * 29, result.mismatch

    # One decision a femtometre off, then one naming a state nobody recorded: both are caught by robot and step.
    d = log.decisions["r2"][7]
    log.decisions["r2"][7] = dataclasses.replace(d, target=(d.target[0] + 1e-15, d.target[1]))
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert not bad.ok and bad.mismatch is not None and bad.mismatch.startswith("robot r2, step 7: recorded target")
    log.decisions["r2"][7] = dataclasses.replace(d, used=(("r1", 29),))
    del log.states[29]["r1"]
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert bad.mismatch == "robot r2, step 7: it used robot r1's state of step 29, which is not recorded"

    # Decisions missing from the record: named as such, also when a skip ahead follows them.
    log.decisions["r2"][7] = d
    for k in (10, 11, 12):
        del log.decisions["r2"][k]
    log.events.append(Event(kind="stale", source="r2", robot_id="r2", step=13, detail="fell behind: skipped steps 12-12, to the team's step 13"))
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert bad.mismatch is not None and bad.mismatch.startswith("robot r2: its decisions of steps 10-11 are not recorded"), bad.mismatch

    # A robot's own state missing (lost while it was frozen, say) though its decision was recorded.
    del log.states[3]["r1"]
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert bad.mismatch is not None and bad.mismatch.startswith("robot r1, step 3: its decision is recorded but not its state"), bad.mismatch
    assert "cannot be re-derived" in bad.mismatch


def test_with_a_communication_radius_robots_use_only_the_near_ones_and_peers_still_equal_the_simulation() -> None:
    sc = load_scenario("obstacles4").replace(algorithm="cao", iterations=60, seed=3)
    sc = dataclasses.replace(sc, comm_radius=2.5)
    J, seen = _run_over_memory_bus(sc)
    assert J == simulate_distributed(sc).J
    log = _log_of(seen)
    sizes = {len(d.used) for by_step in log.decisions.values() for d in by_step.values()}
    assert min(sizes) < len(sc.robots) - 1, sizes  # some robot was out of earshot of some other
    for rid, by_step in log.decisions.items():
        for k, d in by_step.items():
            own = log.states[k][rid].pose
            assert all(np.hypot(*np.subtract(log.states[s][j].pose, own)) <= 2.5 for j, s in d.used)


def test_simulate_distributed_is_reproducible_and_covers_more_than_it_started_with() -> None:
    sc = load_scenario("obstacles4").replace(algorithm="cao", iterations=120, seed=5)
    a, b = simulate_distributed(sc), simulate_distributed(sc)
    assert a.J == b.J and a.positions == b.positions
    assert a.J[-1] > a.J[0] + 0.2


class _SplitHub:
    """An in-memory bus that can be split in two sides and healed: a network partition, in one process.

    While split, nothing crosses between the sides and each side sees the
    other's liveliness tokens withdrawn, as Zenoh reports a lost link; a
    ``side=None`` endpoint (a spy) sees everything always.
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.subs: list[tuple[str | None, str, Any]] = []
        self.tokens: dict[object, tuple[str | None, str]] = {}
        self.watch: list[tuple[str | None, str, Any]] = []
        self.split = False

    def sees(self, a: str | None, b: str | None) -> bool:
        return not self.split or a is None or b is None or a == b

    def endpoint(self, side: str | None) -> _SplitBus:
        return _SplitBus(self, side)

    def cut(self, split: bool, *, announce: bool = True, forget: str | None = None) -> None:
        """Split or heal; ``announce=False`` heals without telling either side the other's tokens are back.

        ``forget``: healing, the bus also forgets that side's subscriptions, so
        its endpoints hear nothing until they subscribe again.
        """
        with self.lock:
            self.split = split
            if forget is not None:
                self.subs = [e for e in self.subs if e[0] != forget]
            watchers, tokens = list(self.watch), list(self.tokens.values())
        if not split and not announce:
            return
        for wside, expr, cb in watchers:
            for tside, key in tokens:
                if wside is not None and tside is not None and wside != tside and key_matches(expr, key):
                    cb(key, not split)


class _SplitBus:
    def __init__(self, hub: _SplitHub, side: str | None) -> None:
        self.hub, self.side = hub, side

    def publish(self, key: str, payload: bytes) -> None:
        with self.hub.lock:
            subs = [(cb, s) for s, expr, cb in self.hub.subs if key_matches(expr, key)]
        for cb, s in subs:
            if self.hub.sees(self.side, s):
                cb(key, bytes(payload))

    def subscribe(self, key_expr: str, callback: Any) -> Any:
        entry = (self.side, key_expr, callback)
        with self.hub.lock:
            self.hub.subs.append(entry)

        def close() -> None:
            with self.hub.lock:
                if entry in self.hub.subs:  # the bus may have forgotten it (cut)
                    self.hub.subs.remove(entry)

        return SimpleNamespace(close=close)

    def declare_token(self, key: str) -> Any:
        token = object()
        with self.hub.lock:
            self.hub.tokens[token] = (self.side, key)
            watchers = list(self.hub.watch)
        for s, expr, cb in watchers:
            if key_matches(expr, key) and self.hub.sees(self.side, s):
                cb(key, True)

        def drop() -> None:
            with self.hub.lock:
                gone = self.hub.tokens.pop(token, None)
                watchers = list(self.hub.watch)
            for s, expr, cb in watchers:
                if gone is not None and key_matches(expr, key) and self.hub.sees(self.side, s):
                    cb(key, False)

        return SimpleNamespace(close=drop)

    def watch_tokens(self, key_expr: str, callback: Any) -> Any:
        entry = (self.side, key_expr, callback)
        with self.hub.lock:
            self.hub.watch.append(entry)
            existing = [(s, k) for s, k in self.hub.tokens.values()]
        for s, key in existing:
            if key_matches(key_expr, key) and self.hub.sees(self.side, s):
                callback(key, True)
        return SimpleNamespace(close=lambda: self.hub.watch.remove(entry))

    def close(self) -> None:
        pass


@pytest.mark.parametrize(
    "announce, forget", [(True, None), (False, None), (False, "a")], ids=["tokens-announced", "tokens-not-announced", "subscriptions-lost"]
)
def test_a_partitioned_team_keeps_covering_on_both_sides_and_hears_itself_again_once_healed(announce: bool, forget: str | None) -> None:
    """Healed, everyone uses everyone again, also when the bus never says the other side's tokens are back or forgets its subscriptions.

    Over real Zenoh a robot cut off for 3 s once heard none of the others'
    tokens again after the heal, and went on alone beside them; one, a client
    of a router, once heard no state at all for the rest of the run.
    """
    import time

    sc = load_scenario("convex").replace(algorithm="cao", iterations=100_000, seed=4)
    hub = _SplitHub()
    decisions: list[Decision] = []
    hub.endpoint(None).subscribe("swarm/t/robot/*/decision", lambda key, payload: decisions.append(Decision.from_msgpack(payload)))
    mission, world = sc.mission(), sc.world()
    sides = {"r1": "a", "r2": "a", "r3": "b", "r4": "b"}
    agents = {
        r.id: PeerAgent(
            make_robot(sc, i, world, clock=FakeClock()), DistributedPlanner(mission, r.id), hub.endpoint(sides[r.id]), run="t", team=sc.ids,
            iterations=sc.optimizer.iterations, wait_for=(), startup_timeout=10, max_age=0.5, listen_again=0.3,
        )  # fmt: skip
        for i, r in enumerate(sc.robots)
    }
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents.values()]
    for t in threads:
        t.start()

    def steps_at_least(n: int) -> None:
        deadline = time.monotonic() + 60
        while min(a.steps_done for a in agents.values()) < n:
            assert time.monotonic() < deadline, {r: a.steps_done for r, a in agents.items()}
            time.sleep(0.01)

    steps_at_least(40)
    hub.cut(True)
    split_at = {r: a.steps_done for r, a in agents.items()}
    steps_at_least(max(split_at.values()) + 150)
    during = {r: a.core.motion.position().copy() for r, a in agents.items()}
    hub.cut(False, announce=announce, forget=forget)
    time.sleep(1.5)  # longer than the silence after which a robot that hears no one subscribes again (2 age bounds)
    healed_at = max(a.steps_done for a in agents.values())
    steps_at_least(healed_at + 100)
    for a in agents.values():
        a.iterations = 0  # end the run: each stops at its next step
    for t in threads:
        t.join(timeout=20)
        assert not t.is_alive()

    mine = {r: [d for d in decisions if d.robot_id == r] for r in sides}
    for rid, side in sides.items():
        split = [d for d in mine[rid] if split_at[rid] + 20 <= d.step <= split_at[rid] + 140]
        # Both sides went on deciding while split, each from its own side only, and moved.
        assert len(split) > 100, (rid, len(split))
        assert all({sides[j] for j, _ in d.used} <= {side} for d in split), rid
        assert any(d.used for d in split), rid  # the two of a side still heard each other
        healed = [d for d in mine[rid] if d.step > healed_at + 20]
        assert any({sides[j] for j, _ in d.used} == {"a", "b"} for d in healed), rid  # and everyone again once healed
        assert not np.array_equal(during[rid], sc.robots[list(sides).index(rid)].start)


def test_a_robot_that_waited_long_for_its_team_at_start_up_does_not_take_that_for_a_silence() -> None:
    """Hearing no one for ``listen_again`` s makes a robot subscribe again; the start-up wait must not count."""
    import time

    sc = load_scenario("convex").replace(algorithm="cao", iterations=60, seed=4)
    hub = _SplitHub()
    events: list[Event] = []
    hub.endpoint(None).subscribe("swarm/t/event/*", lambda key, payload: events.append(Event.from_msgpack(payload)))
    mission, world = sc.mission(), sc.world()
    agents = [
        PeerAgent(
            make_robot(sc, i, world, clock=FakeClock()), DistributedPlanner(mission, r.id), hub.endpoint("a"), run="t", team=sc.ids,
            iterations=sc.optimizer.iterations, wait_for=(), startup_timeout=10, max_age=0.2, listen_again=0.2,
        )  # fmt: skip
        for i, r in enumerate(sc.robots)
    ]
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents]
    threads[0].start()
    time.sleep(1.0)  # the others start a second later: five times listen_again
    for t in threads[1:]:
        t.start()
    for t in threads:
        t.join(timeout=30)
        assert not t.is_alive()
    assert all(a.steps_done == sc.optimizer.iterations - 1 for a in agents)
    assert [e.detail for e in events if e.kind == "waiting"] == []


class _LinkedBus(MemoryBus):
    """A memory bus that always has a link and counts the new sessions asked of it (a Reopenable)."""

    def __init__(self) -> None:
        super().__init__()
        self.reopened = 0

    def linked(self) -> bool:
        return True

    def reopen(self) -> bool:
        self.reopened += 1
        return True


def test_a_silence_that_ends_in_its_grace_leaves_the_next_one_a_grace_of_its_own() -> None:
    """Heard again while the link grace runs, a robot starts the next silence's grace afresh rather than reopen at once."""
    import time

    from robot_agent.peer import _LINK_GRACE

    sc = load_scenario("convex").replace(algorithm="cao", iterations=10, seed=4)
    bus = _LinkedBus()
    agent = PeerAgent(
        make_robot(sc, 0, sc.world(), clock=FakeClock()), DistributedPlanner(sc.mission(), "r1"), bus, run="t", team=sc.ids,
        iterations=10, wait_for=(), listen_again=0.1,
    )  # fmt: skip
    agent._heard_any = time.monotonic() - 10  # a silence: the grace starts, no new session yet
    agent._check_hearing(3)
    assert bus.reopened == 0
    agent._take(("state", ("swarm/t/robot/r2/state", _state("r2", 3, (1.0, 1.0)).to_msgpack())))  # heard again
    time.sleep(_LINK_GRACE + 0.1)
    agent._heard_any = time.monotonic() - 10  # a new silence, longer ago than a grace after the first began
    agent._check_hearing(4)
    assert bus.reopened == 0
    time.sleep(_LINK_GRACE + 0.1)
    agent._check_hearing(5)  # its own grace over: now a new session
    assert bus.reopened == 1


def test_a_robot_woken_behind_takes_in_the_states_still_arriving_and_skips_once_to_the_teams_step() -> None:
    """Woken from a freeze, its first look at the inbox shows the team at step 12; the rest, at 100, arrives 30 ms later."""
    import time

    sc = load_scenario("convex").replace(algorithm="cao", iterations=200, seed=4)
    agent = PeerAgent(
        make_robot(sc, 0, sc.world(), clock=FakeClock()), DistributedPlanner(sc.mission(), "r1"), MemoryBus(), run="t", team=sc.ids,
        iterations=200, wait_for=(),
    )  # fmt: skip
    agent._alive = {"r2"}
    agent._periods = [0.03] * 10
    put = agent.inbox.callback("state")
    put("swarm/t/robot/r2/state", _state("r2", 12, (1.0, 1.0)).to_msgpack())

    def backlog() -> None:
        time.sleep(0.03)
        for k in range(13, 101):
            put("swarm/t/robot/r2/state", _state("r2", k, (1.0, 1.0)).to_msgpack())

    t = threading.Thread(target=backlog)
    t.start()
    try:
        assert agent._catch_up(5) == 100
    finally:
        t.join()
    assert agent._catch_up(100) == 100
    assert agent.drops["steps_skipped"] == 95


def _drive_alone(share_side: Any, steps: int, seed: int = 3) -> tuple[DistributedPlanner, list[np.ndarray], list[bool]]:
    """A robot alone, its polygon a square about it whose side is ``share_side(pose)``; it goes where it decides."""
    sc = load_scenario("convex").replace(algorithm="cao", iterations=10_000, seed=seed)
    planner = DistributedPlanner(sc.mission(), "r1", lag=0)
    x = np.array([5.0, 5.0])
    path, tripping = [x], []
    for k in range(steps):
        half = share_side(x) / 2
        square = x + np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        x, _ = planner.plan(k, _state("r1", k, (float(x[0]), float(x[1])), square), {})
        path.append(x)
        tripping.append(planner._trip is not None)
    return planner, path, tripping


def test_a_settled_robot_trips_out_and_comes_back_when_the_place_it_left_was_better() -> None:
    home = np.array([5.0, 5.0])
    planner, path, tripping = _drive_alone(lambda p: 3.0 - 0.5 * min(float(np.hypot(*(p - home))), 1.5), 400)
    trips = [k for k in range(1, len(tripping)) if tripping[k] and not tripping[k - 1]]
    assert trips, "it never set out"
    k = trips[0]
    far = max(float(np.hypot(*(p - path[k]))) for p in path[k : k + 30])
    assert 0.9 <= far <= 3.0 + 1e-9  # a trip of 1-3 m
    end = next(j for j in range(k, len(tripping)) if not tripping[j])
    assert np.hypot(*(path[end] - path[k])) <= planner.mission.max_step  # and back where it set out from


def test_a_robot_that_finds_a_better_place_on_its_trip_stays_there() -> None:
    home = np.array([5.0, 5.0])
    planner, path, tripping = _drive_alone(lambda p: 3.0 - 0.8 * float(np.hypot(*(p - home))) if np.hypot(*(p - home)) < 1.0 else 4.0, 400)
    trips = [k for k in range(1, len(tripping)) if tripping[k] and not tripping[k - 1]]
    assert trips, "it never set out"
    k = trips[0]
    assert np.hypot(*(path[k] - home)) < 0.5  # it had settled at the peak of the inner square
    end = next(j for j in range(k, len(tripping)) if not tripping[j])
    assert np.hypot(*(path[end] - path[k])) >= 0.9  # it stayed away: the square there is bigger
    assert np.hypot(*(path[-1] - home)) >= 0.9


def test_trips_are_re_derived_by_the_check_like_every_other_decision(monkeypatch: pytest.MonkeyPatch) -> None:
    trips: list[int] = []
    trip_step = DistributedPlanner._trip_step

    def counted(self: DistributedPlanner, step: int, own: RobotState, used: list[RobotState]) -> Any:
        out = trip_step(self, step, own, used)
        trips.append(out is not None)
        return out

    monkeypatch.setattr(DistributedPlanner, "_trip_step", counted)
    sc = load_scenario("obstacles3").replace(algorithm="cao", iterations=200, seed=1)
    J, seen = _run_over_memory_bus(sc)
    assert sum(trips) >= 10, "no trip made: the check below would not cover them"
    monkeypatch.setattr(DistributedPlanner, "_trip_step", trip_step)
    assert J == simulate_distributed(sc).J
    rec = SimpleNamespace(path="memory", metadata={"scenario": {"toml": sc.text}, "run": {"seed": "1", "algorithm": "cao", "iterations": "200"}})
    result = check_distributed(rec, _log_of(seen))  # type: ignore[arg-type]
    assert result.ok and result.verified == 3 * 199, result.mismatch
