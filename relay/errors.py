"""The relay's root exception."""

from __future__ import annotations

__all__ = ["RelayError"]


class RelayError(Exception):
    """Bad key file, bad configuration or a frame that cannot be built."""
