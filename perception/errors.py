"""Root exception of the perception package and its specific kinds."""

from __future__ import annotations

__all__ = [
    "BackendError",
    "BackendUnavailableError",
    "FrameError",
    "PerceptionError",
    "PointingError",
    "QuestionTreeError",
]


class PerceptionError(Exception):
    """Root of every error raised by :mod:`perception`."""


class QuestionTreeError(PerceptionError):
    """The question-tree file is invalid. The message names the file, the node and the problem.

    Attributes:
        file: path (or ``"<memory>"``) of the tree document.
        node: id of the offending node (or a JSON path such as ``"nodes[3]"``), None for the file itself.
        problem: what is wrong.
    """

    def __init__(self, file: str, node: str | None, problem: str) -> None:
        self.file = file
        self.node = node
        self.problem = problem
        where = f"{file}: node {node!r}" if node is not None else file
        super().__init__(f"{where}: {problem}")


class FrameError(PerceptionError):
    """A camera frame cannot be turned into an image (bad size, stride, format or bytes)."""


class BackendError(PerceptionError):
    """A backend failed while answering a question (the inference ends with the "unknown" label)."""


class BackendUnavailableError(PerceptionError):
    """A backend cannot start here (no CUDA GPU, no weights, missing package). Raised at start, never mid-task."""


class PointingError(PerceptionError):
    """A pointing answer is not exactly one well-formed point element (or the model answered in prose).

    Attributes:
        reason: what is wrong with the answer (also the message).
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)
