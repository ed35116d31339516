"""Why the initiator-learns game collapses in populations: what happens to the categories.

Plays runs of the initiator-learns game in process (``imitation simulate``'s path, the very same
games) and, after every game, compares both participants' kept memories with what they were
before it: categories added (random additions), removed (with their usage and success ratio),
shifted by fig. 11 (the action moved) and only re-observed. Prints, per population size, the
per-agent rates per 1000 games over the second half of the run, the removed categories' mean
usage and ratio, the repertoire size, the success by repertoire size of the *imitator*, and how
long a category lives.

    python -m benchmarks.game.diagnose_initiator_population --agents 2 3 5 --games 20000 --runs 2

Extra game options go in ``--set key=value`` (a ``[game]`` option, e.g. ``--set
initiator_population=...``), so the same diagnosis measures a modified game.

Feeds docs/results.md, *The initiator-learns game for populations* ("Why it collapses,
measured").
"""

from __future__ import annotations

import argparse
import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imitation_games.agents.memory import CategoryMemory
from imitation_games.app.config import resolve
from imitation_games.app.population import LocalPopulation
from imitation_games.arbiter.game import GameRecord
from imitation_games.core.seeding import run_seeds


@dataclass
class Tally:
    """Counts over the second half of a run (the first half is the start-up): ``counts`` of
    the games, successes and categories added, removed, shifted and only re-observed."""

    counts: Counter[str] = field(default_factory=Counter)
    removed_usage: list[int] = field(default_factory=list)
    removed_ratio: list[float] = field(default_factory=list)
    lifetimes: list[int] = field(default_factory=list)
    sizes: list[int] = field(default_factory=list)
    by_imitator_size: dict[int, list[int]] = field(default_factory=lambda: defaultdict(list))
    by_initiator_size: dict[int, list[int]] = field(default_factory=lambda: defaultdict(list))


def _diff(
    before: CategoryMemory,
    after: CategoryMemory,
    tally: Tally,
    born: dict[int, int],
    game: int,
    counting: bool,
) -> None:
    old = {c.id: c for c in before}
    new = {c.id: c for c in after}
    for cid, category in new.items():
        if cid not in old:
            born[cid] = game
            if counting:
                tally.counts["added"] += 1
        elif counting and category.observation is not old[cid].observation:
            if np.array_equal(category.action, old[cid].action):
                tally.counts["reobserved"] += 1
            else:
                tally.counts["shifted"] += 1
    for cid, category in old.items():
        if cid not in new and counting:
            tally.counts["removed"] += 1
            tally.removed_usage.append(category.usage)
            tally.removed_ratio.append(category.success_ratio)
            tally.lifetimes.append(game - born.get(cid, 0))


def diagnose(agents: int, games: int, run: int, seed: int, game_options: dict[str, Any]) -> Tally:
    """One instrumented run of the initiator-learns game in motor space."""
    config = resolve(
        preset="fig12",
        overrides={
            "agents": agents,
            "games": games,
            "seed": seed,
            "baseline_games": 0,
            "workers": 1,
            "game": game_options,
        },
    )
    population = LocalPopulation.build(config)
    by_id = {a.agent_id: a for a in population.agents}
    kept = {a.agent_id: a.memory for a in population.agents}
    born: dict[str, dict[int, int]] = defaultdict(dict)
    tally = Tally()

    def on_game(record: GameRecord) -> None:
        number = record.game.game
        counting = number > games // 2
        sizes_before = {name: len(kept[name]) for name in (record.initiator, record.imitator)}
        for name in (record.initiator, record.imitator):
            agent = by_id[name]
            _diff(kept[name], agent.memory, tally, born[name], number, counting)
            kept[name] = agent.memory
        if counting:
            tally.counts["games"] += 1
            tally.counts["successes"] += record.success
            tally.sizes.append(sizes_before[record.initiator])
            tally.by_imitator_size[min(sizes_before[record.imitator], 10)].append(record.success)
            tally.by_initiator_size[min(sizes_before[record.initiator], 10)].append(record.success)

    population.play(config, run=run, run_seed=run_seeds(seed, run + 1)[run], on_game=on_game)
    return tally


def _mean(values: list[float]) -> float:
    return statistics.fmean(values) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 3, 5])
    parser.add_argument("--games", type=int, default=20_000)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    options: dict[str, Any] = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            options[key] = float(value) if "." in value else int(value)
        except ValueError:
            options[key] = value
    print(
        f"games {args.games}, runs {args.runs}, options {options}; rates per agent per "
        "1000 games over the second half"
    )
    header = (
        "agents success size added removed shifted reobserved rem.usage rem.ratio "
        "lifetime success-by-imitator-size(1,2,3,4+)"
    )
    print(header)
    for n in args.agents:
        tallies = [diagnose(n, args.games, r, args.seed, options) for r in range(args.runs)]
        total: Counter[str] = sum((t.counts for t in tallies), Counter())
        per = 1000.0 / (total["games"] * n)  # per agent per 1000 games
        rates = " ".join(
            f"{total[k] * per:.1f}" for k in ("added", "removed", "shifted", "reobserved")
        )
        merged: dict[int, list[int]] = defaultdict(list)
        for t in tallies:
            for size, outcomes in t.by_imitator_size.items():
                merged[min(size, 4)].extend(outcomes)
        by_size = " ".join(
            f"{_mean([float(x) for x in merged[s]]):.2f}({len(merged[s])})" for s in (1, 2, 3, 4)
        )
        print(
            f"{n} {total['successes'] / total['games']:.3f} "
            f"{_mean([float(s) for t in tallies for s in t.sizes]):.1f} {rates} "
            f"{_mean([float(u) for t in tallies for u in t.removed_usage]):.1f} "
            f"{_mean([r for t in tallies for r in t.removed_ratio]):.2f} "
            f"{_mean([float(x) for t in tallies for x in t.lifetimes]):.0f} {by_size}"
        )
        life = Counter(min(x // 500, 10) for t in tallies for x in t.lifetimes)
        print("   lifetimes (500-game bins, 10 = 5000+):", dict(sorted(life.items())))


if __name__ == "__main__":
    main()
