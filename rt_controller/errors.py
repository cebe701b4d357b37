"""Root exception of the controller package and its few subclasses."""

from __future__ import annotations

__all__ = ["ConfigError", "ControllerError", "ModelError"]


class ControllerError(Exception):
    """Root of every error ``rt_controller`` raises on purpose."""


class ConfigError(ControllerError, ValueError):
    """A controller configuration value is invalid; the message names the field and the rule."""


class ModelError(ControllerError):
    """The G1 kinematic model could not be built (missing asset, missing joint or frame)."""
