"""Services answered inside the process (transport.nearby): the same bodies, errors and
one-at-a-time order as over Zenoh, on real sessions through a router opened here."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from imitation_games.protocol.errors import BadRequest, Busy, PeerGone
from imitation_games.testing.router import client, opened, wait_served
from imitation_games.transport.nearby import Nearby, NearbyPending
from imitation_games.transport.rpc import Pending, Service, submit

pytestmark = pytest.mark.timeout(60)
KEY = "nearby-test/svc"


@pytest.fixture
def sessions(imitation_router: str) -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    endpoint = imitation_router
    with (
        opened(client(endpoint, "nearby-test")) as here,
        opened(client(endpoint, "nearby-test")) as there,
    ):
        yield here, there


def _handlers(seen: list[dict[str, Any]]) -> dict[str, Any]:
    def echo(body: dict[str, Any]) -> dict[str, Any]:
        seen.append(body)
        return {"twice": np.asarray(body["x"]) * 2, "n": body["n"]}

    def refuse(body: dict[str, Any]) -> dict[str, Any]:
        raise Busy(f"busy with {body['n']}")

    return {"echo": echo, "refuse": refuse}


def test_a_nearby_call_gets_what_a_call_over_zenoh_gets(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    here, there = sessions
    nearby, seen = Nearby(), []
    service = Service(here, KEY, _handlers(seen), name="svc", nearby=nearby)
    try:
        wait_served(there, f"{KEY}/nope", timeout=20)  # an unknown operation: no handler runs
        body = {"x": np.arange(3.0), "n": 7}
        direct = submit(here, f"{KEY}/echo", body, timeout=5, nearby=nearby)
        remote = submit(there, f"{KEY}/echo", body, timeout=5)
        assert isinstance(direct, NearbyPending) and isinstance(remote, Pending)
        a, b = direct.result(), remote.result()
        assert a["n"] == b["n"] == 7
        np.testing.assert_array_equal(a["twice"], b["twice"])
        # the handler saw the body decoded from the wire both times, arrays included
        assert isinstance(seen[0]["x"], np.ndarray) and len(seen) == 2
        assert nearby.calls == 1
        for pending in (
            submit(here, f"{KEY}/refuse", {"n": 1}, timeout=5, nearby=nearby),
            submit(there, f"{KEY}/refuse", {"n": 1}, timeout=5),
        ):
            with pytest.raises(Busy, match="busy with 1"):
                pending.result()
        with pytest.raises(BadRequest, match="has no operation 'nope'"):
            submit(here, f"{KEY}/nope", {}, timeout=5, nearby=nearby).result()
    finally:
        service.close()
    # closed: no longer found nearby, so the call goes over Zenoh, where nobody serves it
    assert nearby.find(f"{KEY}/echo") is None
    with pytest.raises(PeerGone):
        submit(here, f"{KEY}/echo", {"x": [1.0], "n": 1}, timeout=1, nearby=nearby).result()


def test_calls_from_this_process_and_over_zenoh_are_answered_one_at_a_time(
    sessions: tuple[zenoh.Session, zenoh.Session],
) -> None:
    here, there = sessions
    nearby = Nearby()
    inside, most = [0], [0]
    lock = threading.Lock()

    def slow(_body: dict[str, Any]) -> dict[str, Any]:
        with lock:
            inside[0] += 1
            most[0] = max(most[0], inside[0])
        time.sleep(0.01)
        with lock:
            inside[0] -= 1
        return {}

    service = Service(here, KEY, {"slow": slow}, name="svc", nearby=nearby)
    try:
        wait_served(there, f"{KEY}/nope", timeout=20)

        def direct() -> None:
            for _ in range(20):
                submit(here, f"{KEY}/slow", {}, timeout=5, nearby=nearby).result()

        thread = threading.Thread(target=direct)
        thread.start()
        for _ in range(20):
            submit(there, f"{KEY}/slow", {}, timeout=5).result()
        thread.join()
    finally:
        service.close()
    assert nearby.calls == 20  # the thread's calls were the direct ones
    assert most[0] == 1
