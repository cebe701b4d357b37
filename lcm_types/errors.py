"""Root exception of the message-contract package."""

from __future__ import annotations

__all__ = ["ContractError", "LcmBusError"]


class ContractError(ValueError):
    """A message does not match the contract (wrong type on a channel, unknown channel, bad bytes)."""


class LcmBusError(RuntimeError):
    """The LCM bus could not be opened; the message says how to fix it."""
