"""What ``python -m bench runtime`` computes, checked without starting any process."""

import dataclasses
import json
import os
import platform

import msgpack
import numpy as np
import pytest
from mcap.writer import Writer
from shapely.geometry import Point

from bench import breakdown, pieces, procwatch, runtime, runtime_report
from bench.pingpong import payload, percentile, summarize_us
from bench.scenarios import scattered
from coordinator.core import CoordinatorCore
from swarm.domain.scenario import load_scenario, parse_scenario
from swarm.app.sim import make_robot, simulate
from transport.messages import Event


# --- statistics ---------------------------------------------------------------------------


def test_percentile_interpolates_between_order_statistics():
    v = list(range(1, 101))
    assert percentile(v, 50) == 50.5
    assert percentile(v, 0) == 1 and percentile(v, 100) == 100
    assert percentile(v, 99) == pytest.approx(99.01)
    assert percentile([7.0], 99) == 7.0
    with pytest.raises(ValueError):
        percentile([], 50)
    with pytest.raises(ValueError):
        percentile([1.0], 101)


def test_round_trip_summary_is_in_microseconds():
    s = summarize_us([1_000 * k for k in range(1, 101)])  # 1..100 us in ns
    assert s["n"] == 100
    assert s["median_us"] == 50.5
    assert s["min_us"] == 1.0
    assert s["p99_us"] == pytest.approx(99.01)
    assert s["mean_us"] == 50.5


@pytest.mark.parametrize("size", [40, 200, 256, 300, 10_000, 70_000])
def test_pingpong_payloads_have_the_size_asked_and_carry_their_sequence_number(size):
    b = payload(size, 12)
    assert len(b) == size
    assert msgpack.unpackb(b)["seq"] == 12


# --- the generated scaling scenario -----------------------------------------------------------


@pytest.mark.parametrize("m", [4, 8, 16, 32, 64])
def test_scattered_scenarios_load_with_connected_free_space(m):
    sc = parse_scenario(scattered(m), source=f"scattered({m})")  # rejects a disconnected free space
    assert len(sc.robots) == m
    assert len(sc.obstacles) == 24
    world = sc.world()
    assert world.free.geom_type == "Polygon" and len(world.free.interiors) == 24  # one region, every box a hole
    boxes = sum((o[1][0] - o[0][0]) * (o[3][1] - o[0][1]) for o in sc.obstacles)  # disjoint boxes, corners in order
    assert world.area == pytest.approx(3600 - boxes)
    assert all(world.free.contains(Point(r.start)) for r in sc.robots)
    assert sc.name == f"scattered{m}"


# --- /proc readings ---------------------------------------------------------------------------


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")
def test_read_proc_sees_this_process_and_not_a_missing_one():
    r = procwatch.read_proc(os.getpid())
    assert r is not None and r["VmHWM"] >= r["VmRSS"] > 0
    assert r["utime_s"] >= 0 and r["stime_s"] >= 0
    assert procwatch.read_proc(2**22 + 12345) is None  # beyond pid_max


def test_read_proc_parses_status_stat_and_smaps_rollup(tmp_path):
    d = tmp_path / "42"
    d.mkdir()
    (d / "status").write_text("Name:\tpython\nVmHWM:\t  2048 kB\nVmRSS:\t  1024 kB\nThreads:\t7\n")
    # A command name with spaces and parentheses: fields are counted after the last ')'.
    (d / "stat").write_text("42 (py (x) y) S " + " ".join(["0"] * 10) + " 250 150 0 0\n")
    (d / "smaps_rollup").write_text("Rss: 1024 kB\nPss: 600 kB\nPss_Shmem: 100 kB\n")
    r = procwatch.read_proc(42, root=tmp_path, rollup=True)
    tick = os.sysconf("SC_CLK_TCK")
    assert r == {"VmHWM": 2048, "VmRSS": 1024, "Threads": 7, "Pss": 600, "Pss_Shmem": 100, "utime_s": 250 / tick, "stime_s": 150 / tick}
    assert procwatch.read_proc(42, root=tmp_path)["utime_s"] == 250 / tick
    assert procwatch.read_proc(43, root=tmp_path) is None


