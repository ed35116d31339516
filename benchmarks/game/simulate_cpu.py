"""Benchmark: the CPU of one ``imitation simulate`` run, start-up included, and where it goes.

Run: ``python -m benchmarks.game.simulate_cpu`` (about a minute on a quiet 2-core machine);
it feeds docs/results.md, "The game's own CPU".
``--before IMITATION`` also runs another checkout's ``imitation`` command (for example one
installed from the base commit) alternately with this one, and prints the ratio.

1. Whole process: ``imitation simulate --agents 2 --games 10000 --runs 1 --workers 1`` as a
   child process, ``--repeats`` times; its CPU is user + system of the whole process tree
   (``getrusage(RUSAGE_CHILDREN)`` before and after, so any process it starts counts too). The
   checkouts alternate, the order turning every repeat. The median is printed with the spread,
   and the load average before and after: on a shared machine CPU seconds grow with the load
   (caches and cores are shared), so only figures measured side by side in one run compare.
2. Breakdown (one more run of each checkout, in a child process that wraps the phases' functions
   with ``time.process_time``): start-up (interpreter, imports, options, the population), the
   games, the random baseline, the measures (category variance of every window), the outputs
   (CSV, JSON, README) and the figures. Start-up is what is left of the process's CPU.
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
from typing import Any

PHASES = ("start-up", "games", "baseline", "measures", "outputs", "figures")


def _argv(games: int, agents: int, out: Path) -> list[str]:
    return [
        "simulate",
        "--agents",
        str(agents),
        "--games",
        str(games),
        "--runs",
        "1",
        "--workers",
        "1",
        "--out",
        str(out),
        "--replace",
    ]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def whole_run(imitation: str, *, games: int, agents: int) -> float:
    """CPU seconds (user + system, the whole process tree) of one simulate run."""
    with tempfile.TemporaryDirectory() as tmp:
        before = _children_cpu()
        subprocess.run(
            [imitation, *_argv(games, agents, Path(tmp) / "out")],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        return _children_cpu() - before


def breakdown(python: str, *, games: int, agents: int) -> dict[str, float]:
    """CPU seconds per phase of one run, measured in a child process of ``python``."""
    with tempfile.TemporaryDirectory() as tmp:
        before = _children_cpu()
        # the script by its path, not -m: ``python`` may be another checkout's interpreter,
        # whose own package then plays the run
        done = subprocess.run(
            [python, __file__, "--child", "--games", str(games), "--agents", str(agents)],
            check=True,
            capture_output=True,
            text=True,
            env={**os.environ, "BENCH_OUT": str(Path(tmp) / "out")},
        )
        total = _children_cpu() - before
    phases: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    phases["start-up"] = total - sum(phases.values())
    phases["total"] = total
    return phases


def _child(games: int, agents: int) -> None:
    """Play the run in this process with each phase's functions timed; print the phases."""
    spent = dict.fromkeys(PHASES[1:], 0.0)

    def timed(phase: str, function: Any, *, less: tuple[str, ...] = ()) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            inner = {name: spent[name] for name in less}
            began = time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                # what the phases timed inside it took is theirs, not this one's
                nested = sum(spent[name] - inner[name] for name in less)
                spent[phase] += time.process_time() - began - nested

        return wrapper

    from imitation_games.app import cli
    from imitation_games.app import population as population_module
    from imitation_games.app import simulate as simulate_module
    from imitation_games.arbiter import output
    from imitation_games.arbiter.schedule import RunScheduler

    RunScheduler._baseline = timed("baseline", RunScheduler._baseline)  # type: ignore[method-assign]
    RunScheduler._variance = timed("measures", RunScheduler._variance)  # type: ignore[method-assign]
    # the function that plays the runs, as app.population imports it (play_local_run; play_run
    # in a checkout from before the rename), or in one from before app.population (--before),
    # app.simulate's play_run
    player = "play_local_run" if hasattr(population_module, "play_local_run") else "play_run"
    caller: Any = population_module if hasattr(population_module, player) else simulate_module
    setattr(caller, player, timed("games", getattr(caller, player), less=("baseline", "measures")))
    output.draw_figures = timed("figures", output.draw_figures)  # type: ignore[assignment]
    for name in ("write_outputs", "write_repertoires", "write_readme", "write_config"):
        setattr(
            simulate_module,
            name,
            timed("outputs", getattr(simulate_module, name), less=("figures",)),
        )
    out = Path(os.environ["BENCH_OUT"])
    with open(os.devnull, "w") as quiet:
        stdout, sys.stdout = sys.stdout, quiet
        try:
            cli.main(_argv(games, agents, out))
        finally:
            sys.stdout = stdout
    print(json.dumps(spent))


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):6.2f} s (min {min(values):.2f}, max {max(values):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--games", type=int, default=10_000)
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--before", metavar="IMITATION", help="another checkout's imitation command to compare"
    )
    parser.add_argument("--no-breakdown", action="store_true")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.games, args.agents)
        return
    # here, not at the top: the child above runs under any checkout's interpreter
    from benchmarks.common import load_average

    here = str(Path(sys.executable).with_name("imitation"))
    commands = {"this checkout": here}
    if args.before:
        commands = {"before": args.before, "after (this checkout)": here}
    print(
        f"imitation simulate --agents {args.agents} --games {args.games} --runs 1 --workers 1, "
        f"{args.repeats} runs each, alternating (ABBA); {load_average()}"
    )
    cpu: dict[str, list[float]] = {name: [] for name in commands}
    for repeat in range(args.repeats):
        # the order turns every repeat (ABBA...): a load that rises or falls through the
        # benchmark then weighs on both checkouts alike
        order = list(commands.items())
        for name, command in order if repeat % 2 == 0 else reversed(order):
            cpu[name].append(whole_run(command, games=args.games, agents=args.agents))
    for name, values in cpu.items():
        print(f"  {name:22s} CPU {_median(values)}")
    if args.before:
        after = statistics.median(cpu["after (this checkout)"])
        before = statistics.median(cpu["before"])
        print(f"  ratio after / before: {after / before:.3f}")
    print(f"  after: {load_average()}")
    if args.no_breakdown:
        return
    print("breakdown (CPU seconds of one run each):")
    rows = {
        name: breakdown(
            str(Path(command).with_name("python")), games=args.games, agents=args.agents
        )
        for name, command in commands.items()
    }
    print(f"  {'phase':10s}" + "".join(f"{name:>24s}" for name in rows))
    for phase in (*PHASES, "total"):
        print(f"  {phase:10s}" + "".join(f"{row[phase]:24.2f}" for row in rows.values()))
    print(f"  after: {load_average()}")


if __name__ == "__main__":
    main()
