"""Trajectory actions (issue 19, part 3): success, categories, CPU and arm time against the
number of targets K, at 2 and 5 agents.

For each population size and each K, plays ``--runs`` runs of the imitator-learns game in
cartesian space (fig6's and fig8's set-up with ``--via-points K``) in this process, exactly as
``imitation simulate`` plays a run (``app.simulate.simulate_run``'s population and its
``LocalPopulation.play``), and measures per run:

- final success, categories and random baseline (the last 1,000 games, as summary.json);
- CPU per game: ``time.process_time`` over the run, less the random baseline's (timed apart),
  divided by the games: the agents' decisions, the world's executions and the measures;
- arm time per game: what a real arm would spend moving, from the kinematic world's timing of
  every execution of the games (the baseline's apart): the observed legs through the targets
  (``world.sim.trajectory.move_duration`` of each, at least one frame) and the unobserved
  approach from where the arm stood (the last execution's last target) to the start;
- frames per observation.

Prints a markdown table (means over runs, the runs' range in brackets) with the load average,
and draws OUT/trajectories_sweep.png. Each run's figures are kept in OUT/points.json, and a run
already there is not played again, so an interrupted sweep resumes.

    nice -n 10 python -m benchmarks.game.sweep_trajectories --out /tmp/trajsweep --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import imitation_games.arbiter.schedule as schedule
from imitation_games.app.config import resolve
from imitation_games.app.population import LocalPopulation
from imitation_games.arbiter.output import final_measures
from imitation_games.core.seeding import run_seeds
from imitation_games.core.types import ActionSpace, FloatArray, WorldInfo
from imitation_games.world.sim.kinematic import KinematicBackend
from imitation_games.world.sim.trajectory import move_duration


class ArmClock:
    """A kinematic backend that also adds up the time a real arm would move for it, and the
    process time that adding up costs (``own_cpu``: not the game's, so left out of its CPU)."""

    def __init__(self, backend: KinematicBackend) -> None:
        self.backend = backend
        self.where: FloatArray | None = None
        self.observed = self.approach = self.own_cpu = 0.0
        self.executions = self.frames = 0

    @property
    def info(self) -> WorldInfo:
        return self.backend.info

    def observe(
        self, action: FloatArray, *, space: ActionSpace, rng: np.random.Generator
    ) -> FloatArray:
        observation = self.backend.observe(action, space=space, rng=rng)
        began = time.process_time()
        joints = self.backend.joints_of(action, space=space)
        geometry, floor = self.backend.geometry, 1.0 / self.backend.info.frame_rate
        if self.where is not None:
            self.approach += move_duration(self.where, joints[0], geometry=geometry)
        self.observed += sum(
            max(move_duration(q0, q1, geometry=geometry), floor) for q0, q1 in pairwise(joints)
        )
        self.where = joints[-1]
        self.executions += 1
        self.frames += len(observation)
        self.own_cpu += time.process_time() - began
        return observation

    def reading(self) -> tuple[float, float, int, int]:
        return self.observed, self.approach, self.executions, self.frames


def play_point(agents: int, targets: int, run: int, *, games: int, seed: int) -> dict[str, Any]:
    """One run of one point and what it measured."""
    config = resolve(
        overrides={
            "agents": agents,
            "games": games,
            "runs": run + 1,
            "seed": seed,
            "workers": 1,
            "game": {"via_points": targets},
        }
    )
    population = LocalPopulation.build(config)
    kinematic = population.world.backend
    assert isinstance(kinematic, KinematicBackend)
    clock = ArmClock(kinematic)
    population.world.backend = clock
    baseline: dict[str, Any] = {}
    measured = schedule.random_baseline_success

    def timed_baseline(*args: Any, **kwargs: Any) -> float:
        before, own, cpu = clock.reading(), clock.own_cpu, time.process_time()
        try:
            return measured(*args, **kwargs)
        finally:
            baseline["cpu"] = time.process_time() - cpu
            baseline["before"], baseline["own"] = before, own

    schedule.random_baseline_success = timed_baseline  # type: ignore[assignment]
    try:
        cpu = time.process_time()
        result = population.play(config, run=run, run_seed=run_seeds(seed, run + 1)[run])
        cpu = time.process_time() - cpu
    finally:
        schedule.random_baseline_success = measured  # type: ignore[assignment]
    observed, approach, executions, frames = baseline.get("before", clock.reading())
    final = final_measures(
        games=result.games, windows=result.windows, baselines=[result.baseline_success]
    )
    return {
        "agents": agents,
        "targets": targets,
        "run": run,
        "games": games,
        "seed": seed,
        **final,
        # the games' own: without the baseline's, nor the arm clock's bookkeeping during them
        "cpu_ms_per_game": 1000.0
        * (cpu - baseline.get("cpu", 0.0) - baseline.get("own", clock.own_cpu))
        / games,
        "arm_observed_s_per_game": observed / games,
        "arm_approach_s_per_game": approach / games,
        "executions_per_game": executions / games,
        "frames_per_observation": frames / max(executions, 1),
        "load": os.getloadavg()[0],
    }


def _span(values: list[float], digits: int) -> str:
    mean = statistics.fmean(values)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def table(points: list[dict[str, Any]]) -> list[str]:
    """The markdown table, one row per (agents, K)."""
    lines = [
        "| agents | K | runs | success | categories | random baseline | success / baseline "
        "| CPU ms/game | arm s/game (observed + approach) | frames/observation |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for agents, targets in sorted({(p["agents"], p["targets"]) for p in points}):
        runs = [p for p in points if (p["agents"], p["targets"]) == (agents, targets)]

        def of(key: str, runs: list[dict[str, Any]] = runs) -> list[float]:
            return [float(p[key]) for p in runs]

        ratio = [p["success"] / p["random_baseline_success"] for p in runs]
        cpu = of("cpu_ms_per_game")
        arm = [p["arm_observed_s_per_game"] + p["arm_approach_s_per_game"] for p in runs]
        lines.append(
            f"| {agents} | {targets} | {len(runs)} | {_span(of('success'), 3)} "
            f"| {_span(of('categories'), 1)} | {_span(of('random_baseline_success'), 3)} "
            f"| {_span(ratio, 2)} | {statistics.median(cpu):.2f} ({min(cpu):.2f}-{max(cpu):.2f})"
            f" | {statistics.fmean(of('arm_observed_s_per_game')):.2f} + "
            f"{statistics.fmean(of('arm_approach_s_per_game')):.2f} = {statistics.fmean(arm):.2f}"
            f" | {statistics.fmean(of('frames_per_observation')):.1f} |"
        )
    return lines


def figure(points: list[dict[str, Any]], out: Path, *, games: int) -> Path:
    """Success and baseline, categories, and CPU and arm time against K, per population."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for index, agents in enumerate(sorted({p["agents"] for p in points})):
        colour = f"C{index}"
        ks = sorted({p["targets"] for p in points if p["agents"] == agents})

        def series(key: str, agents: int = agents, ks: list[int] = ks) -> list[list[float]]:
            return [
                [float(p[key]) for p in points if (p["agents"], p["targets"]) == (agents, k)]
                for k in ks
            ]

        for axis, key, label in (
            (axes[0], "success", "success"),
            (axes[0], "random_baseline_success", "random baseline"),
            (axes[1], "categories", "categories"),
        ):
            values = series(key)
            style = ":" if key == "random_baseline_success" else "o-"
            axis.plot(ks, [statistics.fmean(v) for v in values], style, color=colour,
                      label=f"{agents} agents: {label}")  # fmt: skip
            axis.fill_between(ks, [min(v) for v in values], [max(v) for v in values],
                              color=colour, alpha=0.15)  # fmt: skip
        cpu = [statistics.median(v) for v in series("cpu_ms_per_game")]
        arm = [
            statistics.fmean(a) + statistics.fmean(b)
            for a, b in zip(
                series("arm_observed_s_per_game"), series("arm_approach_s_per_game"), strict=True
            )
        ]
        axes[2].plot(ks, cpu, "o-", color=colour, label=f"{agents} agents: CPU ms/game")
        axes[2].plot(ks, arm, "s--", color=colour, label=f"{agents} agents: arm s/game")
    axes[0].set_ylim(0, 1)
    axes[0].set_ylabel(f"final success (last 1000 of {games:,} games)")
    axes[1].set_ylabel("categories per agent")
    axes[2].set_ylabel("per game")
    for axis in axes:
        axis.set_xlabel("targets per action (K)")
        axis.set_xticks(sorted({p["targets"] for p in points}))
        axis.legend(fontsize=7)
    fig.suptitle("trajectory actions, imitator learns, cartesian space (band: runs' range)")
    fig.tight_layout()
    path = out / "trajectories_sweep.png"
    fig.savefig(path, dpi=110)
    return path


def _key(point: dict[str, Any]) -> tuple[Any, ...]:
    """What a stored point was measured for (a point stored without its seed matches none)."""
    return (point["agents"], point["targets"], point["run"], point["games"], point.get("seed"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 5])
    parser.add_argument("--targets", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--games", type=int, default=5_000)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "points.json"
    points: list[dict[str, Any]] = json.loads(store.read_text()) if store.exists() else []
    for run in range(args.runs):
        for agents in args.agents:
            for targets in args.targets:
                key = (agents, targets, run, args.games, args.seed)
                if any(_key(p) == key for p in points):
                    continue
                points.append(play_point(agents, targets, run, games=args.games, seed=args.seed))
                store.write_text(json.dumps(points, indent=1) + "\n")
                print(json.dumps(points[-1]), flush=True)
    # what this call asked for, whatever else the folder holds from earlier calls
    wanted = {
        (a, k, r, args.games, args.seed)
        for a in args.agents
        for k in args.targets
        for r in range(args.runs)
    }
    chosen = [p for p in points if _key(p) in wanted]
    print("\n".join(table(chosen)))
    print(f"drawn: {figure(chosen, args.out, games=args.games)}")
    loads = [p["load"] for p in chosen]
    print(f"load average (1 min) over the points: {min(loads):.1f}-{max(loads):.1f}")


if __name__ == "__main__":
    main()
