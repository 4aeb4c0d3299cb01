"""Fault drill: a 16-robot swarm loses 4 robots at random steps, 1 rejoins; is anything lost?

``python -m bench.faults`` runs it, checks that the run completes, that no
process is left behind and that the log is complete (every step decided, one
state per team member per step), and writes ``bench/results/faults.json`` and
``bench/results/faults.png`` (J and team size over the steps, losses marked).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.scenarios import scattered
from logs.replay import parse_run
from swarm.app.testing import launch_swarm, pid_alive


def drill(*, robots: int = 16, kills: int = 4, iterations: int = 600, seed: int = 7, out: Path) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    kill_steps = sorted(int(s) for s in rng.choice(np.arange(20, iterations // 3), size=kills, replace=False))
    victims = [f"r{int(i) + 1}" for i in rng.choice(robots, size=kills, replace=False)]
    rejoin_step = kill_steps[-1] + 5
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"scattered{robots}.toml"
        path.write_text(scattered(robots))
        t0 = time.perf_counter()
        with launch_swarm(str(path), out, iterations=iterations, seed=seed, step_timeout=30.0) as swarm:
            for step, victim in zip(kill_steps, victims):
                swarm.wait_for_step(step, timeout=300)
                swarm.signal_robot(victim, signal.SIGKILL)
                print(f"step {swarm.step}: killed {victim}", file=sys.stderr)
            swarm.wait_for_step(rejoin_step, timeout=300)
            swarm.rejoin(victims[0])
            print(f"step {swarm.step}: {victims[0]} rejoins", file=sys.stderr)
            summary = swarm.wait()
            pids = swarm.pids
        wall = time.perf_counter() - t0
    log = parse_run(swarm.recording())
    team_size = [len(log.targets[k].robot_ids) for k in log.steps]
    incomplete = [k for k in log.steps if set(log.targets[k].robot_ids) - set(log.states.get(k, {}))]
    result = {
        "robots": robots,
        "iterations": iterations,
        "killed": [{"robot": v, "at_step": s} for s, v in zip(kill_steps, victims)],
        "rejoined": {"robot": victims[0], "after_step": rejoin_step},
        "faults_seen": summary["faults"],
        "completed": log.steps == list(range(iterations)),
        "steps_missing_a_state": incomplete,
        "processes_left": [p for p in pids if pid_alive(p)],
        "recording_complete": summary["recording_complete"],
        "team_size": team_size,
        "J": summary["J"],
        "wall_s": round(wall, 2),
    }
    return result


def _rows(steps: list[int], span: float, *, gap: float = 0.18) -> list[int]:
    """A text row for each event (sorted by step) so that labels closer than ``gap`` * span share no row."""
    last: list[float] = []  # per row, the step of its last label
    rows = []
    for s in steps:
        row = next((k for k, t in enumerate(last) if s - t >= gap * span), len(last))
        if row == len(last):
            last.append(s)
        last[row] = s
        rows.append(row)
    return rows


def figure(result: dict[str, Any], path: Path) -> None:
    """J and the team size over the steps; each loss and join marked and labelled, no two labels on top of each other."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.6))
    ax.plot(result["J"], color="tab:blue", label="J (from the robots alive)")
    ax.set_xlabel("step")
    ax.set_ylabel("J")
    top = max(result["J"]) * 1.45
    ax.set_ylim(0, top)
    colours = {"lost": "tab:red", "joined": "tab:green", "stale": "tab:orange"}
    events = sorted(result["faults_seen"], key=lambda f: (f["step"], f["robot"]))
    rows = _rows([f["step"] for f in events], float(max(1, len(result["J"]))))
    for f, row in zip(events, rows):
        colour = colours.get(f["event"], "0.3")
        ax.axvline(f["step"], color=colour, lw=0.8, ls="--")
        ax.annotate(
            f"{f['robot']} {f['event']} (step {f['step']})", (f["step"], top * (0.97 - 0.075 * row)), fontsize=7.5, va="top", ha="left",
            color=colour, xytext=(3, 0), textcoords="offset points", bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85},
        )
    ax2 = ax.twinx()
    ax2.step(range(len(result["team_size"])), result["team_size"], where="post", color="0.4", lw=1, label="team size")
    ax2.set_ylabel("robots in the team")
    ax2.set_ylim(0, result["robots"] * 1.45)
    done = "the run completed" if result["completed"] else "the run did NOT complete"
    left = "no process left behind" if not result["processes_left"] else f"{len(result['processes_left'])} processes left behind"
    ax.set_title(f"{result['robots']} robots, {len(result['killed'])} killed with SIGKILL, 1 rejoins: {done}, {left}", fontsize=10)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.faults")
    p.add_argument("--robots", type=int, default=16)
    p.add_argument("--kills", type=int, default=4)
    p.add_argument("--iterations", type=int, default=600)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--out", type=Path, default=Path("bench/results/local"), help="output directory (default bench/results/local, untracked; bench/results refreshes the committed figure)")
    p.add_argument("--redraw", action="store_true", help="only redraw faults.png from the faults.json already in --out")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.redraw:
        src = args.out / "faults.json"
        try:
            result = json.loads(src.read_text())
        except (OSError, ValueError) as exc:
            print(f"python -m bench.faults: --redraw: cannot read {src}: {exc}", file=sys.stderr)
            return 2
        figure(result, args.out / "faults.png")
        print(f"wrote {args.out / 'faults.png'} from {src}")
        return 0
    with tempfile.TemporaryDirectory() as run_dir:
        result = drill(robots=args.robots, kills=args.kills, iterations=args.iterations, seed=args.seed, out=Path(run_dir))
    (args.out / "faults.json").write_text(json.dumps(result, indent=1))
    figure(result, args.out / "faults.png")
    ok = result["completed"] and not result["processes_left"] and not result["steps_missing_a_state"]
    print(f"completed: {result['completed']}, processes left: {result['processes_left']}, faults seen: {result['faults_seen']}")
    print(f"wrote {args.out / 'faults.json'} and {args.out / 'faults.png'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
