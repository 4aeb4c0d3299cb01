"""Explorer: map-free, deterministic, within the motion limit, better than CAO where CAO gets stuck."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coordinator import explore
from coordinator.explore import Explorer, LearnedMap
from swarm.domain.feasibility import Feasibility
from swarm.domain.optimizer import make_optimizer
from swarm.domain.geometry import visibility_polygon
from swarm.domain.scenario import Mission, SensorSettings, load_scenario
from swarm.app.sim import simulate


def _readings(name: str, x: np.ndarray) -> list[np.ndarray]:
    sc = load_scenario(name)
    world = sc.world()
    return [visibility_polygon(world, p, r) for p, r in zip(x, sc.ranges)]


def _drive(opt: Explorer, name: str, steps: int) -> list[np.ndarray]:
    """Run ``opt`` with exact sensing (the test holds the World, the optimizer never does)."""
    sc = load_scenario(name)
    x = sc.starts.copy()
    out = []
    for k in range(steps):
        polys = _readings(name, x)
        f = Feasibility.for_mission(polys, opt.mission)
        x_next = opt.propose(k, x, f)
        out.append(x_next)
        x = x_next
    return out


def test_registered_and_built_from_a_mission_only() -> None:
    mission = load_scenario("obstacles5").mission()
    opt = make_optimizer(dataclasses.replace(mission, optimizer=dataclasses.replace(mission.optimizer, algorithm="explore")))
    assert isinstance(opt, Explorer)
    assert isinstance(mission, Mission) and not hasattr(mission, "obstacles")


def test_same_inputs_give_identical_proposals() -> None:
    mission = load_scenario("obstacles3").mission()
    a = _drive(Explorer(mission), "obstacles3", 40)
    b = _drive(Explorer(mission), "obstacles3", 40)
    assert all(np.array_equal(p, q) for p, q in zip(a, b))


def test_works_from_a_mission_and_polygons_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario("obstacles5")
    world = sc.world()
    x = sc.starts
    polys = [visibility_polygon(world, p, r) for p, r in zip(x, sc.ranges)]
    mission = Mission(
        name="by-hand",
        seed=3,
        robots=sc.robots,
        optimizer=sc.optimizer,
        radius=sc.radius,
        free_area=world.area,
        bounds=(0.0, 0.0, 20.0, 20.0),
    )

    def no_map(*args: object, **kwargs: object) -> None:
        pytest.fail("Explorer touched the map")

    # From here on any use of the map model fails the test.
    monkeypatch.setattr("swarm.domain.geometry.World.__init__", no_map)
    monkeypatch.setattr("swarm.domain.geometry.visibility_polygon", no_map)
    monkeypatch.setattr("swarm.domain.scenario.Scenario.world", no_map)
    opt = Explorer(mission)
    y = opt.propose(0, x, Feasibility.for_mission(polys, mission))
    assert y.shape == x.shape and not np.array_equal(y, x)
    assert not hasattr(explore, "World") and not hasattr(explore, "visibility_polygon")


@pytest.mark.parametrize("noise", [0.0, 0.05])
def test_motion_limit_and_feasibility_on_every_step(noise: float) -> None:
    sc = load_scenario("obstacles5")
    sc = dataclasses.replace(sc, sensor=SensorSettings(noise, noise)).replace(algorithm="explore", iterations=60)
    seen: list[tuple[np.ndarray, Feasibility, np.ndarray]] = []
    original = Explorer.propose

    def spy(self: Explorer, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        out = original(self, step, positions, feasible)
        seen.append((positions.copy(), feasible, out.copy()))
        return out

    Explorer.propose = spy  # type: ignore[method-assign]
    try:
        simulate(sc)
    finally:
        Explorer.propose = original  # type: ignore[method-assign]
    assert len(seen) == 60
    moved = 0
    for x, f, y in seen:
        step = np.hypot(*(y - x).T)
        assert np.all(step <= 0.25 + 1e-9)
        if not np.array_equal(x, y):
            moved += 1
            assert f(y[None])[0]
    assert moved > 40


def test_learned_map_tells_walls_from_arcs_and_shadows() -> None:
    world = load_scenario("obstacles3").world()
    m = LearnedMap((0.0, 0.0, 20.0, 20.0), 0.2)
    p = np.array([2.0, 5.0])
    m.add(p, visibility_polygon(world, p, 7.0), 7.0)
    iy, ix, _ = m.cell(np.array([[4.0, 5.0], [2.0, 9.5], [8.3, 5.0], [0.05, 5.0], [2.0, 11.9]]))
    assert m.wall[iy[0], ix[0]]  # the obstacle's west face, 2 m away
    assert not m.wall[iy[1], ix[1]] and m.seen[iy[1], ix[1]]  # in the open, inside the range
    assert not m.seen[iy[2], ix[2]] and not m.wall[iy[2], ix[2]]  # in the obstacle's shadow
    assert m.wall[iy[3], ix[3]]  # the west boundary
    assert not m.wall[iy[4], ix[4]]  # on the range arc: no evidence of a wall


def test_a_wall_near_the_range_limit_is_a_wall_not_the_range_arc() -> None:
    # A robot 2.9 m from a wall with a 3 m range sees a 1.5 m chord of it with both ends
    # within the arc slack of r; the arc itself is the short 1-degree chords either side.
    world = load_scenario("convex").world()  # the square (0, 0)-(10, 10)
    p = np.array([5.0, 7.1])
    m = LearnedMap((0.0, 0.0, 10.0, 10.0), 0.2)
    m.add(p, visibility_polygon(world, p, 3.0), 3.0)
    iy, ix, _ = m.cell(np.array([[5.0, 9.99], [5.0, p[1] - 2.95], [p[0] + 2.95, p[1]]]))
    assert m.wall[iy[0], ix[0]]  # the wall straight ahead, 2.9 m away
    assert not m.wall[iy[1], ix[1]] and not m.wall[iy[2], ix[2]]  # the range arc behind and beside


def test_a_ray_grazing_a_wall_goes_on_and_one_crossing_it_stops() -> None:
    # The learned wall along y = 0 is a row of cells 0.2 m deep; the wall itself is their
    # lower edge. A ray along it from inside that row sees on (with wall_lines), one that
    # crosses it does not.
    world = load_scenario("convex").world()  # the square (0, 0)-(10, 10)
    opt = Explorer(dataclasses.replace(load_scenario("convex").mission(), bounds=(-2.0, -2.0, 12.0, 12.0)))
    opt.wall_lines = True
    m = opt.map
    p = np.array([5.0, 5.0])
    m.add(p, visibility_polygon(world, p, 20.0), 20.0)
    rays = explore._Rays(3.0, m.h)
    (gy, gx), (by, bx), (cy, cx) = np.stack(m.cell(np.array([[3.5, 0.1], [1.5, -0.5], [0.05, 0.05]]))[:2], axis=1)
    assert m.wall[gy, gx] and opt.blocking()[gy, gx] == 1 and opt.blocking()[cy, cx] == 3  # a room's corner
    view = rays.masks(m, opt.blocking(), np.array([[1.0, 0.1], [1.5, 1.0]])).reshape(2, m.ny, m.nx)
    assert view[0, gy, gx]  # 2.5 m along the wall, grazing it
    assert not view[1, by, bx]  # 0.5 m behind the wall
    opt.wall_lines = False
    whole = rays.masks(m, opt.blocking(), np.array([[1.0, 0.1]])).reshape(m.ny, m.nx)
    assert not whole[gy, gx]  # every wall cell blocking: the ray stops in the row at once


def test_from_a_door_in_a_thin_wall_the_model_sees_along_the_wall_into_both_rooms() -> None:
    # A 0.1 m wall at y = 5 with a door at 4 < x < 5.5, seen from both rooms and from the
    # door. From the door, points 3.75 m along the wall either side of it are truly seen
    # (the rays clear the jamb); the point in the wall's own line is not. Every wall cell
    # blocking whole (wall_lines off), the two rows of wall cells stop those rays.
    walls = (np.array([[0.0, 4.95], [4.0, 4.95], [4.0, 5.05], [0.0, 5.05]]), np.array([[5.5, 4.95], [10.0, 4.95], [10.0, 5.05], [5.5, 5.05]]))
    sc = dataclasses.replace(load_scenario("convex"), obstacles=walls)
    world = sc.world()
    door = np.array([4.75, 5.0])
    q = np.array([[1.0, 4.5], [1.0, 5.5], [1.0, 5.0], [2.0, 3.0]])
    views = {}
    for on in (True, False):
        opt = Explorer(sc.mission())
        opt.wall_lines = on
        for p in ([2.0, 2.0], [2.0, 8.0], [8.0, 2.0], door):
            opt.map.add(np.asarray(p), visibility_polygon(world, np.asarray(p), 6.0), 6.0)
        iy, ix, _ = opt.map.cell(q)
        views[on] = explore._Rays(6.0, opt.map.h).masks(opt.map, opt.blocking(), door[None])[0].reshape(opt.map.ny, opt.map.nx)[iy, ix].tolist()
    assert views[True] == [True, True, False, True]
    assert views[False] == [False, False, False, True]


def test_a_one_cell_gap_in_the_learned_walls_is_no_door() -> None:
    # Seen free space left of a wall at x = 5 whose last cell at the top was never seen:
    # the unknown region right of the wall is not worth exploring through that gap,
    # but one behind a 1 m opening is.
    mission = load_scenario("convex").mission()
    opt = Explorer(mission)
    m = opt.map
    for gap in (m.h, 1.0):
        m.seen[:] = False
        m.wall[:] = False
        opt.dead[:] = False
        left = m.xc < 5.0 - m.h
        m.seen[:, left] = True
        wall_x = int(np.argmin(np.abs(m.xc - 5.0)))
        m.wall[m.yc < m.yc[-1] + 0.5 * m.h - gap, wall_x] = True
        opt._values()
        assert opt._live is not None
        behind = opt._live[:, wall_x + 3 :].any()
        assert behind == (gap > 0.5), gap


def test_a_wall_smeared_by_range_noise_is_solid_only_where_it_is() -> None:
    # The same wall (y = 5) measured twice with range errors of +-0.05 m: each edge marks
    # its cells as wall, but the cells in front of the wall were also seen through.
    m = LearnedMap((0.0, 0.0, 10.0, 10.0), 0.2)
    robot = np.array([5.0, 1.0])
    for top in (5.05, 4.95):
        m.add(robot, np.array([[0.0, 0.0], [10.0, 0.0], [10.0, top], [0.0, top]]), 20.0)
    front, wall = m.cell(np.array([[5.0, 4.9], [5.0, 5.1]]))[:2]
    assert m.wall[front[0], wall[0]] and m.wall[front[1], wall[1]]  # both rows crossed by a wall edge
    assert not m.solid()[front[0], wall[0]]  # seen through twice, crossed once: free
    assert m.solid()[front[1], wall[1]]  # never seen through: the wall
    assert m.copy().solid().tolist() == m.solid().tolist()


def test_refinement_keeps_only_what_measured_better(monkeypatch: pytest.MonkeyPatch) -> None:
    # Once at its targets the team tries one robot's move per step; the configuration it
    # refines (the base) changes only to a try whose measured J was higher, one robot moved.
    sc = load_scenario("obstacles3").replace(algorithm="explore", iterations=160)
    accepted: list[tuple[float, float]] = []
    original = Explorer._refine

    def spy(self: Explorer, step: int, x: np.ndarray, feasible: Feasibility) -> np.ndarray | None:
        before = None if self._base is None else (self._base.copy(), self._base_J)
        out = original(self, step, x, feasible)
        if before is not None and self._base is not None and not np.array_equal(before[0], self._base):
            moved = np.hypot(*(self._base - before[0]).T)
            assert np.count_nonzero(moved) == 1 and moved.max() <= self.max_step + 1e-9, moved
            accepted.append((before[1], self._base_J))
        return out

    monkeypatch.setattr(Explorer, "_refine", spy)
    simulate(sc)
    assert accepted, "no try was ever kept"
    assert all(new > old for old, new in accepted), accepted


def test_for_team_keeps_the_map() -> None:
    sc = load_scenario("obstacles5")
    mission = sc.mission()
    opt = Explorer(mission)
    _drive(opt, "obstacles5", 20)
    smaller = dataclasses.replace(mission, robots=mission.robots[1:])
    sub = opt.for_team(smaller)
    assert sub.ids == tuple(r.id for r in mission.robots[1:])
    assert np.array_equal(sub.map.seen, opt.map.seen) and sub.map.seen is not opt.map.seen
    x = sc.starts[1:]
    y = sub.propose(20, x, Feasibility.for_mission(_readings("obstacles5", sc.starts)[1:], smaller))
    assert y.shape == (4, 2)


def test_beats_cao_on_obstacles3() -> None:
    sc = load_scenario("obstacles3").replace(iterations=200)
    J_explore = simulate(sc.replace(algorithm="explore")).J[-1]
    J_cao = simulate(sc.replace(algorithm="cao")).J[-1]
    # The oracle reaches 0.524; in this 200-step mission explore about 0.50, CAO about 0.41.
    assert J_explore > 0.48 and J_explore > J_cao + 0.06


def test_components_are_four_connected() -> None:
    mask = np.array(
        [
            [1, 1, 0, 0, 1],
            [0, 1, 0, 0, 1],
            [0, 0, 1, 0, 0],
            [1, 0, 0, 0, 1],
        ],
        dtype=bool,
    )
    labels, sizes = explore._components(mask)
    assert sorted(sizes.tolist()) == [1, 1, 1, 2, 3]  # the diagonal neighbour (2, 2) is a component of its own
    assert labels[0, 0] == labels[1, 1] != labels[2, 2]
    assert (labels[~mask] == 0).all() and (labels[mask] > 0).all()


def _corridor(door: tuple[float, float]) -> tuple[Explorer, np.ndarray]:
    """A seen corridor (y 1-3) walled all round but for a door in its north wall; unseen beyond.

    The walls are one cell thick, as a wall edge is rasterised: the unseen room touches
    the corridor's wall everywhere, and opens onto the corridor only at the door.
    """
    sc = load_scenario("convex")
    robots = tuple(dataclasses.replace(r, range=2.0) for r in sc.robots[:2])
    mission = Mission(name="corridor", seed=1, robots=robots, optimizer=sc.optimizer, radius=0.3, free_area=60.0, bounds=(0.0, 0.0, 20.0, 10.0))
    opt = Explorer(mission)
    m = opt.map
    X, Y = np.meshgrid(m.xc, m.yc)
    inside = (X > 0.6) & (X < 19.4) & (Y > 1.0) & (Y < 3.0)
    wall = ~inside & (X > 0.4) & (X < 19.6) & (Y > 0.8) & (Y < 3.2)
    wall &= ~((X > door[0]) & (X < door[1]) & (Y > 3.0))
    door_cells = (X > door[0]) & (X < door[1]) & (Y >= 3.0) & (Y < 3.2)
    m.seen[:] = inside | wall | door_cells
    m.wall[:] = wall
    m.wall_hits[wall] = 1
    x = np.array([[2.0, 2.0], [10.0, 2.0]])
    return opt, x


def _send(opt: Explorer, x: np.ndarray, step: int) -> dict[int, np.ndarray]:
    m = opt.map
    opt._values()
    trav = opt._traversable(x)
    reach = [explore._geodesic(trav, (int(iy), int(ix))) * m.h for iy, ix in zip(*m.cell(x)[:2])]
    return opt._explorers(x, trav, reach, opt.horizon - step, {0, 1})


def test_the_nearest_robot_is_sent_to_the_door_not_to_the_wall_behind_which_the_unseen_room_lies() -> None:
    opt, x = _corridor(door=(15.0, 16.5))
    sent = _send(opt, x, step=0)
    assert list(sent) == [1]
    t = sent[1]
    # On the corridor side of the door, within reach of it: not below the wall nearest to
    # the robot (x = 10), which the unseen room also touches.
    assert 14.0 < t[0] < 17.5 and 1.0 < t[1] < 3.0


def test_no_frontier_journey_that_would_end_after_the_exploration_budget() -> None:
    opt, x = _corridor(door=(15.0, 16.5))
    late = int(opt.explore_budget * opt.horizon) - 5  # 5 steps left: the 5 m journey takes 20
    assert _send(opt, x, step=late) == {}
    assert _send(opt, x, step=late - 40) != {}


def test_placement_restarts_never_lose_to_the_plain_greedy() -> None:
    sc = load_scenario("obstacles5")
    opt = Explorer(sc.mission())
    _drive(opt, "obstacles5", 30)
    m = opt.map
    x = opt._x
    trav = opt._traversable(x)
    values = opt._values()
    cells = np.argwhere(trav)[::7]
    cand = np.stack([m.xc[cells[:, 1]], m.yc[cells[:, 0]]], axis=1)
    masks = {r: opt._cell_masks(r, m.wall, cells) for r in opt._rays}
    fm = {r: mk.astype(np.float32) for r, mk in masks.items()}
    sep = sc.mission().separation + 0.05
    plain = opt._search(cand, masks, fm, values, sep, [None])
    gens = [np.random.default_rng(k) for k in range(6)]
    best = opt._search(cand, masks, fm, values, sep, [None, *gens])
    assert opt._covered(best[1], values) >= opt._covered(plain[1], values)
    # The one kept is the best of those searched: each restart alone is no better.
    for g in [np.random.default_rng(k) for k in range(6)]:
        alone = opt._search(cand, masks, fm, values, sep, [g])
        assert opt._covered(alone[1], values) <= opt._covered(best[1], values) + 1e-3
    assert np.min(np.hypot(*(best[0][:, None, :] - best[0][None, :, :]).transpose(2, 0, 1)) + np.eye(len(x)) * 99) >= sep - 1e-9


def _two_doors() -> tuple[Explorer, np.ndarray]:
    """The corridor of ``_corridor`` with a door at each end; two robots in the middle, the west door nearer."""
    opt, _ = _corridor(door=(2.0, 3.5))
    m = opt.map
    X, Y = np.meshgrid(m.xc, m.yc)
    east = (X > 16.5) & (X < 18.0) & (Y >= 3.0) & (Y < 3.2)
    m.wall[east] = False
    m.wall_hits[east] = 0
    return opt, np.array([[9.0, 2.0], [9.6, 2.0]])


def test_the_sweep_sends_the_team_through_both_doors_not_both_through_the_nearer() -> None:
    opt, x = _two_doors()
    opt._plan(x, opt.mission.separation, step=0)
    assert opt._sweeping and not opt._holding.any()
    assert opt.targets is not None
    assert sorted(bool(t[0] < 9.3) for t in opt.targets) == [False, True]  # one each way
    assert all(1.0 < t[1] < 3.0 for t in opt.targets)  # in the corridor, by a door
    assert min(abs(t[0] - 2.75) for t in opt.targets) < 2.5 and min(abs(t[0] - 17.25) for t in opt.targets) < 2.5


def test_the_sweep_ends_at_its_budget_and_the_team_is_placed() -> None:
    opt, x = _two_doors()
    opt._plan(x, opt.mission.separation, step=int(opt.sweep_budget * opt.horizon))
    assert not opt._sweeping
    assert opt.targets is not None and opt.targets.shape == x.shape


def _crossed() -> tuple[Explorer, np.ndarray, np.ndarray, np.ndarray]:
    """Two robots of different ranges in open, seen space, each given the target by the other."""
    sc = load_scenario("convex")
    robots = (dataclasses.replace(sc.robots[0], range=2.0), dataclasses.replace(sc.robots[1], range=2.5))
    mission = Mission(name="open", seed=1, robots=robots, optimizer=sc.optimizer, radius=0.3, free_area=400.0, bounds=(0.0, 0.0, 20.0, 20.0))
    opt = Explorer(mission)
    opt.map.seen[:] = True
    x = np.array([[4.0, 4.0], [16.0, 16.0]])
    targets = np.array([[15.0, 15.0], [5.0, 5.0]])
    return opt, x, targets, opt._traversable(x)


def test_robots_of_different_ranges_swap_targets_when_that_costs_no_coverage() -> None:
    opt, x, targets, trav = _crossed()
    values = np.ones(opt.map.nx * opt.map.ny, dtype=np.float32)
    out = opt._assign(x, targets, trav, values, opt.map.wall)
    assert np.array_equal(out, targets[::-1])  # each to the target near it
    assert np.array_equal(opt._assign(x, targets, trav), targets)  # without values: equal ranges only


def test_robots_of_different_ranges_keep_targets_that_only_the_longer_range_covers() -> None:
    opt, x, targets, trav = _crossed()
    m = opt.map
    d = np.hypot(m.xc[None, :] - 5.0, m.yc[:, None] - 5.0)
    values = ((d > 2.1) & (d < 2.4)).reshape(-1).astype(np.float32)  # a ring only the 2.5 m robot sees from (5, 5)
    out = opt._assign(x, targets, trav, values, m.wall)
    assert np.array_equal(out, targets)


def test_the_sweep_ends_when_the_placement_could_no_longer_be_reached_in_time() -> None:
    opt, x = _two_doors()
    opt.sweep_budget = 1.0  # only the arrival rule can end it
    early = int(0.1 * opt.horizon) + 1
    opt._plan(x, opt.mission.separation, step=early)
    assert opt._sweeping
    opt, x = _two_doors()
    opt.sweep_budget = 1.0
    opt._plan(x, opt.mission.separation, step=int(opt.sweep_arrive * opt.horizon) - 2)  # 2 steps: no journey ends in time
    assert not opt._sweeping


@pytest.mark.parametrize(("new", "goes_on"), [(0.015, True), (0.005, False)])
def test_a_sweep_seeing_little_while_it_travels_goes_on_and_one_seeing_nothing_ends(new: float, goes_on: bool) -> None:
    """A team in a corridor sees little new while it travels to the rooms beyond (office1 of the
    tuning set with noise: 1.7% of the area in 24 steps, at 18% seen): not a sweep that stopped paying."""
    opt, x = _two_doors()
    opt.sweep_budget = opt.sweep_arrive = 1.0  # only the rate rule can end it
    step = 40
    opt._seen_log.append((step - opt.sweep_window, opt.map.seen_area - new * opt.mission.free_area))
    opt._plan(x, opt.mission.separation, step=step)
    assert opt._sweeping is goes_on


def test_a_team_formed_during_the_sweep_sweeps_on_from_the_learned_map() -> None:
    opt, x = _two_doors()
    opt._plan(x, opt.mission.separation, step=0)
    assert opt._sweeping
    # One more robot joins at step 10: the new team keeps what was seen and sweeps both doors.
    joined = dataclasses.replace(opt.mission.robots[1], id="r9")
    team = dataclasses.replace(opt.mission, robots=(*opt.mission.robots, joined))
    sub = opt.for_team(team)
    assert np.array_equal(sub.map.seen, opt.map.seen) and np.array_equal(sub.map.wall, opt.map.wall)
    x3 = np.vstack([x, [[10.2, 2.0]]])
    sub._plan(x3, team.separation, step=10)
    assert sub._sweeping and sub.targets is not None
    assert any(t[0] < 5.0 for t in sub.targets) and any(t[0] > 14.5 for t in sub.targets)
    # Formed after the sweep's budget, a team is placed at once.
    late = opt.for_team(team)
    late._plan(x3, team.separation, step=int(late.sweep_budget * late.horizon))
    assert not late._sweeping


def _huddle() -> tuple[Explorer, np.ndarray, dict[str, object]]:
    """Robots of ranges 2, 2 and 2.5 in open, seen space, the first two side by side; their targets where they stand."""
    sc = load_scenario("convex")
    robots = tuple(dataclasses.replace(sc.robots[i], range=r) for i, r in enumerate((2.0, 2.0, 2.5)))
    mission = Mission(name="open", seed=1, robots=robots, optimizer=sc.optimizer, radius=0.3, free_area=400.0, bounds=(0.0, 0.0, 20.0, 20.0))
    opt = Explorer(mission)
    opt.map.seen[:] = True
    x = np.array([[5.0, 5.0], [5.8, 5.0], [15.0, 15.0]])
    m = opt.map
    trav = opt._traversable(x)
    cells = np.argwhere(trav)[::9]
    ry, rx, _ = m.cell(x)
    parts: dict[str, object] = {
        "cand": np.stack([m.xc[cells[:, 1]], m.yc[cells[:, 0]]], axis=1),
        "masks": {r: opt._cell_masks(r, m.wall, cells) for r in opt._rays},
        "values": np.ones(m.nx * m.ny, dtype=np.float32),
        "block": m.wall,
        "trav": trav,
        "sep": mission.separation + 0.05,
        "reach": [explore._geodesic(trav, (int(iy), int(ix))) * m.h for iy, ix in zip(ry, rx)],
    }
    return opt, x, parts


def test_a_relocation_moves_one_robot_of_a_huddle_to_open_space_when_the_journey_pays() -> None:
    """The placement search weighs no journey; a relocation moves only one robot (then a second), travel weighed."""
    opt, x, p = _huddle()
    out = opt._relocations(x, left=400, **p)  # type: ignore[arg-type]
    assert out, "no relocation proposed"
    first = out[0]
    moved = np.hypot(*(first - x).T) > 1.0
    assert moved.sum() == 1 and (moved[0] or moved[1])  # one of the two side by side, not the one alone (nor a swap with it)
    assert np.hypot(*(first[2] - x[2])) < 0.5
    idx = [0, 1, 2]
    values, block = p["values"], p["block"]
    assert opt._score_of(first, idx, values, block) > opt._score_of(x, idx, values, block) * 1.2  # type: ignore[arg-type]
    # With two steps left no long journey pays back: at most a step aside (and the pattern moves' 0.7 m).
    for t in opt._relocations(x, left=2, **p):  # type: ignore[arg-type]
        assert np.max(np.hypot(*(t - x).T)) <= 2 * opt.max_step + 0.7 + 1e-9


def test_the_plan_takes_a_relocation_when_the_search_offers_nothing_better(monkeypatch: pytest.MonkeyPatch) -> None:
    """_plan weighs the relocations beside the search's placements: with the search made to offer only the
    current targets, the huddle is broken up by moving one robot."""
    opt, x, _ = _huddle()
    opt.targets = x.copy()
    opt._sweeping = False
    monkeypatch.setattr(opt, "_place", lambda cand, masks, values, block, trav, sep, starts, *a, **k: [opt.targets.copy() for _ in starts])
    opt._plan(x, opt.mission.separation, step=200)
    moved = np.hypot(*(opt.targets - x).T) > 1.0
    assert moved.sum() == 1 and (moved[0] or moved[1]), opt.targets


def test_a_target_whose_cell_stopped_being_traversable_is_still_relocated_from_beside_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """A wall seen near a target can make its cell untraversable; the relocations then start from the
    nearest traversable cell (they were skipped for the rest of the run)."""
    opt, x, p = _huddle()
    opt.targets = x.copy()
    opt._sweeping = False
    trav = np.array(p["trav"], dtype=bool)
    iy, ix, _ = opt.map.cell(x[2][None])
    trav[iy[0], ix[0]] = False  # the lone robot's target cell
    monkeypatch.setattr(opt, "_traversable", lambda x: trav)
    monkeypatch.setattr(opt, "_place", lambda cand, masks, values, block, trav, sep, starts, *a, **k: [opt.targets.copy() for _ in starts])
    opt._plan(x, opt.mission.separation, step=200)
    moved = np.hypot(*(opt.targets - x).T) > 1.0
    assert moved.sum() == 1 and (moved[0] or moved[1]), opt.targets


def test_snap_moves_only_points_off_the_traversable_cells_and_not_far() -> None:
    opt, x, p = _huddle()
    m = opt.map
    trav = np.array(p["trav"], dtype=bool)
    iy, ix, _ = m.cell(x[2][None])
    trav[iy[0], ix[0]] = False
    got = opt._snap(x, trav)
    assert got is not None and np.array_equal(got[:2], x[:2])
    gy, gx, _ = m.cell(got[2][None])
    assert trav[gy[0], gx[0]] and np.hypot(*(got[2] - x[2])) <= m.h * 1.5
    trav[:] = False
    trav[0, 0] = True  # the only traversable cell, far from every point
    assert opt._snap(x, trav) is None
    assert opt._snap(np.array([[-5.0, 5.0]]), np.ones_like(trav)) is None  # off the grid


def test_a_placement_is_weighed_with_its_places_matched_to_the_robots_as_they_will_be_driven(monkeypatch: pytest.MonkeyPatch) -> None:
    """The search labels places by range; _assign then matches them to the robots (ranges swap when that
    costs no coverage). An option is weighed as matched: its places as the search labelled them mean 13 m
    journeys, which 60 steps before the end do not pay; matched, one robot moves 4 m and the others stay."""
    opt, x, _ = _huddle()  # ranges 2, 2 (side by side at (5, 5) and (5.8, 5)) and 2.5 (alone at (15, 15))
    opt.targets = x.copy()
    opt._sweeping = False
    labelled = np.array([[15.0, 15.0], [5.0, 5.0], [10.0, 5.0]])  # the 2.5 m robot sent 11 m to the west
    monkeypatch.setattr(opt, "_place", lambda cand, masks, values, block, trav, sep, starts, *a, **k: [labelled.copy() for _ in starts])
    monkeypatch.setattr(opt, "_relocations", lambda *a, **k: [])
    opt._best_x = None
    opt._plan(x, opt.mission.separation, step=opt.horizon - 60)
    travel = np.hypot(*(opt.targets - x).T)
    assert np.max(travel) < 5.0 and np.sum(travel > 1.0) == 1, opt.targets
    assert np.allclose(opt.targets[2], [15.0, 15.0])


def test_the_journey_is_summed_robot_by_robot_as_each_arrives() -> None:
    """Each travelling robot adds its target's view when it arrives; until then it sees ``share`` of its share of now."""
    # One robot travelling, share 1/2: T steps halfway between now and what the staying robots see.
    assert explore._en_route(10.0, np.array([20.0]), np.array([4.0, 9.0]), 0.5) == pytest.approx(20 * (10.0 + 4.0) / 2)
    # Share 3/4: three quarters of the way from what the staying robots see to now.
    assert explore._en_route(10.0, np.array([20.0]), np.array([4.0, 9.0]), 0.75) == pytest.approx(20 * (4.0 + 0.75 * 6.0))
    # Two of three arrive at step 5, the third at 40: 5 steps at 4 + 3 (all three's half share of 6),
    # 0 steps between the two arrivals, 35 steps at 8 + 1 (the last one's third of the half share).
    got = explore._en_route(10.0, np.array([5.0, 5.0, 40.0]), np.array([4.0, 6.0, 8.0, 12.0]), 0.5)
    assert got == pytest.approx(5 * 7.0 + 0 * (6.0 + 2.0) + 35 * 9.0)
    assert explore._en_route(10.0, np.zeros(0), np.array([10.0]), 0.75) == 0.0


