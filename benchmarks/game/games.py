"""Benchmark: games per second of the in-process imitation game, and the fig6 preset's wall time.

Run: ``python -m benchmarks.game.games`` (about a minute and a half on the 2-core machine:
the in-process part in one process, then one ``imitation simulate --preset fig6``, which uses
one worker per core). ``--no-fig6`` skips the second part.

1. In process: for 2, 5 and 20 agents, ``--games`` games of the default experiment (imitator
   learns, cartesian space, the current default noise and parameters) through ``play`` of a
   ``LocalPopulation``, no baseline; ``--repeats`` repeats with different seeds, and the median
   games/s is reported with the spread. The measures' category-distance kernel is called once
   before any timing. The cost of a game grows with the
   repertoire it searches (DTW nearest of every stored observation), so the mean repertoire
   size per agent at the end is reported too.
2. fig6: ``imitation simulate --preset fig6 --out DIR`` as a separate process (10 runs of
   10,000 games, 2 agents, one worker per core, baseline included): its wall time from outside
   and the summary's games/s, and its CPU time (user + system of all its processes). On a
   machine shared with other work the wall figures depend on the load (printed before and
   after); the CPU figures much less.

Feeds docs/results.md, *Performance*: *In-process games per second* and *fig6 wall time*.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import load_average
from imitation_games.app.config import resolve
from imitation_games.app.population import LocalPopulation
from imitation_games.arbiter.measures import category_distance
from imitation_games.core.seeding import run_seeds


def in_process(agents: int, games: int, seed: int) -> tuple[float, float, float]:
    """Games per wall second and per CPU second of one run, and the mean final repertoire
    size per agent."""
    config = resolve(overrides={"agents": agents, "games": games, "baseline_games": 0})
    population = LocalPopulation.build(config)
    run_seed = run_seeds(seed, 1)[0]
    began = time.perf_counter()
    cpu = time.process_time()
    result = population.play(config, run=0, run_seed=run_seed)
    seconds = time.perf_counter() - began
    cpu = time.process_time() - cpu
    return games / seconds, games / cpu, statistics.fmean(result.final_sizes)


def fig6(out: Path) -> tuple[float, float, dict]:
    """Wall seconds and CPU seconds (user + system, all its processes) of
    ``imitation simulate --preset fig6``, and its summary."""
    command = [
        sys.executable,
        "-m",
        "imitation_games",
        "simulate",
        "--preset",
        "fig6",
        "--out",
        str(out),
    ]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    began = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - began
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, json.loads(done.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", default="2,5,20", help="population sizes (comma list)")
    parser.add_argument("--games", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-fig6", action="store_true", help="skip the fig6 preset run")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    category_distance(np.zeros((1, 1)), np.zeros((1, 1)))
    compile_seconds = time.perf_counter() - t0
    print(
        f"cores: {os.cpu_count()}, load average before: "
        f"{load_average()}; "
        f"CD kernel ready in {compile_seconds:.2f} s"
    )
    print(f"\nIn-process games ({args.games} games, {args.repeats} repeats, seeds 0..):\n")
    print(
        "| agents | games/s (wall) median | min - max | games per CPU s median | "
        "CPU us/game | final categories per agent |"
    )
    print("|---|---|---|---|---|---|")
    for agents in (int(x) for x in args.agents.split(",")):
        rates, cpu_rates, sizes = [], [], []
        for repeat in range(args.repeats):
            rate, cpu_rate, size = in_process(agents, args.games, repeat)
            rates.append(rate)
            cpu_rates.append(cpu_rate)
            sizes.append(size)
        median = statistics.median(rates)
        cpu_median = statistics.median(cpu_rates)
        print(
            f"| {agents} | {median:.0f} | {min(rates):.0f} - {max(rates):.0f} | "
            f"{cpu_median:.0f} | {1e6 / cpu_median:.0f} | {statistics.fmean(sizes):.1f} |",
            flush=True,
        )
    if not args.no_fig6:
        with tempfile.TemporaryDirectory() as folder:
            wall, cpu, summary = fig6(Path(folder) / "fig6")
        final = summary["final"]
        cores = os.cpu_count() or 1
        print(
            f"\nfig6 preset (imitation simulate --preset fig6): wall {wall:.1f} s from outside, "
            f"{summary['wall_seconds']:.1f} s inside, {summary['games_per_second']:.0f} games/s "
            f"over {summary['runs']} x {summary['games']} games; CPU {cpu:.1f} s in all its "
            f"processes, i.e. at least {cpu / cores:.1f} s of wall time on {cores} idle cores; "
            f"final success {final['success']:.3f}, categories {final['categories']:.1f}"
        )
    print(f"after: {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
