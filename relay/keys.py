"""The per-deployment relay key: made once at set-up, copied to the other end, mode 0600.

File format (JSON, one object): ``{"format": "hvlm-relay-key/1", "key_id": "<16 hex>", "key": "<64 hex>"}``.
The key is 32 bytes from :func:`secrets.token_bytes`; the key id is the first 8 bytes of
SHA-256("hvlm-relay-key-id" + key), so it names the key without revealing it and a frame signed
with another deployment's key is dropped as ``unknown_key`` before any MAC is computed.

Path: ``--key PATH``, else ``$HVLM_RELAY_KEY``, else ``~/.config/hvlm/relay.key``. A key file that
the group or others can read is refused (as ssh refuses such a private key).
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from relay.errors import RelayError

__all__ = ["KEY_FORMAT", "RelayKey", "default_key_path", "generate_key_file", "key_id_of", "load_key"]

KEY_FORMAT = "hvlm-relay-key/1"
KEY_BYTES = 32
KEY_ID_BYTES = 8


def key_id_of(key: bytes) -> bytes:
    """The 8-byte id of ``key`` (public: it goes into every frame)."""
    return hashlib.sha256(b"hvlm-relay-key-id" + key).digest()[:KEY_ID_BYTES]


@dataclass(frozen=True)
class RelayKey:
    """A loaded key. ``repr`` never shows the secret."""

    key: bytes
    key_id: bytes

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES or self.key_id != key_id_of(self.key):
            raise RelayError("relay key: need 32 key bytes and the matching key id")

    def __repr__(self) -> str:
        return f"RelayKey(key_id={self.key_id.hex()})"

    @classmethod
    def from_bytes(cls, key: bytes) -> RelayKey:
        return cls(key=key, key_id=key_id_of(key))


def default_key_path() -> Path:
    """``$HVLM_RELAY_KEY`` or ``~/.config/hvlm/relay.key``."""
    env = os.environ.get("HVLM_RELAY_KEY")
    return Path(env) if env else Path.home() / ".config" / "hvlm" / "relay.key"


def generate_key_file(path: Path, *, overwrite: bool = False) -> RelayKey:
    """Write a fresh key to ``path`` with mode 0600 (the parent folder is made 0700 if new).

    Raises:
        RelayError: the file exists and ``overwrite`` is false.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise RelayError(f"{path}: a relay key exists already (use --force to replace it; both ends need the new one)")
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    key = RelayKey.from_bytes(secrets.token_bytes(KEY_BYTES))
    text = json.dumps({"format": KEY_FORMAT, "key_id": key.key_id.hex(), "key": key.key.hex()}) + "\n"
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text.encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return key


def load_key(path: Path | None = None) -> RelayKey:
    """Read and check a key file (see the module docstring).

    Raises:
        RelayError: missing, readable by group/others, malformed, or the key id does not match.
    """
    path = Path(path) if path is not None else default_key_path()
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RelayError(f"{path}: no relay key (make one with `python -m relay keygen --key {path}` "
                         "and copy it to the other end)") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise RelayError(f"{path}: mode {stat.S_IMODE(st.st_mode):04o} lets others read the relay key; "
                         f"run `chmod 600 {path}`")
    if st.st_size > 4096:
        raise RelayError(f"{path}: {st.st_size} bytes is not a relay key file")
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(obj, dict) or obj.get("format") != KEY_FORMAT:
            raise ValueError(f"format is not {KEY_FORMAT!r}")
        key = bytes.fromhex(str(obj["key"]))
        key_id = bytes.fromhex(str(obj["key_id"]))
    except (ValueError, KeyError, UnicodeDecodeError) as exc:
        raise RelayError(f"{path}: not a relay key file: {exc}") from None
    if len(key) != KEY_BYTES or key_id != key_id_of(key):
        raise RelayError(f"{path}: key and key_id do not match (a corrupted or hand-edited key file)")
    return RelayKey(key=key, key_id=key_id)