def test_machine_busy_counts_everything_but_idle_and_iowait(tmp_path):
    (tmp_path / "stat").write_text("cpu  100 10 50 1000 40 5 5 0 0 0\ncpu0 1 2 3\n")
    assert procwatch.machine_busy_s(tmp_path) == 170 / os.sysconf("SC_CLK_TCK")
    assert procwatch.machine_busy_s(tmp_path / "missing") is None


class _Proc:
    def __init__(self, pid):
        self.pid = pid


class _Child:
    def __init__(self, role, ident, pid):
        self.role, self.id, self.proc = role, ident, _Proc(pid)


class _Launcher:
    def __init__(self, children):
        self.children = children


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc")
def test_proc_watch_reports_memory_per_role_and_cpu_between_marks():
    watch = procwatch.ProcWatch(_Launcher([_Child("robot", "r1", os.getpid()), _Child("coordinator", "coordinator", os.getppid())]))
    watch.mark("a")
    sum(i * i for i in range(300_000))  # burn a little CPU
    watch.mark("b")
    mem = watch.memory()
    assert mem["robot_hwm_mib_max"] > 1 and mem["coordinator_hwm_mib"] > 1
    assert mem["processes_seen"] == 2 and mem["threads_max"] >= 1
    watch.poll(rollup=True)
    assert watch.memory()["pss_peak_gib"] > 0 and watch.memory()["coordinator_pss_mib"] > 0
    cpu = watch.cpu("a", "b")
    assert cpu is not None and cpu["cores_busy"] >= 0 and 0 <= cpu["sys_share"] <= 1
    assert watch.cpu("a", "missing") is None


# --- reading a recording ------------------------------------------------------------------------


def _record(path, sc, *, t0=1_000_000_000_000, lose=(), drop=()):
    """An MCAP shaped like the recorder's: the sim's states and targets, events and liveliness, on a fake clock."""
    world = sc.world()
    robots = [make_robot(sc, i, world) for i in range(len(sc.robots))]
    core = CoordinatorCore(sc.mission())
    channels = {}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()

        def put(topic, kind, data, t):
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "msgpack", 0, {"type": kind})
            w.add_message(channels[topic], log_time=t + 50_000, publish_time=t, data=data)

        t = t0
        put("swarm/t/event/recorder", "event", Event("ready", "recorder", t_ns=t).to_msgpack(), t)
        for rid in ["coordinator", *sc.ids]:
            t += 10_000_000
            topic = "swarm/t/alive/" + (rid if rid == "coordinator" else f"robot/{rid}")
            put(topic, "liveliness", msgpack.packb({"alive": True, "t_ns": t}), t)
            if rid in lose:
                put(topic, "liveliness", msgpack.packb({"alive": False, "t_ns": t + 1}), t + 1)
            put(f"swarm/t/event/{rid}", "event", Event("ready", rid, t_ns=t).to_msgpack(), t)
        for k in range(sc.optimizer.iterations):
            states = {}
            for rb in robots:
                t += 1_000_000
                st = dataclasses.replace(rb.sense(k), t_ns=t)
                states[rb.robot_id] = st
                if (k, rb.robot_id) not in drop:  # the recorder missed it; the coordinator did not
                    put(f"swarm/t/robot/{rb.robot_id}/state", "robot_state", st.to_msgpack(), t)
            t += 1_000_000
            targets = core.step(k, states, t_ns=t)
            put("swarm/t/coordinator/targets", "targets", targets.to_msgpack(), t)
            for rb in robots:
                rb.act(targets)
        w.finish()
    return t0


def test_breakdown_replays_the_recorded_run_and_splits_the_step(tmp_path):
    sc = load_scenario("convex").replace(iterations=6, seed=2)
    _record(tmp_path / "run.mcap", sc)
    b = breakdown.breakdown(tmp_path / "run.mcap", sc, cores=2)
    assert b["steps"] == 6
    assert b["replay_verified"]  # the rebuilt optimizer proposed the recorded targets bit for bit
    assert b["wall_ms_median"] == pytest.approx(5.0)  # 4 states + targets, 1 ms apart on the fake clock
    assert b["state_latency_us_median"] == pytest.approx(50.0)
    assert all(v > 0 for v in b["coordinator_ms"].values())
    assert b["sensing_sum_ms"] >= b["sensing_max_ms"] > 0
    assert b["compute_critical_ms"] == pytest.approx(b["coordinator_total_ms"] + b["robots_critical_ms"])
    assert b["residual_ms"] == pytest.approx(b["wall_ms_median"] - b["compute_critical_ms"])


