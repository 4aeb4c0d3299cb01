"""Verification of a recording: re-derive every recorded decision from the recorded inputs.

``check`` rebuilds the optimizer from the scenario and seed stored in the file,
feeds it the recorded states and J step by step, and compares what it proposes
with the recorded targets, bit for bit. ``rebuild`` does the same to resume a
run whose coordinator died. It joins two roles (the recording and the
coordinator's step logic), so it lives in the face.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from coordinator.core import CoordinatorCore
from logs.reader import Recording
from logs.replay import RunLog, parse_run, scenario_of
from robot_agent.distributed import DistributedPlanner
from swarm.domain.errors import LogError
from swarm.domain.geometry import coverage
from transport.messages import RobotState

__all__ = ["CheckResult", "check", "check_distributed", "rebuild"]

_SKIPPED = re.compile(r"skipped steps (\d+)-(\d+)")


@dataclass
class CheckResult:
    verified: int
    mismatch: str | None = None  # the first difference, in words
    unit: str = "steps"  # what ``verified`` counts

    @property
    def ok(self) -> bool:
        return self.mismatch is None


def _replay_into(rec: Recording, log: RunLog | None = None) -> tuple[CoordinatorCore, CheckResult]:
    """Feed a recording's steps to a fresh coordinator core; stop at the first difference.

    Returns the core (its optimizer now in the state it was in after the last
    verified step) and what was verified. For every step: the team is the
    recorded one, the recorded J must be the coverage of the recorded polygons,
    and the optimizer must propose exactly the recorded targets.
    """
    sc = scenario_of(rec)
    log = log or parse_run(rec)
    if not log.targets:
        raise LogError(f"{rec.path}: no targets recorded, nothing to verify")
    core = CoordinatorCore(sc.mission())
    for n, k in enumerate(log.steps):
        if k != n:
            return core, CheckResult(n, f"step {n}: no targets recorded (next recorded step is {k})")
        t = log.targets[k]
        states = log.states.get(k, {})
        missing = [rid for rid in t.robot_ids if rid not in states]
        if missing:
            return core, CheckResult(n, f"step {k}: no state recorded for robot {missing[0]}")
        try:
            core.set_team(t.robot_ids)
        except ValueError as exc:
            return core, CheckResult(n, f"step {k}: {exc}")
        ordered = [states[rid] for rid in t.robot_ids]
        polygons = [s.polygon for s in ordered]
        J_poly = coverage(polygons, core.mission.free_area, [s.pose for s in ordered])
        if J_poly != t.J:
            return core, CheckResult(n, f"step {k}: recorded J {t.J!r} is not the coverage of the recorded polygons ({J_poly!r})")
        _, proposed = core.decide(k, ordered, J=t.J)
        for i, rid in enumerate(t.robot_ids):
            if not np.array_equal(proposed[i], t.targets[i]):
                return core, CheckResult(
                    n, f"step {k}, robot {rid}: recorded target {t.targets[i].tolist()} but the optimizer proposes {proposed[i].tolist()}"
                )
        # A step's targets recorded again (re-sent, or decided again by a resumed coordinator)
        # must be the same decision: only the first is fed to the optimizer, none goes unchecked.
        for again in log.repeated_targets.get(k, ()):
            if again.robot_ids != t.robot_ids or again.J != t.J or again.final != t.final or not np.array_equal(again.targets, t.targets):
                return core, CheckResult(n, f"step {k}: targets recorded again for the step differ from the verified ones (team {list(again.robot_ids)}, J {again.J!r})")
    return core, CheckResult(len(log.steps))


def check(rec: Recording) -> CheckResult:
    """Re-derive every recorded decision from the recorded inputs; stop at the first difference.

    A distributed run (robots' decisions, no coordinator's targets) is checked
    robot by robot; see :func:`check_distributed`.
    """
    log = parse_run(rec)
    if log.decisions and not log.targets:
        return check_distributed(rec, log)
    return _replay_into(rec, log)[1]


def check_distributed(rec: Recording, log: RunLog) -> CheckResult:
    """Every robot's every decision of a distributed run, and the monitor's every J, from the recording.

    Each robot's planner is rebuilt from the scenario and seed in the file, fresh
    at its first decision and again when it joined anew ("joined" event); it is
    fed the robot's recorded state of each step and exactly the neighbour states
    the decision names, by robot and step, and must choose the recorded target
    and measure the recorded J, bit for bit. The interleaving of the live run
    does not matter: the recording says what was used.
    """
    sc = scenario_of(rec)
    mission = sc.mission()
    n = 0
    rejoined = {rid: sorted(ev.step for ev in log.events if ev.kind == "joined" and ev.source == rid) for rid in log.decisions}
    # A robot that fell behind skipped from one step to another ("stale", see robot_agent.peer):
    # the gap is explained only if its decision before the skip is recorded too.
    skipped = {(ev.source, ev.step): int(m[1]) for ev in log.events if ev.kind == "stale" and (m := _SKIPPED.search(ev.detail))}
    for rid in sorted(log.decisions):
        if rid not in sc.ids:
            return CheckResult(n, f"robot {rid}: decisions recorded, but it is not in the scenario's team", unit="decisions")
        planner: DistributedPlanner | None = None
        lives = list(rejoined[rid])
        previous = None
        for k in sorted(log.decisions[rid]):
            d = log.decisions[rid][k]
            if previous is not None and k > previous + 1 and skipped.get((rid, k)) != previous + 1 and not (lives and lives[0] <= k):
                last = skipped.get((rid, k), k) - 1  # the steps it skipped were never decided: not missing
                return CheckResult(
                    n, f"robot {rid}: its decisions of steps {previous + 1}-{last} are not recorded (cut off or frozen while it decided them), so from step {k} on they cannot be re-derived", unit="decisions"
                )  # fmt: skip
            previous = k
            while lives and lives[0] <= k:
                lives.pop(0)
                planner = None  # it started again: a fresh controller, as the robot had
            if planner is None or planner.lag != d.lag:
                planner = DistributedPlanner(mission, rid, lag=d.lag)
            own = log.states.get(k, {}).get(rid)
            if own is None:
                return CheckResult(
                    n, f"robot {rid}, step {k}: its decision is recorded but not its state (lost on the way: cut off or frozen while it sent it), so from step {k} on its decisions cannot be re-derived", unit="decisions"
                )  # fmt: skip
            neighbours = {}
            for j, s in d.used:
                st = log.states.get(s, {}).get(j)
                if st is None:
                    return CheckResult(n, f"robot {rid}, step {k}: it used robot {j}'s state of step {s}, which is not recorded", unit="decisions")
                neighbours[j] = st
            target, J = planner.plan(k, own, neighbours)
            if J != d.J:
                return CheckResult(n, f"robot {rid}, step {k}: recorded J {d.J!r} but its state and neighbours give {J!r}", unit="decisions")
            if not np.array_equal(target, np.array(d.target)):
                return CheckResult(n, f"robot {rid}, step {k}: recorded target {list(d.target)} but its planner proposes {target.tolist()}", unit="decisions")
            n += 1
    for k in sorted(log.coverage):
        c = log.coverage[k]
        states = log.states.get(k, {})
        missing = [rid for rid in c.robot_ids if rid not in states]
        if missing:
            return CheckResult(n, f"step {k}: the monitor's J uses robot {missing[0]}, whose state is not recorded", unit="decisions")
        J = coverage([states[rid].polygon for rid in c.robot_ids], mission.free_area, [states[rid].pose for rid in c.robot_ids])
        if J != c.J:
            return CheckResult(n, f"step {k}: the monitor's recorded J {c.J!r} is not the coverage of the recorded polygons ({J!r})", unit="decisions")
    return CheckResult(n, unit=f"decisions of {len(log.decisions)} robots and the J of {len(log.coverage)} steps")


def rebuild(rec: Recording) -> tuple[CoordinatorCore, int, dict[str, RobotState], bytes]:
    """A coordinator core in the state the recorded coordinator left it, the next step, and its states.

    For ``swarm coordinator --resume``: the optimizer is rebuilt by replaying
    every recorded step (and checking it), so the resumed run continues the
    same J sequence. The states already recorded for the next step are
    returned too: a coordinator killed while its last targets were on the wire
    may have reached the robots but not the recorder, and those robots have
    moved on; deciding that step again from the recorded states gives the same
    targets. Last, the recorded bytes of the newest targets, for robots that
    missed them. Raises LogError if the recording does not verify.
    """
    core, result = _replay_into(rec)
    if not result.ok:
        raise LogError(f"{rec.path}: cannot resume from a recording that does not verify: {result.mismatch}")
    log = parse_run(rec)
    if log.targets[result.verified - 1].final:
        raise LogError(f"{rec.path}: the recorded run already finished (step {result.verified - 1} was final)")
    last = log.targets[result.verified - 1]
    return core, result.verified, dict(log.states.get(result.verified, {})), last.to_msgpack()