def test_a_journey_that_pays_robot_by_robot_is_taken_though_the_slowest_arrives_late(monkeypatch: pytest.MonkeyPatch) -> None:
    """40 steps before the end, a placement in which one robot of a huddle arrives in 14 steps and another in
    38 is worth the journey: counting the team as seeing only halfway until the slowest arrives, it was not."""
    opt, _, _ = _huddle()
    x = np.array([[5.0, 5.0], [5.8, 5.0], [5.4, 5.6]])
    offered = np.array([[5.0, 5.0], [8.5, 5.0], [5.4, 15.0]])
    opt.targets = x.copy()
    opt._sweeping = False
    monkeypatch.setattr(opt, "_place", lambda cand, masks, values, block, trav, sep, starts, *a, **k: [offered.copy() for _ in starts])
    monkeypatch.setattr(opt, "_relocations", lambda *a, **k: [])
    opt._plan(x, opt.mission.separation, step=opt.horizon - 40)
    np.testing.assert_allclose(opt.targets, offered)
    # With 12 steps left the slowest robot could not arrive in time to pay for leaving: the team stays.
    opt.targets = x.copy()
    opt._plan(x, opt.mission.separation, step=opt.horizon - 12)
    np.testing.assert_allclose(opt.targets, x)


def test_what_a_robot_sees_on_its_way_decides_whether_a_short_journey_pays(monkeypatch: pytest.MonkeyPatch) -> None:
    """15 steps before the end, the journey of the test above pays if a travelling robot keeps 3/4 of its share
    of the team's view on the way (the default, closer to what the teams of the tuning maps saw), not if 1/2."""
    x = np.array([[5.0, 5.0], [5.8, 5.0], [5.4, 5.6]])
    offered = np.array([[5.0, 5.0], [8.5, 5.0], [5.4, 15.0]])
    for share, goes in ((0.5, False), (0.75, True)):
        opt, _, _ = _huddle()
        assert opt.en_route_share == 0.75
        opt.en_route_share = share
        opt.targets = x.copy()
        opt._sweeping = False
        monkeypatch.setattr(opt, "_place", lambda cand, masks, values, block, trav, sep, starts, *a, **k: [offered.copy() for _ in starts])
        monkeypatch.setattr(opt, "_relocations", lambda *a, **k: [])
        opt._plan(x, opt.mission.separation, step=opt.horizon - 15)
        np.testing.assert_allclose(opt.targets, offered if goes else x)