def test_breakdown_of_a_recording_that_missed_a_state_replays_up_to_it(tmp_path):
    sc = load_scenario("convex").replace(iterations=6, seed=2)
    _record(tmp_path / "run.mcap", sc, drop={(3, "r2")})
    b = breakdown.breakdown(tmp_path / "run.mcap", sc)
    assert b["steps"] == 6 and b["missing_states"] == 1 and b["expected_states"] == 24
    assert b["missing_examples"] == ["r2 at step 3"]
    assert b["optimizer_replayed_steps"] == 3 and b["replay_verified"]  # steps 0-2: the optimizer needs every step
    assert all(v > 0 for v in b["coordinator_ms"].values())
    assert runtime_report._replay_cell(b) == "yes, first 3 of 6 steps"


def test_breakdown_notices_a_recording_the_optimizer_does_not_reproduce(tmp_path):
    sc = load_scenario("convex").replace(iterations=4, seed=2, algorithm="cao")  # CAO draws its candidates from the seed
    _record(tmp_path / "run.mcap", sc)
    assert not breakdown.breakdown(tmp_path / "run.mcap", sc.replace(seed=3))["replay_verified"]


def test_timeline_and_diagnosis_from_the_recording(tmp_path):
    sc = load_scenario("convex").replace(iterations=2)
    t0 = _record(tmp_path / "run.mcap", sc, lose=("r3",))
    tl = breakdown.timeline(tmp_path / "run.mcap", t0 - 1_000_000_000)  # launched 1 s before the recorder's ready
    assert tl["recorder_ready_s"] == 1.0
    assert tl["coordinator_token_s"] < tl["first_robot_token_s"] <= tl["last_robot_token_s"] <= tl["first_targets_s"]
    d = breakdown.diagnose(tmp_path / "run.mcap", sc)
    assert d["steps_decided"] == 2 and d["coordinator_ready"]
    assert d["robots_never_alive"] == [] and d["robots_never_ready"] == []
    assert d["token_losses_before_stop"] == 1 and d["tokens_lost"] == ["robot/r3"]
    assert d["robot_tokens_up_at_stop"] == 3 and d["coordinator_token_up_at_stop"]


# --- the report ----------------------------------------------------------------------------------


