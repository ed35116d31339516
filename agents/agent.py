"""An agent: its category memory and its part in each imitation game.

The agent is the in-process implementation of :class:`protocol.ports.AgentPort`; the Zenoh
agent process serves the very same object.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imitation_games.agents import _dtw
from imitation_games.agents.body import Body
from imitation_games.agents.category import ActionCategory, FloatArray
from imitation_games.agents.memory import CategoryMemory
from imitation_games.agents.merging import changed_categories, merge_close
from imitation_games.agents.params import GameParams
from imitation_games.agents.population_rules import imitator_update, initiator_search_feedback
from imitation_games.agents.rules import (
    add_random_category,
    do_other_updates,
    find_action,
    imitator_feedback,
    initiator_feedback,
)
from imitation_games.core.seeding import STREAM_DECISION, keyed_rng
from imitation_games.core.types import WorldInfo
from imitation_games.protocol.errors import BadRequest, Busy, UnknownGame
from imitation_games.protocol.messages import GameId, GameStart, Performance, Role
from imitation_games.protocol.ports import Done, WorldDirectory

logger = logging.getLogger(__name__)

#: the highest run number an agent accepts
MAX_RUN = 2**31 - 1


@dataclass
class _Game:
    """What an agent keeps while one game is under way."""

    start: GameStart
    memory: CategoryMemory
    body: Body
    rng: np.random.Generator
    #: the initiator's performed category, or the imitator's recognised one
    category_id: int | None = None
    observation: FloatArray | None = None
    cut_short: bool = False
    judged: bool | None = None
    concluded: bool = False


def check_observation(observation: object) -> FloatArray:
    """``observation`` as a finite float64 ``(T, 3)`` array, or BadRequest saying why not."""
    try:
        array = np.asarray(observation, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise BadRequest(f"observation is not numeric: {exc}") from None
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] < 1:
        raise BadRequest(f"an observation has shape (T, 3) with T >= 1, got {array.shape}")
    # the C check for the usual dense array (a fraction of numpy's reduction overhead)
    finite = _dtw.all_finite(array) if array.flags.c_contiguous else np.isfinite(array).all()
    if not finite:
        raise BadRequest("observation has NaN or infinite values")
    return array


class Agent:
    """One agent: a category memory and the decisions of the paper's games.

    ``worlds`` gives the port of the world that a game's lease names. ``on_commit`` is called
    with the kept memory after each committed game (an agent process persists it there).
    """

    def __init__(
        self,
        agent_id: str,
        *,
        params: GameParams,
        worlds: WorldDirectory,
        memory: CategoryMemory | None = None,
        run: int = 0,
        on_commit: Callable[[Agent], None] | None = None,
    ) -> None:
        self._id = agent_id
        self.params = params
        self._worlds = worlds
        self.memory = memory if memory is not None else CategoryMemory()
        self.run = run
        #: the last game this agent committed (None before its first in the run)
        self.last_committed: GameId | None = None
        self._on_commit = on_commit
        self._infos: dict[str, WorldInfo] = {}
        self._game: _Game | None = None

    @property
    def agent_id(self) -> str:
        """This agent's name in the population."""
        return self._id

    @property
    def busy(self) -> bool:
        """True while a game is under way."""
        return self._game is not None

    @property
    def staged(self) -> GameId | None:
        """The game under way, if any."""
        return self._game.start.game if self._game is not None else None

    @property
    def concluded(self) -> bool:
        """True when the game under way is concluded and waits for its commit."""
        return self._game is not None and self._game.concluded

    def concluded_game(self) -> tuple[GameId, CategoryMemory] | None:
        """The concluded game waiting for its commit and its staged memory (what a memory
        file keeps when the agent stops before the commit came), if any."""
        game = self._game
        if game is None or not game.concluded:
            return None
        return game.start.game, game.memory

    # -- the steps of a game ------------------------------------------------------------

    def _begin(self, start: GameStart, role: Role) -> _Game:
        if start.role is not role:
            raise BadRequest(
                f"{self._id} was asked to act as {role.name.lower()} in a game "
                f"that names it {Role(start.role).name.lower()}"
            )
        if self._id not in start.lease.agents:
            raise BadRequest(f"the lease of game {start.game} is not for {self._id}")
        if start.game.run != self.run:
            raise UnknownGame(f"{self._id} is in run {self.run}, not run {start.game.run}")
        if self._game is not None:
            raise Busy(f"{self._id} is already in game {self._game.start.game}")
        world = self._worlds(start.lease.world_id)
        info = self._infos.get(start.lease.world_id)
        if info is None:
            info = self._infos[start.lease.world_id] = world.info()
        game = _Game(
            start=start,
            memory=self.memory.copy(),
            body=Body(world, info, start, self._id, targets=self.params.via_points),
            rng=keyed_rng(start.run_seed, STREAM_DECISION, start.game.game, int(role)),
        )
        self._game = game
        return game

    def _current(self, game_id: GameId, role: Role | None = None) -> _Game:
        game = self._game
        if game is None or game.start.game != game_id:
            raise UnknownGame(f"{self._id} is not playing game {game_id}")
        if role is not None and game.start.role is not role:
            raise UnknownGame(f"{self._id} is not the {role.name.lower()} of game {game_id}")
        return game

    def _staged(
        self, start: GameStart, role: Role, step: Callable[[_Game], Performance]
    ) -> Performance:
        game = self._begin(start, role)
        try:
            return step(game)
        except BaseException:
            # A step that fails leaves the agent as it was before the game.
            self._game = None
            raise

    def initiate(self, start: GameStart) -> Performance:
        """As initiator: choose a category uniformly, count its use, and perform it."""

        def step(game: _Game) -> Performance:
            if len(game.memory) == 0:
                add_random_category(game.memory, game.body, game.rng)
                game.cut_short = True
                return Performance(None)
            categories = list(game.memory)
            chosen = game.memory.tally(categories[int(game.rng.integers(len(categories)))], uses=1)
            game.category_id = chosen.id
            return Performance(game.body.perform(chosen.action))

        return self._staged(start, Role.INITIATOR, step)

    def imitate(self, start: GameStart, observation: FloatArray) -> Performance:
        """As imitator: categorise the observation O1 and perform the category found (a_rec)."""
        observed = check_observation(observation)

        def step(game: _Game) -> Performance:
            game.observation = observed
            if len(game.memory) == 0:
                if start.variant == "imitator-learns":
                    find_action(game.memory, game.body, observed)
                else:
                    # findaction needs the calibration this game does without.
                    add_random_category(game.memory, game.body, game.rng)
                game.cut_short = True
                return Performance(None)
            recognised = game.memory.nearest(observed)
            game.category_id = recognised.id
            return Performance(game.body.perform(recognised.action))

        return self._staged(start, Role.IMITATOR, step)

    def judge(self, game_id: GameId, observation: FloatArray) -> bool:
        """As initiator: categorise the imitation O2; success iff it is the category performed.

        In the initiator-learns game the initiator applies its update (fig. 11) here.
        """
        game = self._current(game_id, Role.INITIATOR)
        observed = check_observation(observation)
        if game.category_id is None or game.judged is not None:
            raise UnknownGame(f"game {game_id} is not waiting for {self._id}'s judgement")
        performed = game.memory.get(game.category_id)
        recognised = game.memory.nearest(observed)
        success = recognised.id == performed.id
        if success:
            performed = recognised = game.memory.tally(performed, successes=1)
        if game.start.variant == "initiator-learns" and self.params.initiator_search > 0.0:
            initiator_search_feedback(
                game.memory,
                performed,
                game.body,
                observed,
                game.rng,
                success=success,
                params=self.params,
            )
        elif game.start.variant == "initiator-learns":
            initiator_feedback(
                game.memory, performed, recognised, game.body, success=success, params=self.params
            )
        game.judged = success
        return success

    def conclude(self, game_id: GameId, *, success: bool) -> int:
        """Apply the imitator's feedback (imitator-learns) and do-other-updates, staged."""
        game = self._current(game_id)
        if game.concluded:
            raise UnknownGame(f"game {game_id} is already concluded for {self._id}")
        # An initiator that never judged an imitation was in a game the imitator's empty
        # memory cut short: like the imitator, it does no other updates.
        played = not game.cut_short and not (
            game.start.role is Role.INITIATOR and game.judged is None
        )
        if played:
            self._imitator_update(game, success=success)
            do_other_updates(game.memory, game.body, game.rng, params=self.params)
            if self.params.merge_distance > 0.0:
                merge_close(
                    game.memory,
                    changed_categories(game.memory, self.memory),
                    distance=self.params.merge_distance,
                )
        game.concluded = True
        return len(game.memory)

    def _imitator_update(self, game: _Game, *, success: bool) -> None:
        """The imitator's update of the category it recognised: update-feedback (fig. 5) in
        the imitator-learns game; in the initiator-learns game only under the population
        rules (imitator_tally, imitator_search)."""
        if game.start.role is not Role.IMITATOR:
            return
        learns = game.start.variant == "imitator-learns"
        if not (learns or self.params.imitator_tally or self.params.imitator_search > 0.0):
            return
        assert game.category_id is not None and game.observation is not None
        recognised = game.memory.get(game.category_id)
        if learns:
            imitator_feedback(
                game.memory,
                recognised,
                game.body,
                game.observation,
                success=success,
                params=self.params,
            )
        else:
            imitator_update(
                game.memory,
                recognised,
                game.body,
                game.observation,
                game.rng,
                success=success,
                params=self.params,
            )

    def commit(self, game_id: GameId) -> None:
        """Keep the concluded game's staged memory."""
        game = self._current(game_id)
        if not game.concluded:
            raise UnknownGame(f"game {game_id} is not concluded for {self._id}")
        self.memory = game.memory
        self._game = None
        self.last_committed = game_id
        if self._on_commit is not None:
            self._on_commit(self)

    def commit_decided(self, game_id: GameId) -> bool:
        """Keep ``game_id`` if it is the concluded game under way; otherwise change nothing
        and return False (the agent lost it in a restart, or it was settled already)."""
        game = self._game
        if game is None or game.start.game != game_id or not game.concluded:
            return False
        self.commit(game_id)
        return True

    def abort(self, game_id: GameId) -> None:
        """Drop whatever the game staged; the memory stays as before it."""
        if self._game is not None and self._game.start.game == game_id:
            logger.info("%s: game %s aborted, nothing of it kept", self._id, game_id)
            self._game = None

    # -- the port's requests for later: in one process each is done at once ---------------

    def initiate_later(self, start: GameStart) -> Done[Performance]:
        """:meth:`initiate`, done now."""
        return Done(lambda: self.initiate(start))

    def imitate_later(self, start: GameStart, observation: FloatArray) -> Done[Performance]:
        """:meth:`imitate`, done now."""
        return Done(lambda: self.imitate(start, observation))

    def judge_later(self, game_id: GameId, observation: FloatArray) -> Done[bool]:
        """:meth:`judge`, done now."""
        return Done(lambda: self.judge(game_id, observation))

    def conclude_later(self, game_id: GameId, *, success: bool) -> Done[int]:
        """:meth:`conclude`, done now."""
        return Done(lambda: self.conclude(game_id, success=success))

    def abort_later(self, game_id: GameId) -> Done[None]:
        """:meth:`abort`, done now."""
        return Done(lambda: self.abort(game_id))

    # -- what the arbiter may read ------------------------------------------------------

    def repertoire_actions(self) -> FloatArray:
        """The kept categories' actions, one flattened action a row."""
        return self.memory.actions()

    def size(self) -> int:
        """The number of kept categories."""
        return len(self.memory)

    def reset(self, run: int, *, force: bool = False) -> None:
        """Start run ``run`` with an empty memory: the run after this agent's, or any run when
        its memory is empty (a new agent, or a stranger to the experiment with nothing to
        lose). A reset that would wipe a memory for any other run is refused, unless
        ``force`` (the arbiter was told to reset the agents it finds)."""
        if self._game is not None:
            raise Busy(f"{self._id} is in game {self._game.start.game}; cannot reset")
        if isinstance(run, bool) or not isinstance(run, int) or not 0 <= run <= MAX_RUN:
            raise BadRequest(f"run must be a whole number from 0 to {MAX_RUN}, got {run!r}")
        if len(self.memory) > 0 and run != self.run + 1 and not force:
            raise BadRequest(
                f"{self._id} holds {len(self.memory)} categories of run {self.run}; only run "
                f"{self.run + 1} may start over them, not run {run}"
            )
        self.memory = CategoryMemory()
        self.run = run
        self.last_committed = None

    def categories(self) -> list[ActionCategory]:
        """The kept categories (immutable), for inspection and persistence."""
        return list(self.memory)
