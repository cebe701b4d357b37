"""Process readiness without log text: a child announces "ready" on a pipe its launcher gave it.

systemd's ``sd_notify`` in spirit, over an inherited pipe instead of a socket: a launcher that
wants to know when a process is up (:mod:`launcher.supervisor`, ``ProcessSpec.ready``) opens a
pipe, passes the write end to the child and names its descriptor in ``$HVLM_READY_FD``; the child
calls :func:`announce_ready` once it has subscribed / loaded what it needs. Log lines stay what
they were, for people; nobody parses them to learn that a process is ready.

Outside a launcher (no ``$HVLM_READY_FD``) :func:`announce_ready` does nothing.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["READY_FD_ENV", "READY_MESSAGE", "announce_ready", "is_ready_message"]

READY_FD_ENV = "HVLM_READY_FD"
READY_MESSAGE = "READY=1"
_MAX_DETAIL = 200


def announce_ready(detail: str = "") -> bool:
    """Tell the launcher (if any) that this process is ready; once per process.

    Args:
        detail: one short line for the launcher's log (what the process serves).

    Returns:
        True when a launcher was told, False when none asked (or the pipe is gone).
    """
    fd_text = os.environ.pop(READY_FD_ENV, "")  # popped: a process this one starts later is not told to announce
    if not fd_text:
        return False
    try:
        fd = int(fd_text)
    except ValueError:
        return False
    line = READY_MESSAGE + (" " + " ".join(detail.split())[:_MAX_DETAIL] if detail else "") + "\n"
    try:
        os.write(fd, line.encode("utf-8", errors="replace"))
    except OSError:
        return False
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)
    return True


def is_ready_message(line: str) -> bool:
    """Whether ``line`` (read from the pipe) is a ready announcement."""
    return line.split(" ", 1)[0].strip() == READY_MESSAGE
