"""One run of an experiment in one process: every agent and one world, as plain objects.

The schedule (pairing, draw-ahead, voids, windows) is :mod:`arbiter.schedule`'s, the very one
the distributed arbiter plays its runs through.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from imitation_games.arbiter.game import GameRecord
from imitation_games.arbiter.measures import WindowRow
from imitation_games.arbiter.plan import RunPlan
from imitation_games.arbiter.schedule import RunResult, RunScheduler
from imitation_games.protocol.ports import AgentPort, WorldPort

__all__ = ["RunResult", "play_local_run"]


def play_local_run(
    *,
    plan: RunPlan,
    run: int,
    run_seed: int,
    agents: Sequence[AgentPort],
    world: WorldPort,
    world_id: str,
    on_game: Callable[[GameRecord], None] | None = None,
    on_window: Callable[[WindowRow], None] | None = None,
) -> RunResult:
    """Play ``plan.games`` games of one run on one world, every agent always there.

    The agents start the run empty. A voided game (a world that cannot see the gripper voids
    a game as a departure does) is played again with a new pair; ``MAX_VOIDS_IN_A_ROW`` voids
    in a row raise :class:`arbiter.schedule.TooManyVoids`.
    """
    return RunScheduler(
        plan=plan,
        run=run,
        run_seed=run_seed,
        agents={agent.agent_id: agent for agent in agents},
        worlds={world_id: world},
        on_game=on_game,
        on_window=on_window,
    ).play()
