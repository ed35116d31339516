"""Request and reply over Zenoh queries: a participant's service and the caller's side.

A service answers the queries on ``{base}/{operation}`` one at a time on its own thread:
Zenoh queues them in a channel of its own (a Python callback on Zenoh's threads would cost a
thread hand-off per query, and a slow one would stall the session), and one participant's
operations never interleave.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from imitation_games.protocol.codec import decode, decode_reply, encode, encode_error
from imitation_games.protocol.errors import BadRequest, GameError, PeerGone
from imitation_games.transport.nearby import Nearby, NearbyPending

logger = logging.getLogger(__name__)

Handler = Callable[[dict[str, Any]], dict[str, Any]]
T = TypeVar("T")

#: the payload of the error reply Zenoh itself makes when nobody answered within the timeout
#: (not one of ours: no msgpack envelope)
ZENOH_TIMEOUT = b"Timeout"

#: queries a service holds before Zenoh waits for it to catch up; far more than a game has
#: outstanding, so only a flood ever meets it
QUEUE_CAPACITY = 1 << 14
#: replies are taken as they come: a query has one answerer, so there is nothing to consolidate
#: (Zenoh's default would hold the reply until the answerer's final message)
_NO_CONSOLIDATION = zenoh.ConsolidationMode.NONE


class Dispatcher:
    """One thread answering the queries of several services (the agents of one host process):
    their queryables hand each query over to it, so that a host of many agents runs one
    service thread, not one per agent (an idle thread waiting on its own channel costs CPU
    all the time)."""

    def __init__(self, *, name: str) -> None:
        #: held while one of its services answers: one operation at a time among them all,
        #: whether the query came over Zenoh or from this process (:mod:`transport.nearby`)
        self.lock = threading.Lock()
        self._queries: queue.SimpleQueue[tuple[Service, zenoh.Query] | None] = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._serve, name=f"dispatch-{name}", daemon=True)
        self._worker.start()

    def hand(self, service: Service, query: zenoh.Query) -> None:
        """From Zenoh's thread: queue ``query`` for ``service`` (nothing more: a slow callback
        would stall the session)."""
        self._queries.put((service, query))

    def _serve(self) -> None:
        while True:
            item = self._queries.get()
            if item is None:
                return
            service, query = item
            with query:
                service.answer(query)

    def close(self) -> None:
        """Answer what is queued, then stop."""
        self._queries.put(None)
        self._worker.join(timeout=5)


class Service:
    """Serves ``handlers`` (operation name -> handler of a request body) under ``base``, on a
    thread of its own or, with ``dispatcher``, on the dispatcher's; with ``nearby``, callers
    of this process given it reach the service directly too (:mod:`transport.nearby`)."""

    def __init__(
        self,
        session: zenoh.Session,
        base: str,
        handlers: dict[str, Handler],
        *,
        name: str,
        dispatcher: Dispatcher | None = None,
        nearby: Nearby | None = None,
    ) -> None:
        self.base = base
        self.name = name
        self._handlers = handlers
        self._worker: threading.Thread | None = None
        self._lock = dispatcher.lock if dispatcher is not None else threading.Lock()
        self._nearby = nearby
        if nearby is not None:
            nearby.add(self)
        # Complete: this service answers every key under its base (an unknown operation with
        # an error). A queryable that is not complete makes a peer send every query to its
        # router as well, in case somebody else answers part of it: a message and a reply more.
        if dispatcher is not None:
            self._queryable: zenoh.Queryable[Any] = session.declare_queryable(
                f"{base}/*", lambda query: dispatcher.hand(self, query), complete=True
            )
            return
        channel = session.declare_queryable(
            f"{base}/*", zenoh.handlers.FifoChannel(QUEUE_CAPACITY), complete=True
        )
        self._queryable = channel
        # The channel's receiving end, apart from the queryable: undeclaring the queryable
        # closes it, which is how the worker learns to stop.
        self._queries = channel.handler
        self._worker = threading.Thread(target=self._serve, name=f"service-{name}", daemon=True)
        self._worker.start()

    def _serve(self) -> None:
        while True:
            try:
                query = self._queries.recv()
            except zenoh.ZError:  # closed: the service or its session is closing
                return
            with query:
                self.answer(query)

    def answer(self, query: zenoh.Query) -> None:
        """Answer one query (on the service's thread, or its dispatcher's)."""
        payload = query.payload
        operation = str(query.key_expr).rsplit("/", 1)[-1]
        ok, reply = self.respond(operation, payload.to_bytes() if payload is not None else None)
        if ok:
            query.reply(query.key_expr, reply)
        else:
            query.reply_err(reply)

    def respond(self, operation: str, payload: bytes | None) -> tuple[bool, bytes]:
        """The reply to one request for ``operation``: (True, the reply's payload), or (False,
        the error reply's), one operation at a time."""
        with self._lock:
            try:
                handler = self._handlers.get(operation)
                if handler is None:
                    raise BadRequest(
                        f"{self.name} has no operation {operation!r}; it serves "
                        f"{', '.join(sorted(self._handlers))}"
                    )
                reply = handler(decode(payload) if payload is not None else {})
            except GameError as exc:
                logger.debug("%s %s refused: %s", self.name, operation, exc)
                return False, encode_error(exc)
            except Exception as exc:  # a bug must not kill the service: report it to the caller
                logger.exception("%s %s failed", self.name, operation)
                return False, encode_error(GameError(f"internal error in {self.name}: {exc!r}"))
            return True, encode(reply)

    def close(self) -> None:
        """Stop taking queries; those already queued are still answered."""
        if self._nearby is not None:
            self._nearby.remove(self)
        self._queryable.undeclare()
        if self._worker is not None:
            self._worker.join(timeout=5)


class Pending:
    """A query sent and not yet answered; :meth:`result` waits for its reply."""

    def __init__(
        self, session: zenoh.Session, key: str, body: dict[str, Any], *, timeout: float
    ) -> None:
        self.key = key
        self.timeout = timeout
        self._replies = session.get(
            key, payload=encode(body), timeout=timeout, consolidation=_NO_CONSOLIDATION
        )

    def result(self) -> dict[str, Any]:
        """The reply's body; the remote GameError, or PeerGone when nobody answered in time."""
        for reply in self._replies:
            if reply.ok is not None:
                return decode_reply(reply.ok.payload.to_bytes())
            if reply.err is not None:
                error = reply.err.payload.to_bytes()
                if error == ZENOH_TIMEOUT:
                    raise PeerGone(f"no answer from {self.key} within {self.timeout:g} s")
                decode_reply(error)  # raises the reported error
            raise GameError(f"{self.key} answered with an error that has no code")
        raise PeerGone(
            f"no answer from {self.key}: nobody serves it, or no answer came "
            f"within {self.timeout:g} s"
        )


class RemoteStep(Generic[T]):
    """A started call (implements :class:`protocol.ports.Later`): ``wait()`` returns its
    result or raises its error."""

    def __init__(self, wait: Callable[[], T]) -> None:
        self._wait = wait

    def wait(self) -> T:
        """The call's result, waited for if it has not come yet."""
        return self._wait()


#: a query under way: over Zenoh, or to a service of this process
Sent = Pending | NearbyPending


def submit(
    session: zenoh.Session,
    key: str,
    body: dict[str, Any],
    *,
    timeout: float,
    nearby: Nearby | None = None,
) -> Sent:
    """Send ``body`` to the queryable ``key`` without waiting: several can be under way at once.
    With ``nearby``, a key that a service of this process serves is answered by it directly
    (in this thread, so without a timeout)."""
    service = nearby.find(key) if nearby is not None else None
    if nearby is not None and service is not None:
        return NearbyPending(nearby, service, key, body)
    return Pending(session, key, body, timeout=timeout)


def call(
    session: zenoh.Session, key: str, body: dict[str, Any], *, timeout: float
) -> dict[str, Any]:
    """Send ``body`` to the queryable ``key`` and return the reply's body.

    Raises the remote participant's GameError, or PeerGone when nobody answered in time.
    """
    return submit(session, key, body, timeout=timeout).result()
