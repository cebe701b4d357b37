"""Perception backends and the factory that builds one from a ``--backend`` spec.

Specs: ``simcnn`` (the committed CNN trained on sim renders, CPU; the default where no VLM is
configured), ``simcnn:WEIGHTS`` (another weights file or folder), ``oracle`` (alias
``scene-oracle``), ``molmo`` (weights from ``$HVLM_MOLMO_PATH``), ``molmo:FOLDER_OR_REPO``,
``local:FOLDER``. Heavy imports (torch, transformers) happen only when such a backend is built.
"""

from __future__ import annotations

from perception.backends.base import NO_PROBABILITY, Backend, BackendAnswer, Observation
from perception.backends.oracle import ORACLE_NAME, SceneOracleBackend
from perception.errors import BackendUnavailableError

__all__ = ["DEFAULT_BACKEND", "NO_PROBABILITY", "ORACLE_NAME", "Backend", "BackendAnswer", "Observation",
           "SceneOracleBackend", "make_backend"]

DEFAULT_BACKEND = "simcnn"  # what the demo, the evaluation and `perception serve` use unless told otherwise


def make_backend(spec: str, *, allow_hub: bool = False, device: str = "auto", max_new_tokens: int | None = None,
                 uncertainty_band: tuple[float, float] | None = None, threads: int | None = None) -> Backend:
    """Build the backend named by ``spec`` (see the module docstring).

    Args:
        spec: ``simcnn`` | ``simcnn:WEIGHTS`` | ``oracle`` | ``scene-oracle`` | ``molmo`` | ``molmo:SOURCE`` | ``local:FOLDER``.
        allow_hub: Molmo only: a hub repo id may be used.
        device: ``auto`` | ``cpu`` | ``cuda[:N]`` (Molmo: ``auto`` means ``cuda:0``; simcnn: CPU only).
        max_new_tokens: generation length for VLM backends (default per backend).
        uncertainty_band: simcnn only: (low, high); p(yes) strictly inside is UNKNOWN (default 0.4, 0.6).
        threads: simcnn only: torch intra-op threads (default: torch's).

    Raises:
        BackendUnavailableError: unknown spec, or the backend cannot start here (the message says why).
    """
    kind, _, arg = spec.partition(":")
    if kind in ("oracle", ORACLE_NAME) and not arg:
        return SceneOracleBackend()
    if kind == "simcnn":
        from perception.backends.simcnn import SimCnnBackend
        from perception.simcnn.band import DEFAULT_BAND, UncertaintyBand

        if device not in ("auto", "cpu"):
            raise BackendUnavailableError(f"simcnn runs on the CPU only (got --device {device})")
        try:
            band = UncertaintyBand(*uncertainty_band) if uncertainty_band is not None else DEFAULT_BAND
        except ValueError as exc:
            raise BackendUnavailableError(f"simcnn: {exc}") from None
        return SimCnnBackend(arg or None, band=band, threads=threads)
    if kind == "molmo":
        from perception.backends.molmo import MolmoBackend

        return MolmoBackend(arg or None, allow_hub=allow_hub, device="cuda:0" if device == "auto" else device,
                            max_new_tokens=max_new_tokens or 8)
    if kind == "local" and arg:
        from perception.backends.local_vlm import LocalVlmBackend

        return LocalVlmBackend(arg, device=device, max_new_tokens=max_new_tokens or 4)
    raise BackendUnavailableError(f"unknown backend {spec!r}: use simcnn, simcnn:WEIGHTS, oracle, molmo, molmo:FOLDER_OR_REPO "
                                  "or local:FOLDER")
