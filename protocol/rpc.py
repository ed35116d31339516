"""Request and reply over Zenoh queries: a participant's service and the caller's side.

A service answers the queries on ``{base}/{operation}`` one at a time on its own thread:
Zenoh's callback threads only enqueue (a slow callback would stall the session), and one
participant's operations never interleave.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from protocol.codec import decode, decode_reply, encode, encode_error
from protocol.errors import BadRequest, GameError, PeerGone

logger = logging.getLogger(__name__)

Handler = Callable[[dict[str, Any]], dict[str, Any]]

_STOP = object()


class Service:
    """Serves ``handlers`` (operation name -> handler of a request body) under ``base``."""

    def __init__(
        self, session: zenoh.Session, base: str, handlers: dict[str, Handler], *, name: str
    ) -> None:
        self.base = base
        self.name = name
        self._handlers = handlers
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._serve, name=f"service-{name}", daemon=True)
        self._worker.start()
        self._queryable = session.declare_queryable(f"{base}/*", self._queue.put)

    def _serve(self) -> None:
        while True:
            query = self._queue.get()
            if query is _STOP:
                return
            with query:
                self._answer(query)

    def _answer(self, query: zenoh.Query) -> None:
        operation = str(query.key_expr).rsplit("/", 1)[-1]
        try:
            handler = self._handlers.get(operation)
            if handler is None:
                raise BadRequest(
                    f"{self.name} has no operation {operation!r}; it serves "
                    f"{', '.join(sorted(self._handlers))}"
                )
            payload = query.payload
            body = decode(payload.to_bytes()) if payload is not None else {}
            reply = handler(body)
        except GameError as exc:
            logger.debug("%s %s refused: %s", self.name, operation, exc)
            query.reply_err(encode_error(exc))
            return
        except Exception as exc:  # a bug must not kill the service: report it to the caller
            logger.exception("%s %s failed", self.name, operation)
            query.reply_err(encode_error(GameError(f"internal error in {self.name}: {exc!r}")))
            return
        query.reply(query.key_expr, encode(reply))

    def close(self) -> None:
        """Stop answering; queries already queued are dropped unanswered."""
        self._queryable.undeclare()
        self._queue.put(_STOP)
        self._worker.join(timeout=5)


class Pending:
    """A query sent and not yet answered; :meth:`result` waits for its reply."""

    def __init__(
        self, session: zenoh.Session, key: str, body: dict[str, Any], *, timeout: float
    ) -> None:
        self.key = key
        self.timeout = timeout
        self._replies = session.get(key, payload=encode(body), timeout=timeout)

    def result(self) -> dict[str, Any]:
        """The reply's body; the remote GameError, or PeerGone when nobody answered in time."""
        for reply in self._replies:
            if reply.ok is not None:
                return decode_reply(reply.ok.payload.to_bytes())
            if reply.err is not None:
                decode_reply(reply.err.payload.to_bytes())  # raises the reported error
            raise GameError(f"{self.key} answered with an error that has no code")
        raise PeerGone(
            f"no answer from {self.key}: nobody serves it, or no answer came "
            f"within {self.timeout:g} s"
        )


class Later:
    """A started call; ``wait()`` returns its result or raises its error."""

    def __init__(self, wait: Callable[[], Any]) -> None:
        self.wait = wait


def submit(session: zenoh.Session, key: str, body: dict[str, Any], *, timeout: float) -> Pending:
    """Send ``body`` to the queryable ``key`` without waiting: several can be under way at once."""
    return Pending(session, key, body, timeout=timeout)


def call(
    session: zenoh.Session, key: str, body: dict[str, Any], *, timeout: float
) -> dict[str, Any]:
    """Send ``body`` to the queryable ``key`` and return the reply's body.

    Raises the remote participant's GameError, or PeerGone when nobody answered in time.
    """
    return submit(session, key, body, timeout=timeout).result()
