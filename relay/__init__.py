"""The LAN relay: the only path between the robot's host-only bus and the LAN.

A relay pair (one end on the robot computer, one on the ground station) forwards an allow-list of
channels per direction and signs (HMAC-SHA256, a per-deployment key) and verifies every message
with a replay window on counter + time. Unsigned, tampered, replayed, stale, unknown-key and
unknown-channel messages are dropped and counted. For tests the sending side can inject LAN faults
(loss, delay + jitter, duplication, reordering) from a seeded RNG.

Pure parts: :mod:`relay.framing` (frame layout, sign, verify), :mod:`relay.window` (replay window),
:mod:`relay.keys` (key files), :mod:`relay.policy` (allow-lists), :mod:`relay.faults` (the fault
model). I/O: :mod:`relay.node` (``python -m relay``).
"""

from relay.errors import RelayError

__all__ = ["RelayError"]
