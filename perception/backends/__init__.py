"""Perception backends and the factory that builds one from a ``--backend`` spec.

Specs: ``oracle`` (alias ``scene-oracle``), ``molmo`` (weights from ``$HVLM_MOLMO_PATH``),
``molmo:FOLDER_OR_REPO``, ``local:FOLDER``. Heavy imports (torch, transformers) happen only when a
VLM backend is built.
"""

from __future__ import annotations

from perception.backends.base import NO_PROBABILITY, Backend, BackendAnswer, Observation
from perception.backends.oracle import ORACLE_NAME, SceneOracleBackend
from perception.errors import BackendUnavailableError

__all__ = ["NO_PROBABILITY", "ORACLE_NAME", "Backend", "BackendAnswer", "Observation", "SceneOracleBackend", "make_backend"]


def make_backend(spec: str, *, allow_hub: bool = False, device: str = "auto", max_new_tokens: int | None = None) -> Backend:
    """Build the backend named by ``spec`` (see the module docstring).

    Args:
        spec: ``oracle`` | ``scene-oracle`` | ``molmo`` | ``molmo:SOURCE`` | ``local:FOLDER``.
        allow_hub: Molmo only: a hub repo id may be used.
        device: ``auto`` | ``cpu`` | ``cuda[:N]`` (Molmo: ``auto`` means ``cuda:0``).
        max_new_tokens: generation length for VLM backends (default per backend).

    Raises:
        BackendUnavailableError: unknown spec, or the backend cannot start here (the message says why).
    """
    kind, _, arg = spec.partition(":")
    if kind in ("oracle", ORACLE_NAME) and not arg:
        return SceneOracleBackend()
    if kind == "molmo":
        from perception.backends.molmo import MolmoBackend

        return MolmoBackend(arg or None, allow_hub=allow_hub, device="cuda:0" if device == "auto" else device,
                            max_new_tokens=max_new_tokens or 8)
    if kind == "local" and arg:
        from perception.backends.local_vlm import LocalVlmBackend

        return LocalVlmBackend(arg, device=device, max_new_tokens=max_new_tokens or 4)
    raise BackendUnavailableError(f"unknown backend {spec!r}: use oracle, molmo, molmo:FOLDER_OR_REPO or local:FOLDER")
