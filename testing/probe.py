"""The conformance checks' side of the wire: a query sent as raw bytes or as a body, and its
one answer as the participant gave it (a body, an error with its code, or nothing)."""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import zenoh

from imitation_games.protocol.codec import SCHEMA_VERSION, encode, unpack_envelope
from imitation_games.protocol.errors import BadRequest
from imitation_games.protocol.keys import Keys
from imitation_games.testing.report import Report
from imitation_games.transport.rpc import ZENOH_TIMEOUT

#: how long the checks' leases last (seconds), unless a rule needs them short
LEASE_SECONDS = 60.0
#: how long the check waits for one answer, unless told (seconds)
CHECK_TIMEOUT = 5.0
#: how long the check waits for the participant's token, unless told (seconds): one just
#: started has not declared it yet
CHECK_WAIT = 10.0


@dataclass(frozen=True)
class Answer:
    """A participant's answer: ``kind`` is "ok" (``body``), "error" (``code``, ``message``),
    "none" (no reply within the timeout, or nobody serves the key) or "garbled" (a reply that
    is not the contract's envelope: ``message`` says why)."""

    kind: str
    body: dict[str, Any] = field(default_factory=dict)
    code: str = ""
    message: str = ""

    @property
    def ok(self) -> bool:
        """A body came back."""
        return self.kind == "ok"

    def is_error(self, code: str) -> bool:
        """An error reply with ``code``."""
        return self.kind == "error" and self.code == code

    def describe(self) -> str:
        """A short account of the answer, for a report."""
        if self.kind == "ok":
            return f"ok {_short(self.body)}"
        if self.kind == "error":
            return f"error {self.code!r}: {self.message[:160]}"
        return f"{self.kind}: {self.message[:160]}" if self.message else self.kind


def _short(value: Any, depth: int = 0) -> str:
    if isinstance(value, np.ndarray):
        return f"array{list(value.shape)}"
    if isinstance(value, dict) and depth < 2:
        inner = ", ".join(f"{k}: {_short(v, depth + 1)}" for k, v in list(value.items())[:8])
        return "{" + inner + "}"
    if isinstance(value, list) and depth < 2:
        return "[" + ", ".join(_short(v, depth + 1) for v in value[:4]) + "]"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _envelope(data: bytes) -> dict[str, Any] | str:
    """The envelope map, or why it is not one (the codec's own words)."""
    try:
        return unpack_envelope(data)
    except BadRequest as exc:
        return str(exc)


class Wire:
    """Queries to one experiment's keys, each answered once."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, timeout: float) -> None:
        self.session = session
        self.keys = keys
        self.timeout = timeout

    def raw(self, key: str, payload: bytes | None) -> Answer:
        """Send ``payload`` as it is to ``key``; the answer."""
        replies = self.session.get(
            key,
            payload=payload,
            timeout=self.timeout,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for reply in replies:
            if reply.ok is not None:
                message = _envelope(reply.ok.payload.to_bytes())
                if isinstance(message, str):
                    return Answer("garbled", message=f"reply: {message}")
                if "error" in message:
                    return Answer("garbled", message="an error sent as a reply, not reply_err")
                body = message.get("body")
                if not isinstance(body, dict):
                    return Answer("garbled", message="reply has no body map")
                return Answer("ok", body=body)
            if reply.err is not None:
                data = reply.err.payload.to_bytes()
                if data == ZENOH_TIMEOUT:
                    return Answer("none", message=f"no answer within {self.timeout:g} s")
                message = _envelope(data)
                if isinstance(message, str):
                    return Answer("garbled", message=f"error reply: {message}")
                error = message.get("error")
                if not isinstance(error, dict) or not isinstance(error.get("code"), str):
                    return Answer("garbled", message="error reply without error.code")
                return Answer("error", code=error["code"], message=str(error.get("message", "")))
        return Answer("none", message="nobody answered")

    def call(self, key: str, body: dict[str, Any]) -> Answer:
        """Send ``body`` in the contract's envelope to ``key``; the answer."""
        return self.raw(key, encode(body))

    def alive(self, kind: str, name: str, *, wait: float = 0.0) -> bool:
        """Whether the liveliness token of ``name`` is there, waited for up to ``wait``
        seconds (a participant just started may not have declared it yet)."""
        key = self.keys.alive(kind, name)
        deadline = time.monotonic() + wait
        while True:
            replies = self.session.liveliness().get(key, timeout=self.timeout)
            if any(reply.ok is not None for reply in replies):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def is_observation(value: Any) -> bool:
    """Whether ``value`` is an observation as the contract has it: a finite f8[T, 3], T >= 1."""
    return (
        isinstance(value, np.ndarray)
        and value.ndim == 2
        and value.shape[0] >= 1
        and value.shape[1] == 3
        and bool(np.isfinite(value).all())
    )


