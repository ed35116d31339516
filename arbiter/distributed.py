"""The arbiter of a distributed experiment: the same games, driven through Zenoh proxies.

Each world gets a thread that plays one game at a time on it; pairs are drawn in game order
from the run's generator, and a game waits until both its agents are free, so with one world
the games are serial and identical to ``imitation simulate``'s. A voided game (a participant
left or did not answer) changes no memory; its number is played again with a new pair.
"""

from __future__ import annotations

import heapq
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from agents.remote import RemoteAgent
from arbiter.baseline import random_baseline_success
from arbiter.config import ExperimentConfig
from arbiter.game import GameRecord, GameVoided, play_game
from arbiter.measures import WindowRecorder, WindowRow
from arbiter.run import Pairing, RunResult
from protocol.codec import encode
from protocol.errors import GameError
from protocol.keys import Keys
from protocol.messages import GameId
from world.remote import RemoteWorld

from .membership import Membership

logger = logging.getLogger(__name__)


@dataclass
class _Schedule:
    """The shared state of one run's world threads, guarded by ``changed``."""

    games: int
    next_number: int = 1
    retry: list[int] = field(default_factory=list)
    busy: set[str] = field(default_factory=set)
    changed: threading.Condition = field(default_factory=threading.Condition)


class DistributedArbiter:
    """Drives the runs of one experiment over a session."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        config: ExperimentConfig,
        *,
        agent_ids: list[str],
        world_ids: list[str],
        timeout: float = 10.0,
        stop: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.config = config
        self.agent_ids = sorted(agent_ids)
        self.world_ids = sorted(world_ids)
        self.timeout = timeout
        self.stop = stop or threading.Event()
        self.membership = Membership(session, keys)
        self.agents = {a: RemoteAgent(session, keys, a, timeout=timeout) for a in self.agent_ids}
        self.worlds = {w: RemoteWorld(session, keys, w, timeout=timeout) for w in self.world_ids}
        self.voided = 0

    def publish(self, key: str, body: dict[str, Any]) -> None:
        """Publish a result or event for anyone following the run."""
        self.session.put(key, encode(body))

    def event(self, kind: str, **details: Any) -> None:
        """Log and publish a run event."""
        logger.info("%s %s", kind, " ".join(f"{k}={v}" for k, v in details.items()))
        self.publish(self.keys.events, {"event": kind, **details})

    def wait_for_population(self, timeout: float | None) -> None:
        """Wait until every requested agent and world is live; TimeoutError naming the missing."""
        if not self.membership.wait_for(
            agents=set(self.agent_ids), worlds=set(self.world_ids), timeout=timeout, stop=self.stop
        ):
            missing = sorted(
                (set(self.agent_ids) - self.membership.live("agent"))
                | (set(self.world_ids) - self.membership.live("world"))
            )
            raise TimeoutError(
                f"still waiting for {', '.join(missing) or 'nothing'} after {timeout} s"
            )

    def play_run(
        self,
        run: int,
        run_seed: int,
        *,
        on_game: Callable[[GameRecord], None] | None = None,
        on_window: Callable[[WindowRow], None] | None = None,
    ) -> RunResult:
        """Play one run; returns its games in order and its windows."""
        began = time.perf_counter()
        config = self.config
        for agent_id in self.agent_ids:
            self.agents[agent_id].reset(run)
        self.membership.events()  # arrivals before the run are not rejoins
        result = RunResult(run=run, run_seed=run_seed)
        recorder = WindowRecorder(run=run, agents=self.agent_ids, window=config.window)
        pairing = Pairing(run_seed)
        schedule = _Schedule(config.games)
        finished: queue.SimpleQueue[GameRecord] = queue.SimpleQueue()
        threads = [
            threading.Thread(
                target=self._world_loop,
                name=f"world-{w}",
                args=(w, run, run_seed, pairing, schedule, finished),
                daemon=True,
            )
            for w in self.world_ids
        ]
        for thread in threads:
            thread.start()
        self.event(
            "run-started",
            run=run,
            games=config.games,
            agents=len(self.agent_ids),
            worlds=len(self.world_ids),
        )
        waiting: dict[int, GameRecord] = {}
        next_to_record = 1
        try:
            while next_to_record <= config.games:
                if self.stop.is_set():
                    raise KeyboardInterrupt
                try:
                    record = finished.get(timeout=0.2)
                except queue.Empty:
                    self._rejoins(run, recorder)
                    continue
                waiting[record.game.game] = record
                while next_to_record in waiting:
                    record = waiting.pop(next_to_record)
                    result.games.append(record)
                    recorder.record(record)
                    if on_game is not None:
                        on_game(record)
                    if recorder.pending == config.window or next_to_record == config.games:
                        row = recorder.close(self._repertoires())
                        result.windows.append(row)
                        self.publish(self.keys.windows, row.__dict__)
                        if on_window is not None:
                            on_window(row)
                    next_to_record += 1
        finally:
            with schedule.changed:
                schedule.next_number = config.games + 1
                schedule.retry.clear()
                schedule.changed.notify_all()
            for thread in threads:
                thread.join(timeout=self.timeout + 5)
        result.final_sizes = [recorder.sizes[a] for a in self.agent_ids]
        world = self.worlds[self.world_ids[0]]
        result.baseline_success = random_baseline_success(
            world,
            world_id=self.world_ids[0],
            sizes=result.final_sizes,
            space=config.action_space,
            games=config.baseline_games,
            run=run,
            run_seed=run_seed,
        )
        result.wall_seconds = time.perf_counter() - began
        self.event("run-finished", run=run, games=len(result.games), voided=self.voided)
        return result

    def _repertoires(self) -> list[Any]:
        live = self.membership.live("agent")
        repertoires = []
        for agent_id in self.agent_ids:
            if agent_id not in live:
                continue
            try:
                repertoires.append(self.agents[agent_id].repertoire())
            except GameError as exc:
                logger.warning("no repertoire from %s for the category variance: %s", agent_id, exc)
        return repertoires

    def _rejoins(self, run: int, recorder: WindowRecorder) -> None:
        for kind, name, arrived in self.membership.events():
            if kind != "agent" or name not in self.agents:
                if kind == "world":
                    self.event("world-joined" if arrived else "world-left", world=name)
                continue
            if not arrived:
                self.event("agent-left", agent=name)
                continue
            try:
                status = self.agents[name].status()
                if status.get("run") != run:
                    self.agents[name].reset(run)
                    recorder.set_size(name, 0)
                else:
                    recorder.set_size(name, int(status.get("size", 0)))
                self.event("agent-rejoined", agent=name, size=recorder.sizes[name])
            except GameError as exc:
                logger.warning("%s came back but does not answer: %s", name, exc)

    def _next_game(
        self, world_id: str, pairing: Pairing, schedule: _Schedule
    ) -> tuple[int, str, str] | None:
        """The next game for this world: number, initiator, imitator; None when none is left."""
        with schedule.changed:
            while True:
                if self.stop.is_set():
                    return None
                if schedule.retry or schedule.next_number <= schedule.games:
                    break
                return None
            number = heapq.heappop(schedule.retry) if schedule.retry else schedule.next_number
            if number == schedule.next_number:
                schedule.next_number += 1
            # Draw among the agents that are there; wait for a world and two agents.
            while True:
                live_agents = sorted(self.membership.live("agent") & set(self.agent_ids))
                if (
                    world_id in self.membership.live("world") and len(live_agents) >= 2
                ) or self.stop.is_set():
                    break
                schedule.changed.wait(timeout=0.2)
            if self.stop.is_set():
                return None
            i, m = pairing.draw(len(live_agents))
            initiator, imitator = live_agents[i], live_agents[m]
            while (
                initiator in schedule.busy or imitator in schedule.busy
            ) and not self.stop.is_set():
                schedule.changed.wait(timeout=0.2)
            schedule.busy.update((initiator, imitator))
            return number, initiator, imitator

    def _world_loop(
        self,
        world_id: str,
        run: int,
        run_seed: int,
        pairing: Pairing,
        schedule: _Schedule,
        finished: queue.SimpleQueue[GameRecord],
    ) -> None:
        world = self.worlds[world_id]
        while True:
            chosen = self._next_game(world_id, pairing, schedule)
            if chosen is None:
                return
            number, initiator, imitator = chosen
            try:
                record = play_game(
                    game=GameId(run, number),
                    run_seed=run_seed,
                    initiator=self.agents[initiator],
                    imitator=self.agents[imitator],
                    world=world,
                    world_id=world_id,
                    variant=self.config.variant,
                    space=self.config.action_space,
                    lease_duration=4 * self.timeout,
                )
            except GameVoided as void:
                with schedule.changed:
                    self.voided += 1
                self.event(
                    "game-voided",
                    run=run,
                    game=number,
                    initiator=initiator,
                    imitator=imitator,
                    reason=void.reason,
                )
                with schedule.changed:
                    heapq.heappush(schedule.retry, number)
                    schedule.busy.difference_update((initiator, imitator))
                    schedule.changed.notify_all()
                # Give the membership a moment to notice who left before drawing again.
                self.membership.wait_change(timeout=0.5)
                continue
            with schedule.changed:
                schedule.busy.difference_update((initiator, imitator))
                schedule.changed.notify_all()
            finished.put(record)

    def close(self) -> None:
        """Stop following the membership."""
        self.membership.close()
