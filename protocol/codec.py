"""The msgpack codec of every payload: a schema version, numpy arrays with dtype and shape,
and error replies that say what was wrong.

A payload is ``{"v": SCHEMA_VERSION, "body": {...}}``; an error reply is
``{"v": SCHEMA_VERSION, "error": {"code": ..., "message": ...}}``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from typing import Any

import msgpack
import numpy as np

from imitation_games.protocol.errors import BadRequest, GameError, error_from_code

SCHEMA_VERSION = 1
_ARRAY = 1
_DTYPES = {"<f8": np.float64, "<i8": np.int64}
#: the largest array a payload may carry (elements); an observation is a few hundred
_MAX_ELEMENTS = 1 << 22


def _default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        dtype = array.dtype.newbyteorder("<").str
        if dtype not in _DTYPES:
            array = array.astype(np.float64)
            dtype = "<f8"
        header = msgpack.packb(
            [dtype, list(array.shape), array.astype(dtype, copy=False).tobytes()]
        )
        return msgpack.ExtType(_ARRAY, header)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot encode {type(value).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _ARRAY:
        raise BadRequest(f"unknown msgpack extension type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise BadRequest(f"malformed array: {exc}") from None
    if dtype not in _DTYPES:
        raise BadRequest(f"array dtype {dtype!r} is not one of {sorted(_DTYPES)}")
    if not (isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise BadRequest(f"array shape {shape!r} is not a list of sizes")
    count = math.prod(shape)
    if count > _MAX_ELEMENTS:
        raise BadRequest(f"array of {count} elements is too large")
    if not isinstance(raw, bytes) or len(raw) != count * np.dtype(_DTYPES[dtype]).itemsize:
        raise BadRequest(f"array data does not match dtype {dtype} and shape {shape}")
    return np.frombuffer(raw, dtype=_DTYPES[dtype]).reshape(shape)


# A packer per thread: packb builds a new Packer on every call, which costs several times the
# packing of a whole observation; a Packer is not safe to share between threads.
_packers = threading.local()


def _packer() -> msgpack.Packer:
    packer = getattr(_packers, "packer", None)
    if packer is None:
        packer = _packers.packer = msgpack.Packer(default=_default, use_bin_type=True)
    return packer


def _pack(value: Any) -> bytes:
    packer = _packer()
    try:
        return packer.pack(value)
    except BaseException:
        packer.reset()  # a failed pack leaves partial output in the packer's buffer
        raise


def encode(body: Mapping[str, Any]) -> bytes:
    """A request or reply payload."""
    return _pack({"v": SCHEMA_VERSION, "body": body})


class Packed:
    """A value packed once by :func:`pack_value`, spliced as it is into what
    :func:`encode_with_packed` writes (a memory file's categories, which do not change between
    saves)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data


def pack_value(value: Any) -> Packed:
    """``value`` packed as :func:`encode` packs it inside a payload."""
    return Packed(_pack(value))


def _splice(value: Any, out: bytearray) -> None:
    if isinstance(value, Packed):
        out += value.data
    elif isinstance(value, Mapping):
        out += _packer().pack_map_header(len(value))
        for key, item in value.items():
            out += _pack(key)
            _splice(item, out)
    elif isinstance(value, list):
        out += _packer().pack_array_header(len(value))
        for item in value:
            _splice(item, out)
    else:
        out += _pack(value)


def encode_with_packed(body: Mapping[str, Any]) -> bytes:
    """The payload :func:`encode` gives for ``body``, byte for byte, where parts of ``body``
    (in its maps and lists) are :class:`Packed` already."""
    out = bytearray()
    _splice({"v": SCHEMA_VERSION, "body": body}, out)
    return bytes(out)


def encode_error(error: GameError) -> bytes:
    """An error reply naming the kind of error and what was wrong."""
    return msgpack.packb(
        {"v": SCHEMA_VERSION, "error": {"code": error.code, "message": str(error)}},
        use_bin_type=True,
    )


def unpack_envelope(data: bytes) -> dict[str, Any]:
    """The envelope map of a payload, its schema version checked; BadRequest saying what is
    wrong with it (:func:`decode` and :func:`decode_reply` read their body from it)."""
    try:
        message = msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except BadRequest:
        raise
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise BadRequest(f"payload is not msgpack: {type(exc).__name__}: {exc}") from None
    if not isinstance(message, dict):
        raise BadRequest("payload is not a msgpack map")
    version = message.get("v")
    if version != SCHEMA_VERSION:
        raise BadRequest(f"schema version {version!r} is not {SCHEMA_VERSION}")
    return message


def decode(data: bytes) -> dict[str, Any]:
    """The body of a request payload; BadRequest saying what is wrong with it."""
    message = unpack_envelope(data)
    body = message.get("body")
    if not isinstance(body, dict):
        raise BadRequest("payload has no body map")
    return body


def decode_reply(data: bytes) -> dict[str, Any]:
    """The body of a reply; the remote participant's error raised as a GameError."""
    message = unpack_envelope(data)
    error = message.get("error")
    if isinstance(error, dict):
        raise error_from_code(str(error.get("code")), str(error.get("message")))
    body = message.get("body")
    if not isinstance(body, dict):
        raise BadRequest("reply has no body map")
    return body
