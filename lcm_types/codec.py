"""Encode and decode messages with the channel's contract enforced.

LCM's generated ``decode`` raises a bare ``ValueError("Decode error")`` when the 8-byte type
fingerprint does not match. :func:`decode` checks the fingerprint first and says which type the
bytes really are, so a node can log the mistake and keep running.
"""

from __future__ import annotations

import struct
from typing import TypeVar, overload

from lcm_types import channels
from lcm_types import hvlm as _generated
from lcm_types.channels import Channel
from lcm_types.errors import ContractError
from lcm_types.hvlm import robot_state_t

_M = TypeVar("_M")

__all__ = ["decode", "encode", "fingerprint", "type_for_fingerprint"]

_ALL_TYPES: tuple[type, ...] = tuple(
    getattr(_generated, name) for name in dir(_generated) if name.endswith("_t") and isinstance(getattr(_generated, name), type)
)


def fingerprint(msg_type: type) -> bytes:
    """The 8-byte packed fingerprint that starts every encoded message of ``msg_type``."""
    return msg_type._get_packed_fingerprint()  # type: ignore[attr-defined,no-any-return]


_BY_FINGERPRINT: dict[bytes, type] = {fingerprint(t): t for t in _ALL_TYPES}

# [bytes] The shortest valid encoding of each type: a default instance's (empty strings, zero-length
# variable arrays, every fixed field). A shorter payload is refused before any decoding, so garbage
# that carries a type's fingerprint costs a length check, not a failed decode (a flood's case).
_MIN_SIZE: dict[type, int] = {t: len(t().encode()) for t in _ALL_TYPES}


def type_for_fingerprint(data: bytes) -> type | None:
    """The contract type whose fingerprint starts ``data``, or ``None`` if it is none of ours."""
    return _BY_FINGERPRINT.get(bytes(data[:8]))


# robot_state_t is decoded every controller tick: one precompiled unpack of its fixed part instead of the
# generated decoder's BytesIO reads (the same values, field by field; tests/test_lcm_contract.py compares
# both). A string that runs past the end is refused (the generated decoder would keep what is there:
# a truncated message). Called after decode()'s length check: the fixed part is always there.
_STATE_FIXED = struct.Struct(">8xqqq14d14d14d2d2d2dbbI")


def _decode_robot_state(data: bytes) -> robot_state_t:
    size = _STATE_FIXED.size
    v = _STATE_FIXED.unpack_from(data)
    end = size + v[53]
    if len(data) < end:
        raise ValueError(f"fault_reason ({v[53]} bytes) runs past the end")  # decode() names channel and type
    msg = robot_state_t.__new__(robot_state_t)
    msg.utime, msg.seq, msg.command_seq = v[0], v[1], v[2]
    # tuples, as the generated decoder's struct.unpack gives them (its type hints say list)
    msg.q, msg.dq, msg.tau_est = v[3:17], v[17:31], v[31:45]  # type: ignore[assignment]
    msg.gripper_q, msg.gripper_dq, msg.gripper_effort = v[45:47], v[47:49], v[49:51]  # type: ignore[assignment]
    msg.source, msg.fault = v[51], bool(v[52])
    msg.fault_reason = bytes(data[size:end - 1]).decode("utf-8", "replace") if end > size else ""
    return msg


def _expected(channel: str) -> type:
    try:
        return channels.CHANNEL_TYPES[channel]
    except KeyError:
        raise ContractError(f"unknown channel {channel!r}; known: {sorted(channels.CHANNEL_TYPES)}") from None


@overload
def decode(channel: Channel[_M], data: bytes) -> _M: ...
@overload
def decode(channel: str, data: bytes) -> object: ...
def decode(channel: str, data: bytes) -> object:
    """Decode ``data`` received on ``channel`` into that channel's message type.

    Given a :class:`~lcm_types.channels.Channel` the result is typed as its message type; given a
    plain name (a recorder's or a relay's channel string) it is an ``object`` to narrow.

    Raises:
        ContractError: the channel is unknown, the bytes are another type (fingerprint mismatch),
            or they are truncated/corrupt. The message names what was expected and what arrived.
    """
    expected = _expected(channel)
    if len(data) < 8:
        raise ContractError(f"{channel}: {len(data)}-byte message is too short for an LCM message of {expected.__name__}")
    if bytes(data[:8]) != fingerprint(expected):
        actual = type_for_fingerprint(data)
        what = f"a {actual.__name__}" if actual is not None else f"an unknown type (fingerprint {bytes(data[:8]).hex()})"
        raise ContractError(f"{channel}: fingerprint mismatch: expected {expected.__name__}, got {what}")
    if len(data) < _MIN_SIZE[expected]:
        raise ContractError(f"{channel}: corrupt {expected.__name__}: {len(data)} bytes, shorter than its "
                            f"shortest encoding ({_MIN_SIZE[expected]} bytes)")
    try:
        if expected is robot_state_t:
            return _decode_robot_state(data)
        return expected.decode(data)  # type: ignore[attr-defined,no-any-return]
    except Exception as exc:  # the generated decoder raises struct.error/ValueError/UnicodeDecodeError
        raise ContractError(f"{channel}: corrupt {expected.__name__} ({len(data)} bytes): {exc!r}") from exc


def encode(channel: str, msg: object) -> bytes:
    """Encode ``msg`` after checking it is the type ``channel`` carries.

    Raises:
        ContractError: wrong type for the channel, or a field that does not fit its LCM type
            (wrong array length, value out of range).
    """
    expected = _expected(channel)
    if not isinstance(msg, expected):
        raise ContractError(f"{channel} carries {expected.__name__}, not {type(msg).__name__}")
    try:
        return bytes(msg.encode())  # type: ignore[attr-defined]  # a generated LCM class: encode() -> bytes
    except Exception as exc:
        raise ContractError(f"{channel}: cannot encode {expected.__name__}: {exc!r}") from exc
