"""The perception process: HEAD_CAMERA_RGB + HEAD_CAMERA_DEPTH (+ SIM_GROUND_TRUTH for the oracle) in, TASK_LABEL out.

Threads: the LCM handlers run on the caller's thread (:meth:`PerceptionNode.run` spins
``handle_timeout``) and only decode, check and hand a frame over; the question tree runs on one
worker thread, so a slow VLM never blocks the bus. While the worker is busy, new frames are
**dropped** (counted), not queued: a label describes the scene as it is now, not a backlog.
``min_interval_s`` also drops frames that arrive sooner than that after the last accepted one.

Ground truth (oracle only): the latest ``scene_description`` per ``(scene, seed)`` is kept; a frame
is answered with the description of its own ``scene``/``scene_seed`` (the sim sets both), or the
latest one when the frame names no scene. A frame with no matching description is skipped.

Depth: the latest few ``depth_image_t`` are kept by the colour ``seq`` they are aligned to and their
capture time (a restarted camera or sim bridge numbers its frames from 0 again); a frame is
localised (:mod:`perception.localise`) with its own depth frame, waited for up to
``depth_wait_s`` (the camera may send it just after the colour) while depth frames arrive (one within
the last ``_DEPTH_STREAM_S``) or until ``_UNPAIRED_MAX`` colour frames in a row found none (a
colour-only camera: its later labels are not delayed). Without one the label is still published,
with no object positions and the reason in ``localisation_reason``.

Bad messages (wrong type on a channel, truncated, bad image, bad scene JSON, a malformed depth
frame) are logged and skipped; the process keeps running.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from lcm_types import camera_image_t, channels
from lcm_types.codec import decode, encode
from lcm_types.errors import ContractError
from perception.backends.base import Backend, Observation
from perception.camera_frame import frame_to_image
from perception.errors import PerceptionError
from perception.infer import InferenceResult, infer_task
from perception.localise import CameraView
from perception.tree import QuestionTree
from runtime.scene_description import SceneDescription
from runtime.stop_flag import StopFlag, StopRequest
from runtime.text_limits import RateLimitedLog

__all__ = ["NodeStats", "PerceptionNode"]

_log = logging.getLogger(__name__)
_rl = RateLimitedLog(_log)  # bad input is logged at most once a second per kind, with a count
_DEPTH_KEEP = 8  # depth frames kept (by the colour seq they align to)
_DEPTH_STREAM_S = 5.0  # [s] a depth frame this recent: the stream is live, a colour frame waits for its depth
_UNPAIRED_MAX = 3  # colour frames in a row without a depth frame: stop waiting for one (until one arrives)


@dataclass
class NodeStats:
    """Counters of the process (read them for monitoring; written by the node only)."""

    frames_received: int = 0
    frames_dropped_busy: int = 0
    frames_dropped_interval: int = 0
    frames_skipped: int = 0  # accepted but not inferred: bad image or (oracle) no ground truth
    messages_rejected: int = 0
    labels_published: int = 0
    last_result: InferenceResult | None = field(default=None, repr=False)


class PerceptionNode:
    """Runs the question tree on camera frames from ``lc`` and publishes a ``task_label_t`` each.

    Args:
        lc: an open ``lcm.LCM``.
        tree: the question tree.
        backend: answers the questions (its ``is_oracle`` decides whether SIM_GROUND_TRUTH is needed).
        once: stop after the first published label.
        min_interval_s: [s] drop frames arriving sooner than this after the last accepted one.
    """

    def __init__(self, lc: Any, tree: QuestionTree, backend: Backend, *, once: bool = False, min_interval_s: float = 0.0,
                 depth_wait_s: float = 1.0) -> None:
        self.lc = lc
        self.tree = tree
        self.backend = backend
        self.once = once
        self.min_interval_s = float(min_interval_s)
        self.stats = NodeStats()
        self.done = threading.Event()
        self._busy = threading.Event()
        self._frames: queue.Queue[camera_image_t | None] = queue.Queue(maxsize=1)
        self._truth: dict[tuple[str, int | None], SceneDescription] = {}
        self._latest_truth: SceneDescription | None = None
        self._truth_lock = threading.Lock()
        self._last_accept = -float("inf")
        self._seq = 0
        self.depth_wait_s = float(depth_wait_s)
        self._depth: dict[tuple[int, int], CameraView] = {}  # (colour seq, capture utime) -> its camera
        self._depth_cond = threading.Condition()
        self._last_depth_at = -float("inf")  # [s] monotonic time of the last depth frame
        self._unpaired = 0  # colour frames in a row that found no depth frame
        self._subs = [lc.subscribe(channels.HEAD_CAMERA_RGB, self._on_camera),
                      lc.subscribe(channels.HEAD_CAMERA_DEPTH, self._on_depth)]
        if backend.is_oracle:
            self._subs.append(lc.subscribe(channels.SIM_GROUND_TRUTH, self._on_truth))
        self._worker = threading.Thread(target=self._work, name="perception-worker", daemon=True)
        self._worker.start()

    # -- LCM handlers: decode, check, hand over; never infer here ---------------------------
    def _on_camera(self, channel: str, data: bytes) -> None:
        try:
            msg = decode(channels.HEAD_CAMERA_RGB, data)
        except ContractError as exc:
            self.stats.messages_rejected += 1
            _rl.warning("rejected camera", "REJECTED %s", exc)
            return
        self.stats.frames_received += 1
        if self.done.is_set():
            return
        now = time.monotonic()
        if now - self._last_accept < self.min_interval_s:
            self.stats.frames_dropped_interval += 1
            return
        if self._busy.is_set():
            self.stats.frames_dropped_busy += 1
            return
        self._busy.set()
        self._last_accept = now
        self._frames.put_nowait(msg)

    def _on_depth(self, channel: str, data: bytes) -> None:
        try:
            msg = decode(channels.HEAD_CAMERA_DEPTH, data)
            view = CameraView.from_depth_message(msg)
        except (ContractError, ValueError) as exc:
            self.stats.messages_rejected += 1
            _rl.warning("rejected depth", "REJECTED %s: %s", channel, exc)
            return
        with self._depth_cond:
            self._depth[(int(msg.color_seq), int(msg.utime))] = view
            self._last_depth_at = time.monotonic()
            while len(self._depth) > _DEPTH_KEEP:  # bounded: the oldest go first
                self._depth.pop(next(iter(self._depth)))
            self._depth_cond.notify_all()

    def _camera_for(self, frame: camera_image_t) -> CameraView | None:
        """The depth frame aligned to ``frame`` (the same colour seq and capture time; waited for up to
        ``depth_wait_s``), or None."""
        key = (int(frame.seq), int(frame.utime))
        with self._depth_cond:
            if self._unpaired < _UNPAIRED_MAX or time.monotonic() - self._last_depth_at < _DEPTH_STREAM_S:
                self._depth_cond.wait_for(lambda: key in self._depth, timeout=self.depth_wait_s)
            view = self._depth.get(key)
            self._unpaired = 0 if view is not None else self._unpaired + 1
            return view

    def _on_truth(self, channel: str, data: bytes) -> None:
        try:
            msg = decode(channels.SIM_GROUND_TRUTH, data)
            scene = SceneDescription.from_json(msg.scene_description)
        except (ContractError, PerceptionError) as exc:
            self.stats.messages_rejected += 1
            _rl.warning("rejected truth", "REJECTED %s: %s", channel, exc)
            return
        key = (scene.scene, scene.seed if scene.seed is not None else int(msg.seed))
        with self._truth_lock:
            if key not in self._truth and len(self._truth) >= 64:
                self._truth.pop(next(iter(self._truth)))  # bounded: old scenes age out
            self._truth[key] = scene
            self._latest_truth = scene

    # -- worker ------------------------------------------------------------------------------
    def _scene_for(self, frame: camera_image_t) -> SceneDescription | None:
        with self._truth_lock:
            if frame.scene:
                return self._truth.get((frame.scene, int(frame.scene_seed)))
            return self._latest_truth

    def _work(self) -> None:
        while True:
            frame = self._frames.get()
            if frame is None:
                return
            try:
                self._infer_and_publish(frame)
            except Exception:  # the worker must survive anything one frame does; logged with traceback
                self.stats.frames_skipped += 1
                _log.exception("frame %d: inference failed", frame.seq)
            finally:
                self._busy.clear()

    def _infer_and_publish(self, frame: camera_image_t) -> None:
        try:
            image = frame_to_image(frame)
        except PerceptionError as exc:
            self.stats.frames_skipped += 1
            _rl.warning("frame skipped", "frame skipped: %s", exc)
            return
        scene = None
        if self.backend.is_oracle:
            scene = self._scene_for(frame)
            if scene is None:
                self.stats.frames_skipped += 1
                _log.warning("frame %d skipped: no SIM_GROUND_TRUTH scene description yet for scene %r seed %d",
                             frame.seq, frame.scene, frame.scene_seed)
                return
        camera = self._camera_for(frame)
        if camera is not None and (camera.width, camera.height) != image.size:
            _rl.warning("depth size", "depth frame for %d is %dx%d, the colour %dx%d: not used", frame.seq,
                        camera.width, camera.height, *image.size)
            camera = None
        result = infer_task(self.tree, self.backend, Observation(image, scene, int(frame.utime), int(frame.seq), camera))
        self._seq += 1
        msg = result.to_message(self._seq)
        self.lc.publish(channels.TASK_LABEL, encode(channels.TASK_LABEL, msg))
        self.stats.labels_published += 1
        self.stats.last_result = result
        oracle = " [ORACLE: ground truth, not a VLM]" if result.is_oracle else ""
        why = f" ({result.unknown_reason})" if result.unknown_reason else ""
        _log.info("label %d (frame %d, %s%s): %r%s in %.1f ms, %d questions", self._seq, frame.seq, result.backend, oracle,
                  result.label, why, result.inference_ms, len(result.trace))
        if self.once:
            self.done.set()

    # -- loop --------------------------------------------------------------------------------
    def run(self, stop: StopRequest | None = None, timeout_ms: int = 100) -> NodeStats:
        """Handle LCM messages until ``stop`` is set or (with ``once``) a label is published.

        Returns:
            The counters.
        """
        stop = stop or StopFlag()
        try:
            while not stop.is_set() and not self.done.is_set():
                try:
                    self.lc.handle_timeout(timeout_ms)
                except OSError as exc:  # EINTR from the Ctrl-C / SIGTERM that set `stop`, or a receive error
                    if stop.is_set():
                        break
                    _rl.warning("receive error", "LCM receive failed: %s", exc)
                    time.sleep(0.001)
        finally:
            self.close()
        return self.stats

    def close(self) -> None:
        """Stop the worker (after the frame in progress) and unsubscribe."""
        if self._worker.is_alive():
            with contextlib.suppress(queue.Full):
                self._frames.put(None, timeout=1.0)
            self._worker.join(timeout=30.0)
        for sub in self._subs:
            self.lc.unsubscribe(sub)
        self._subs = []
