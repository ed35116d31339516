"""The agents' host processes, as the distributed arbiter knows them: which agents share a
process (learnt from each agent's status reply), and what it asks of the agents one query per
process rather than one per agent: the repertoires for the category variance, and a run's
final categories."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from typing import Any

import zenoh

from imitation_games.agents.remote import RemoteAgent
from imitation_games.arbiter.repertoires import categories_from_wire
from imitation_games.core.arrays import FloatArray
from imitation_games.protocol.codec import encode
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.ports import PORT_FAILURES

logger = logging.getLogger(__name__)

#: what asking a host for its agents' final categories may raise (ValueError: a malformed reply)
_SAVE_FAILURES: tuple[type[Exception], ...] = (*PORT_FAILURES, ValueError)


class AgentHosts:
    """The host processes of ``agents``: an agent not heard of answers for itself."""

    def __init__(self, session: zenoh.Session, keys: Keys, agents: dict[str, RemoteAgent]) -> None:
        self._session = session
        self._keys = keys
        self._agents = agents
        #: agent -> the agent through which its host process answers for its repertoire
        self._answers_for: dict[str, str] = {}

    def learn(self, agent_id: str, status: dict[str, Any]) -> None:
        """Note which agents share ``agent_id``'s host process, from its status reply."""
        mates = status.get("host")
        if isinstance(mates, list) and agent_id in mates:
            lead = min(str(m) for m in mates)
            for mate in mates:
                if mate in self._agents:
                    self._answers_for[str(mate)] = lead

    def host_of(self, agent_id: str) -> str:
        """The agent through which ``agent_id``'s host process answers."""
        return self._answers_for.get(agent_id, agent_id)

    def _by_host(self, agent_ids: Iterable[str]) -> dict[str, list[str]]:
        groups: dict[str, list[str]] = {}
        for agent_id in agent_ids:
            groups.setdefault(self.host_of(agent_id), []).append(agent_id)
        return groups

    def flush(self, agent_id: str) -> None:
        """Send ``agent_id``'s deferred commit now, if it holds one: its host answers for it
        without the request that would have carried it (at most the pairs of the games drawn
        ahead, so at most two agents a world)."""
        try:
            self._agents[agent_id].flush()
        except PORT_FAILURES as exc:
            logger.warning("%s did not take the commit of its last game: %s", agent_id, exc)

    def repertoires(self, agent_ids: Sequence[str]) -> dict[str, FloatArray]:
        """The repertoires of ``agent_ids``: one query per host process, all under way at
        once. An agent its host leaves out, or whose host does not answer, is left out, with a
        warning. Each is published as it is fetched, so that a follower (the dashboard) sees
        every agent's categories without asking the agents itself (an observer may only read
        results/**)."""
        groups = self._by_host(agent_ids)
        for lead, names in groups.items():
            for name in names:
                if name != lead:
                    self.flush(name)
        asked = [
            (lead, names, self._agents[lead].host_repertoires(names))
            for lead, names in groups.items()
        ]
        repertoires: dict[str, FloatArray] = {}
        for lead, names, later in asked:
            try:
                got = later.wait()
            except PORT_FAILURES as exc:
                logger.warning(
                    "no repertoires from the host of %s for the category variance: %s", lead, exc
                )
                continue
            repertoires.update(got)
            missing = sorted(set(names) - got.keys())
            if missing:
                logger.warning("no repertoire from %s for the category variance", missing)
        for agent_id, actions in repertoires.items():
            self._session.put(
                self._keys.repertoire(agent_id), encode({"agent": agent_id, "actions": actions})
            )
        return repertoires

    def final_categories(
        self, run: int, agent_ids: Sequence[str]
    ) -> dict[str, list[dict[str, Any]]]:
        """Every agent's whole categories at the end of run ``run`` (every deferred commit
        sent first), one query per host process, as ``repertoires.json`` keeps them. An agent
        that does not answer is left out, with a warning."""
        for agent_id in agent_ids:
            self.flush(agent_id)
        asked = [
            (lead, names, self._agents[lead].host_categories(names))
            for lead, names in self._by_host(agent_ids).items()
        ]
        saved: dict[str, list[dict[str, Any]]] = {}
        for lead, names, later in asked:
            try:
                got = later.wait()
                saved.update({name: categories_from_wire(kept) for name, kept in got.items()})
            except _SAVE_FAILURES as exc:
                logger.warning("no final repertoires of run %d from %s's host: %s", run, lead, exc)
                continue
            missing = sorted(set(names) - got.keys())
            if missing:
                logger.warning("no final repertoire of run %d from %s", run, missing)
        return saved

    def close(self) -> None:
        """Send the commits still deferred (best effort: an agent that does not answer
        settles its game when the run is resumed)."""
        for agent_id in self._agents:
            self.flush(agent_id)
