"""The initiator-learns game and its modifications for populations, against population size.

For each variant (the paper's game and each option of agents/population_rules.py) and each
population size, runs ``imitation simulate --preset fig12`` with the variant's options into
OUT/VARIANT/AGENTSagents and collects every run's final success, categories and random
baseline from summary.json; prints a markdown table (mean and the runs' range) and draws
OUT/initiator_population_sweep.png (success and baseline against population size, per variant).

    nice -n 10 python -m benchmarks.game.sweep_initiator_population --out /tmp/ipsweep --runs 5

Folders that already hold a summary.json are read, not run again, so an interrupted sweep
resumes where it stopped.

Feeds docs/results.md, *The initiator-learns game for populations* ("The sweep").
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt

#: variant name -> the options it adds to fig12's
VARIANTS: dict[str, list[str]] = {
    "paper": [],
    "imitator-tally": ["--imitator-tally"],
    "imitator-search": ["--imitator-search", "0.3"],
    "initiator-search": ["--initiator-search", "0.3"],
}


def run_one(out: Path, variant: str, agents: int, games: int, runs: int, seed: int) -> dict:
    """The summary of one point, running it first if its folder has none of these games, runs
    and seed (a folder of an earlier call with other ones is run again)."""
    folder = out / variant / f"{agents}agents"
    summary = folder / "summary.json"
    if not summary.exists() or not _measured(folder, games=games, runs=runs, seed=seed):
        command = [
            sys.executable, "-m", "imitation_games", "simulate", "--preset", "fig12",
            "--agents", str(agents), "--games", str(games), "--runs", str(runs),
            "--seed", str(seed), "--workers", "1", "--out", str(folder), "--replace",
            *VARIANTS[variant],
        ]  # fmt: skip
        subprocess.run(command, check=True, capture_output=True)
    return json.loads(summary.read_text())


def _measured(folder: Path, *, games: int, runs: int, seed: int) -> bool:
    """Whether the run folder ``folder`` is of ``games`` games, ``runs`` runs and ``seed``."""
    config = tomllib.loads((folder / "config.toml").read_text())
    return (config.get("games"), config.get("runs"), config.get("seed")) == (games, runs, seed)


def _per_run(summary: dict, key: str) -> list[float]:
    return [float(run[key]) for run in summary["final_per_run"]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 3, 5, 10])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--games", type=int, default=5_000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    table = ["| variant | agents | success (runs) | categories (runs) | baseline | above |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    curves: dict[str, list[tuple[int, float, float, float, float]]] = {}
    for variant in args.variants:
        for agents in args.agents:
            summary = run_one(args.out, variant, agents, args.games, args.runs, args.seed)
            success = _per_run(summary, "success")
            categories = _per_run(summary, "categories")
            final = summary["final"]
            mean, base = float(final["success"]), float(final["random_baseline_success"])
            table.append(
                f"| {variant} | {agents} | {mean:.3f} ({min(success):.3f}-{max(success):.3f}) "
                f"| {float(final['categories']):.1f} ({min(categories):.1f}-"
                f"{max(categories):.1f}) | {base:.3f} | {mean - base:+.3f} |"
            )
            curves.setdefault(variant, []).append((agents, mean, min(success), max(success), base))
            print(table[-1], flush=True)
    print("\n".join(table))
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for index, (variant, points) in enumerate(curves.items()):
        colour = f"C{index}"
        xs = [p[0] for p in points]
        axis.plot(xs, [p[1] for p in points], "o-", color=colour, label=f"{variant}: success")
        axis.fill_between(xs, [p[2] for p in points], [p[3] for p in points], color=colour,
                          alpha=0.15)  # fmt: skip
        axis.plot(xs, [p[4] for p in points], ":", color=colour, label=f"{variant}: random")
    axis.set_xscale("log")
    axis.set_xticks(args.agents, [str(n) for n in args.agents])
    axis.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axis.set_xlabel("agents")
    axis.set_ylabel(f"final success (last 1000 games of {args.games:,})")
    axis.set_ylim(0, 1)
    axis.set_title(f"initiator learns, motor space: {args.runs} runs a point (band: their range)")
    axis.legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(args.out / "initiator_population_sweep.png", dpi=110)


if __name__ == "__main__":
    main()
