"""The signed frame that carries one LCM message across the LAN (pure: no clock, no I/O).

Layout (big-endian), MAC last::

    magic "HVR1" | version u8 | direction u8 | key_id 8 B | sender u64 | counter u64 | time_us i64 |
    channel_len u16 | payload_len u32 | channel (ASCII) | payload (the LCM message bytes) | HMAC-SHA256 32 B

The MAC covers every byte before it, so the channel, the direction, the counter and the time are
authenticated with the payload. ``sender`` is a random id per relay process start (a *session*);
``counter`` starts at 0 per session and increases by one per frame (a duplicated frame on the LAN
keeps its counter). ``time_us`` is the sender's wall clock (both ends need synchronised clocks,
e.g. chrony, to within the receiver's ``max_skew``).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
from dataclasses import dataclass

from relay.errors import RelayError
from relay.keys import KEY_ID_BYTES, RelayKey

__all__ = [
    "MAC_BYTES",
    "MAGIC",
    "MAX_CHANNEL",
    "MAX_PAYLOAD",
    "Direction",
    "Drop",
    "Frame",
    "parse_and_verify",
    "sign_frame",
]

MAGIC = b"HVR1"
VERSION = 1
MAC_BYTES = 32
MAX_CHANNEL = 64
MAX_PAYLOAD = 16 * 1024 * 1024  # [B] a 640x480 RGB camera frame is 0.9 MB
_HEAD = struct.Struct(">4sBB8sQQqHI")


class Direction(enum.IntEnum):
    """Which way a frame travels."""

    TO_ROBOT = 0  # ground station -> robot: gain sets, task commands
    TO_GROUND = 1  # robot -> ground station: camera frames, controller status


class Drop(enum.StrEnum):
    """Why a message from the LAN was not forwarded (the counter names)."""

    UNSIGNED = "unsigned"  # not a relay frame at all (a plain LCM message on the LAN, or no magic)
    MALFORMED = "malformed"  # relay magic but a bad layout / lengths / version
    UNKNOWN_KEY = "unknown_key"  # signed with another key id
    TAMPERED = "tampered"  # the MAC does not match
    REPLAYED = "replayed"  # counter already seen or older than the window (a duplicate, a replay)
    STALE = "stale"  # time_us outside the receiver's clock window
    WRONG_DIRECTION = "wrong_direction"  # a frame for the other end (e.g. reflected back)
    UNKNOWN_CHANNEL = "unknown_channel"  # signed, but its channel is not on this direction's allow-list


@dataclass(frozen=True)
class Frame:
    """A verified frame's fields."""

    direction: Direction
    key_id: bytes
    sender: int
    counter: int
    time_us: int
    channel: str
    payload: bytes


def sign_frame(key: RelayKey, *, direction: Direction, sender: int, counter: int, time_us: int, channel: str,
               payload: bytes) -> bytes:
    """Build and sign one frame.

    Raises:
        RelayError: channel not ASCII / too long, payload too large, counters out of range.
    """
    ch = channel.encode("ascii", errors="strict") if channel.isascii() else b""
    if not ch or len(ch) > MAX_CHANNEL:
        raise RelayError(f"channel {channel[:80]!r}: need 1..{MAX_CHANNEL} ASCII characters")
    if len(payload) > MAX_PAYLOAD:
        raise RelayError(f"{channel}: payload of {len(payload)} B exceeds {MAX_PAYLOAD} B")
    if not (0 <= sender < 2**64 and 0 <= counter < 2**64 and -(2**63) <= time_us < 2**63):
        raise RelayError("sender/counter/time out of range")
    body = _HEAD.pack(MAGIC, VERSION, int(direction), key.key_id, sender, counter, time_us, len(ch), len(payload)) + ch + payload
    return body + hmac.new(key.key, body, hashlib.sha256).digest()


def parse_and_verify(data: bytes, keys: dict[bytes, RelayKey]) -> Frame | Drop:  # noqa: PLR0911  a parser: one early return per drop reason
    """Check layout, key id and MAC of ``data``; return the frame or why it is dropped.

    Freshness (counter and time) is the replay window's job (:mod:`relay.window`), done only
    after the MAC holds, so unauthenticated bytes never change the window's state.
    """
    if len(data) < 4 or data[:4] != MAGIC:
        return Drop.UNSIGNED
    if len(data) < _HEAD.size + MAC_BYTES:
        return Drop.MALFORMED
    magic, version, direction, key_id, sender, counter, time_us, ch_len, pl_len = _HEAD.unpack_from(data)
    del magic
    if version != VERSION or direction not in (0, 1) or not 0 < ch_len <= MAX_CHANNEL or pl_len > MAX_PAYLOAD \
            or len(data) != _HEAD.size + ch_len + pl_len + MAC_BYTES:
        return Drop.MALFORMED
    key = keys.get(bytes(key_id))
    if key is None or len(key_id) != KEY_ID_BYTES:
        return Drop.UNKNOWN_KEY
    body, mac = data[:-MAC_BYTES], data[-MAC_BYTES:]
    if not hmac.compare_digest(hmac.new(key.key, body, hashlib.sha256).digest(), mac):
        return Drop.TAMPERED
    ch_raw = body[_HEAD.size:_HEAD.size + ch_len]
    if not ch_raw.isascii():
        return Drop.MALFORMED
    return Frame(direction=Direction(direction), key_id=bytes(key_id), sender=sender, counter=counter, time_us=time_us,
                 channel=ch_raw.decode("ascii"), payload=bytes(body[_HEAD.size + ch_len:]))