def _results():
    """A results dict as ``runtime.run`` writes it: one row of each kind, one failed scaling run."""
    breakdown = {
        "steps": 50, "wall_ms_median": 10.0, "wall_ms_mean": 11.0, "wall_ms_p99": 30.0,
        "coordinator_ms": {"decode": 0.5, "union": 1.0, "feasibility": 1.5, "optimizer": 0.8, "encode": 0.02},
        "coordinator_total_ms": 3.82, "sensing_sum_ms": 2.0, "sensing_max_ms": 0.6, "sensing_every": 1,
        "robot_codec_sum_ms": 0.4, "robots_critical_ms": 1.2, "compute_critical_ms": 5.02, "compute_serial_ms": 6.22,
        "residual_ms": 4.98, "state_latency_us_median": 700.0, "state_latency_us_p99": 9000.0,
        "state_bytes_mean": 5000.0, "targets_bytes_mean": 300.0, "replay_verified": True, "cores": 2,
    }  # fmt: skip
    common = {
        "memory": {"robot_hwm_mib_median": 60.0, "robot_hwm_mib_max": 85.0, "robot_pss_mib_median": 40.0, "coordinator_hwm_mib": 100.0,
                   "coordinator_pss_mib": 70.0, "recorder_hwm_mib": 110.0, "recorder_pss_mib": 75.0, "sum_hwm_gib": 0.5,
                   "pss_peak_gib": 0.3, "pss_shmem_at_peak_gib": 0.06, "threads_max": 45, "processes_seen": 6},
        "cpu_startup": {"cores_busy": 1.1, "sys_share": 0.1, "wall_s": 1.1, "robot_cores": 0.6, "coordinator_cores": 0.2, "recorder_cores": 0.2, "launcher_cores": 0.1, "machine_cores": 1.6},
        "cpu_loop": {"cores_busy": 1.5, "sys_share": 0.2, "wall_s": 0.5, "robot_cores": 0.9, "coordinator_cores": 0.4, "recorder_cores": 0.2, "launcher_cores": 0.1, "machine_cores": 1.9},
        "timeline": {"recorder_ready_s": 0.3, "coordinator_token_s": 1.0, "first_robot_token_s": 1.0, "last_robot_token_s": 1.1, "last_robot_ready_s": 1.1, "coordinator_ready_s": 1.2, "first_targets_s": 1.2},
    }  # fmt: skip
    ok = {"scenario": "convex", "robots": 4, "processes": 6, "iterations": 100, "ok": True, "sim_per_step_ms": 4.0, "sim_per_step_ms_median": 3.9,
          "run_startup_s": 1.1, "run_per_step_ms": 11.0, "run_per_step_ms_median": 10.0, "ratio": 2.75, "ratio_median": 2.56,
          "identical_J": True, "breakdown": breakdown, **common,
          "secure": {"per_step_ms": 13.0, "per_step_ms_median": 12.5, "startup_s": 1.6, "identical_J": True}}  # fmt: skip
    lossy = {**breakdown, "optimizer_replayed_steps": 20, "expected_states": 200, "missing_states": 1, "missing_examples": ["r3 at step 20"], "missing_steps": []}
    scale_ok = {**ok, "scenario": "scattered4", "iterations": 50, "breakdown": lossy}
    failed = {
        "scenario": "scattered64", "robots": 64, "processes": 66, "iterations": 50, "ok": False, "sim_per_step_ms": 60.0,
        "sim_per_step_ms_median": 58.0, "run_startup_s": None, "error": "LaunchError: timed out after 90 s waiting for the coordinator",
        "failed_after_s": 90.4, "exited_early": [{"role": "robot", "id": "r2", "pid": 99, "status": -9, "how": "killed by SIGKILL"}],
        "cpu_until_failure": {"cores_busy": 1.97, "sys_share": 0.45, "wall_s": 90.0, "robot_cores": 1.8, "coordinator_cores": 0.1, "recorder_cores": 0.07, "launcher_cores": 0.02, "machine_cores": 2.0},
        "diagnosis": {"robot_tokens_up_at_stop": 41, "coordinator_token_up_at_stop": True,
                      "steps_decided": 0, "coordinator_token_seen": True, "coordinator_ready": False, "robots_never_alive": [],
                      "robots_never_ready": ["r27", "r34"], "robots_without_step0_state": ["r27", "r34", "r43"],
                      "token_losses_before_stop": 166, "tokens_lost": ["robot/r52", "coordinator"], "errors": [], "recording_complete": True},
        **{**common, "cpu_loop": None, "cpu_startup": None},
    }  # fmt: skip
    return {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(), "processor": platform.machine(), "mem_gib": 23.5},
        "command": "python -m bench runtime", "iterations": 100, "scale_iterations": 50, "started": "2026-01-01T00:00:00+0000",
        "pingpong": {"round_trips": 2000,
                     "runs": [{"spin": False, "median_us": 150.0, "machine_cores": 1.1}, {"spin": True, "median_us": 50.0, "machine_cores": 2.0},
                              {"spin": False, "median_us": 160.0, "machine_cores": 1.0}, {"spin": True, "median_us": 61.0, "machine_cores": 1.9}],
                     "results": [
            {"mode": "channel", "bytes": 200, "n": 2000, "median_us": 150.0, "p99_us": 300.0, "min_us": 60.0, "mean_us": 160.0, "spin": False},
            {"mode": "channel", "bytes": 200, "n": 2000, "median_us": 50.0, "p99_us": 150.0, "min_us": 40.0, "mean_us": 60.0, "spin": True}]},
        "run_vs_sim": [ok], "scaling": [scale_ok, failed],
        "pieces": pieces.run(quick=True), "wall_s": 300.0,
    }  # fmt: skip