def test_a_relocation_swaps_robots_of_different_ranges_when_the_longer_range_is_wasted_in_a_corner() -> None:
    """With no candidate a single robot could move to (the candidates are where the robots stand), the only
    relocation is a swap: the 2.5 m robot out of the corner that clips its view, a 2 m one into it."""
    opt, _, p = _huddle()
    x = np.array([[15.0, 5.0], [6.0, 6.0], [0.8, 0.8]])  # ranges 2, 2, 2.5
    m = opt.map
    trav = opt._traversable(x)
    ry, rx, _ = m.cell(x)
    p.update(
        trav=trav,
        reach=[explore._geodesic(trav, (int(iy), int(ix))) * m.h for iy, ix in zip(ry, rx)],
        cand=x.copy(),
        masks={r: rays.masks(m, m.wall, x) for r, rays in opt._rays.items()},
    )
    out = opt._relocations(x, left=400, **p)  # type: ignore[arg-type]
    assert out, "no swap proposed"
    first = out[0]
    assert np.hypot(*(first[2] - x[1])) < 0.75  # the longer range where the nearer 2 m robot stood
    assert np.hypot(*(first[1] - x[2])) < 1.0  # that robot in the corner (pattern moves may ease it out a little)
    assert np.hypot(*(first[0] - x[0])) < 0.75
    idx = [0, 1, 2]
    assert opt._score_of(first, idx, p["values"], p["block"]) > opt._score_of(x, idx, p["values"], p["block"]) * 1.1  # type: ignore[arg-type]