def outcome_codes(results: object, *, ok: Callable[[dict[str, Any]], bool]) -> object:
    """Each outcome of a batched reply (a step's, the arms') as "ok" (when ``ok`` says so)
    or its error code, for a report; what came instead of a list, as it came."""
    if not isinstance(results, list):
        return results
    return [
        "ok"
        if isinstance(r, dict) and ok(r)
        else r["error"].get("code")
        if isinstance(r, dict) and isinstance(r.get("error"), dict)
        else repr(r)
        for r in results
    ]


def token() -> str:
    """A fresh lease token (random, long enough)."""
    return secrets.token_urlsafe(18)


def malformed_payloads() -> dict[str, bytes]:
    """Payloads every operation must refuse with ``bad-request``: by name."""
    return {
        "not-msgpack": b"\xc1\xff not msgpack",
        "not-a-map": msgpack.packb([1, 2, 3]),
        "wrong-version": msgpack.packb({"v": SCHEMA_VERSION + 98, "body": {}}),
        "no-body": msgpack.packb({"v": SCHEMA_VERSION}),
        "unknown-extension": msgpack.packb(
            {"v": SCHEMA_VERSION, "body": {"x": msgpack.ExtType(42, b"??")}}
        ),
    }


class ParticipantCheck:
    """What the checks of an agent and of a world share: asking the participant for an
    operation, recording rules in ``report``, and the rules every participant keeps against
    malformed queries."""

    wire: Wire
    report: Report
    #: how long the participant's liveliness token may take to be seen (seconds)
    wait: float

    def key(self, operation: str) -> str:
        """The key expression of the participant's ``operation``."""
        raise NotImplementedError

    def end_leases(self) -> None:
        """End every lease the check granted (after a group that stopped half-way)."""
        raise NotImplementedError

    def op(self, operation: str, body: dict[str, Any]) -> Answer:
        """Ask the participant for ``operation``."""
        return self.wire.call(self.key(operation), body)

    def rule(self, name: str, expected: str, passed: bool, answer: Answer | str) -> bool:
        """Record rule ``name`` with what was seen (an answer, or words); whether it passed."""
        seen = answer if isinstance(answer, str) else answer.describe()
        return self.report.add(name, expected, passed, seen)

    def rules(self, *groups: Callable[[], object]) -> Report:
        """Check each group of rules in order, and the report. An answer so malformed that a
        group cannot even take it apart fails that group's rule ``GROUP.answered`` (what was
        raised, in the report) and the check goes on with the next group."""
        for group in groups:
            try:
                group()
            except Exception as exc:  # a broken participant must not crash its check
                self.rule(
                    f"{group.__name__.strip('_')}.answered",
                    "its answers have the shapes the contract gives them",
                    False,
                    f"{type(exc).__name__}: {exc}",
                )
                self.end_leases()  # the group's lease must not stand in the next one's way
        return self.report

    def holds_token(self, role: str, participant: str) -> bool:
        """The rule that ``participant`` (an agent's or a world's name, by ``role``) holds its
        liveliness token within the wait; whether it does."""
        alive = self.wire.alive(role, participant, wait=self.wait)
        return self.rule(
            "alive",
            f"holds (within the wait) the token PREFIX/alive/{role}/ID",
            alive,
            f"token: {alive}",
        )

    def refuses_malformed(self, operation: str) -> None:
        """Every malformed payload sent to ``operation``, and an operation the participant
        does not serve, are refused with bad-request."""
        for name, payload in malformed_payloads().items():
            answer = self.wire.raw(self.key(operation), payload)
            self.rule(
                f"malformed.{name}",
                "a malformed payload is refused with bad-request",
                answer.is_error("bad-request"),
                answer,
            )
        answer = self.op("no-such-operation", {})
        self.rule(
            "malformed.unknown-operation",
            "an operation it does not serve is refused with bad-request (not left unanswered)",
            answer.is_error("bad-request"),
            answer,
        )