def test_markdown_is_generated_from_the_json_dict():
    results = _results()
    md = runtime_report.markdown(results)
    first = md.splitlines()[0]
    assert "`python -m bench runtime`" in first
    assert f"os.cpu_count() = {os.cpu_count()}" in first and platform.platform() in first
    assert md == runtime_report.markdown(json.loads(json.dumps(results)))  # only what the JSON holds
    assert "| convex | 4 | 4.00 | 3.90 | 6.22 | 11.00 | 10.00 | 2.56 | 12.50 | 1.25 | 1.1 | 1.6 | yes, yes |" in md  # secure beside plain
    assert "| convex | 4 | 10.00 (11.00, 30.0) | 5.02 | 4.98 | 100 | 700 (9000) |" in md  # rest / floor = 4.98 ms / 50 us
    assert "| 64 | mesh | 66 | FAILED |" in md  # a row from before topologies: a mesh
    assert "| yes, first 20 of 50 steps |" in md
    assert "scattered4: the recording lacks 1 of 200 robot states (r3 at step 20)" in md
    assert "idle 150 µs (machine 1.10 cores), busy 50 µs (machine 2.00 cores)" in md
    assert "| one busy | channel | 200 | 50 | 150 | 40 |" in md and "| idle | channel | 200 | 150 | 300 | 60 |" in md
    assert "plain Zenoh round trip (50 µs, 200 B, a core kept busy" in md  # the floor: the busy-core figure
    assert "robot r2 (pid 99) killed by SIGKILL before the launcher stopped it" in md
    assert "166 liveliness losses" in md and "never ready: r27, r34" in md
    assert "41 of 64 robot tokens up" in md and "kept 1.97 of" in md
    assert "| 64 | mesh | 66 | FAILED | – | 58.0 (60.0) | – (–) | – | 1.97 (45%) | – (–%) | 2.00, – |" in md  # start-up CPU: until the failure
    assert "| 4 | mesh | 6 | ok | 1.1 | 3.9 (4.0) | 10.0 (11.0) | 2.56 | 1.10 (10%) | 1.50 (20%) | 1.60, 1.90 | 60 (85) | 40 | 100 / 70 | 110 / 75 | 0.50 | 0.30 (0.06) | 45 |" in md
    assert "| 15.0 (9.0, 4.0, 2.0) + 1.0 | 6.22 | 2.4 |" in md  # CPU per step = cores busy x the 10 ms median step
    assert "64 robots, mesh (66 processes): FAILED after 90 s" in md
    assert "- Not compute: the rest is 5.0 ms (convex) to 5.0 ms (convex) per step, 100× to 100× the plain Zenoh round trip." in md
    assert "From 4 robots on, the swarm (its processes and the launcher) keeps 1.60 of the" not in md  # 1.6 < 85% of 2 cores
    assert md.count("\n|---") >= 8  # every table has its header rule
    for line in md.splitlines():
        if line.startswith("|"):
            assert line.endswith("|")


def test_pieces_time_a_tiny_case_in_positive_milliseconds():
    p = pieces.run(quick=True)
    assert {r["edges"] for r in p["visibility"]} == {4, 12}
    assert all(r["median_ms"] > 0 and r["p90_ms"] >= r["median_ms"] for r in p["visibility"])
    assert all(r["union_ms"] > 0 and r["feasibility_ms"] > 0 and r["cao_step_ms"] > 0 for r in p["coordinator"])
    assert [r["window"] for r in p["cao_terms"]] == [15, 17]  # L + T_h
    assert all(r["cao_step_ms"] > 0 and r["fit_ms"] > 0 for r in p["cao_terms"])


def test_boxes_world_has_the_edges_it_promises():
    for n in (0, 1, 12, 49):
        w = pieces.boxes_world(n)
        assert len(w.edges) == 4 + 4 * n
        assert w.free.geom_type == "Polygon"
    pts = pieces.free_positions(pieces.boxes_world(12), 5, clearance=0.3)
    w = pieces.boxes_world(12)
    assert pts.shape == (5, 2) and w.contains(pts).all()


def test_time_call_returns_the_median_of_the_repeats():
    calls = []
    assert pieces.time_call(lambda: calls.append(1), repeat=5, warmup=2) >= 0
    assert len(calls) == 7


def test_sim_used_by_the_benchmark_is_deterministic():
    # run vs sim compares J sequences for equality: the sim side must be reproducible.
    sc = load_scenario("convex").replace(iterations=5, seed=4)
    assert simulate(sc).J == simulate(sc).J
