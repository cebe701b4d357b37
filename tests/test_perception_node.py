"""The perception process: frames in, labels out, the LCM handler never blocked, bad messages survived.

In-process tests drive :class:`perception.node.PerceptionNode` over ``memq://``; the last test runs
``python -m perception serve`` as a real process on this run's udpm:// bus.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import lcm
import numpy as np
import pytest
from PIL import Image

from lcm_types import camera_image_t, channels, joint_command_t, sim_ground_truth_t, task_label_t
from lcm_types.codec import decode, encode
from perception.backends.base import Observation
from perception.backends.oracle import SceneOracleBackend
from perception.camera_frame import frame_to_image, image_to_frame
from perception.errors import FrameError
from perception.node import PerceptionNode
from perception.tree import Question, load_question_tree
from runtime.bus import open_lcm

ROOT = Path(__file__).resolve().parent.parent

TOOL_POKE = {"scene": "tool_poke", "seed": 0, "task": "ignored by the oracle",
             "objects": [{"name": "fork", "kind": "fork", "position": [0.4, -0.19, 0.89], "held_by": "right"},
                         {"name": "tomato", "kind": "tomato", "position": [0.47, -0.2, 0.75], "held_by": None}],
             "hands": {"left": None, "right": "fork"}}


def _image() -> Image.Image:
    return Image.fromarray(np.random.default_rng(1).integers(0, 256, size=(24, 32, 3), dtype=np.uint8))


def _frame(seq: int) -> bytes:
    """An encoded tool_poke camera frame."""
    return encode(channels.HEAD_CAMERA_RGB, image_to_frame(_image(), seq=seq, scene="tool_poke", scene_seed=0))


def _truth(desc: dict[str, Any]) -> sim_ground_truth_t:
    msg = sim_ground_truth_t()
    msg.scene, msg.seed = desc["scene"], desc["seed"]
    msg.scene_description = json.dumps(desc)
    return msg


class SlowOracle(SceneOracleBackend):
    """The oracle with a delay per question: stands in for a slow VLM."""

    def __init__(self, delay_s: float) -> None:
        super().__init__()
        self.delay_s = delay_s
        self.threads: set[str] = set()

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> Any:
        self.threads.add(threading.current_thread().name)
        time.sleep(self.delay_s)
        return super().ask(observation, question, instruction)


def _pump(lc: lcm.LCM, until: Any, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        lc.handle_timeout(20)


def test_frame_decoding_rgb8_with_stride_png_and_bad_frames() -> None:
    img = _image()
    frame = image_to_frame(img, seq=3)
    assert np.array_equal(np.asarray(frame_to_image(frame)), np.asarray(img))
    padded = image_to_frame(img)
    rows = np.asarray(img).reshape(24, 96)
    padded.row_stride = 100
    padded.data = np.hstack([rows, np.zeros((24, 4), np.uint8)]).tobytes()
    padded.size = len(padded.data)
    assert np.array_equal(np.asarray(frame_to_image(padded)), np.asarray(img))
    import io

    png = camera_image_t()
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    png.pixel_format, png.data = camera_image_t.PIXEL_PNG, buf.getvalue()
    png.size = len(png.data)
    assert np.array_equal(np.asarray(frame_to_image(png)), np.asarray(img))
    for field, value, fragment in [("size", 5, "size field"), ("width", 0, "bad RGB8 size"), ("row_stride", 10, "row_stride"),
                                   ("pixel_format", 9, "unknown pixel_format")]:
        bad = image_to_frame(img)
        setattr(bad, field, value)
        with pytest.raises(FrameError, match=fragment):
            frame_to_image(bad)
    png.data = b"\x89PNG garbage"
    png.size = len(png.data)
    with pytest.raises(FrameError, match="cannot decode PNG"):
        frame_to_image(png)


def test_inference_runs_off_the_handler_thread_and_frames_are_dropped_while_busy() -> None:
    lc = lcm.LCM("memq://")
    labels: list[task_label_t] = []
    lc.subscribe(channels.TASK_LABEL, lambda ch, data: labels.append(decode(ch, data)))
    backend = SlowOracle(delay_s=0.05)
    node = PerceptionNode(lc, load_question_tree(), backend)
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
    lc.handle_timeout(50)
    t0 = time.monotonic()
    for seq in range(6):
        lc.publish(channels.HEAD_CAMERA_RGB, _frame(seq))
        lc.handle_timeout(50)
    handler_s = time.monotonic() - t0
    _pump(lc, lambda: labels)
    node.close()
    assert handler_s < 0.2, "the handlers returned at once: none waited for the >= 0.2 s tree"
    assert backend.threads == {"perception-worker"}
    assert len(labels) == 1 and node.stats.frames_dropped_busy >= 3
    assert node.stats.frames_received == 6
    msg = labels[0]
    assert msg.label == load_question_tree().leaf_for_task("tool_poke").label and msg.is_oracle and msg.backend == "scene-oracle"
    assert msg.image_seq == 0 and msg.num_steps == len(msg.trace) >= 3


def test_bad_messages_are_rejected_and_the_node_goes_on() -> None:
    lc = lcm.LCM("memq://")
    labels: list[task_label_t] = []
    lc.subscribe(channels.TASK_LABEL, lambda ch, data: labels.append(decode(ch, data)))
    node = PerceptionNode(lc, load_question_tree(), SceneOracleBackend(), once=True)
    lc.publish(channels.HEAD_CAMERA_RGB, joint_command_t().encode())  # wrong type on the camera channel
    lc.publish(channels.HEAD_CAMERA_RGB, b"\x00\x01")  # truncated
    bad_truth = sim_ground_truth_t()
    bad_truth.scene_description = "{oops"
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, bad_truth))
    broken = image_to_frame(_image(), seq=1, scene="tool_poke", scene_seed=0)
    broken.width = 0
    lc.publish(channels.HEAD_CAMERA_RGB, encode(channels.HEAD_CAMERA_RGB, broken))
    _pump(lc, lambda: node.stats.frames_skipped >= 1, timeout_s=5)
    # A good frame before any ground truth for its scene: skipped, not guessed.
    time.sleep(0.05)  # let the worker finish with the broken frame
    lc.publish(channels.HEAD_CAMERA_RGB, _frame(2))
    _pump(lc, lambda: node.stats.frames_skipped >= 2, timeout_s=5)
    assert node.stats.frames_skipped == 2
    assert node.stats.messages_rejected == 3 and not labels
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
    lc.publish(channels.HEAD_CAMERA_RGB, _frame(3))
    stats = node.run(timeout_ms=20)  # once=True: returns after the first label
    lc.handle_timeout(50)
    assert stats.labels_published == 1 and labels and labels[0].image_seq == 3


def test_min_interval_drops_frames_that_come_too_soon() -> None:
    lc = lcm.LCM("memq://")
    node = PerceptionNode(lc, load_question_tree(), SceneOracleBackend(), min_interval_s=60.0)
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
    lc.publish(channels.HEAD_CAMERA_RGB, _frame(0))
    _pump(lc, lambda: node.stats.labels_published == 1, timeout_s=5)
    for seq in (1, 2):
        lc.publish(channels.HEAD_CAMERA_RGB, _frame(seq))
        lc.handle_timeout(50)
    node.close()
    assert node.stats.labels_published == 1 and node.stats.frames_dropped_interval == 2


@pytest.mark.process
@pytest.mark.lcm_bus
def test_serve_process_over_udpm_publishes_an_oracle_label(lcm_url: str) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "perception", "serve", "--backend", "oracle", "--once"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "READY"
        lc = open_lcm()
        labels: list[task_label_t] = []
        lc.subscribe(channels.TASK_LABEL, lambda ch, data: labels.append(decode(ch, data)))
        lc.publish(channels.HEAD_CAMERA_RGB, sim_ground_truth_t().encode())  # wrong type first: logged, survived
        deadline = time.monotonic() + 20
        seq = 0
        while not labels and time.monotonic() < deadline:
            lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
            lc.publish(channels.HEAD_CAMERA_RGB, _frame(seq))
            seq += 1
            lc.handle_timeout(200)
        assert proc.wait(timeout=20) == 0
        _, err = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert labels, f"no TASK_LABEL received; stderr:\n{err if proc.poll() is not None else ''}"
    msg = labels[0]
    assert msg.label == load_question_tree().leaf_for_task("tool_poke").label
    assert msg.is_oracle and msg.backend == "scene-oracle" and msg.leaf_id == "leaf_tool_poke"
    assert "SCENE ORACLE" in err and "REJECTED HEAD_CAMERA_RGB: fingerprint mismatch" in err


def _depth(color_seq: int, utime: int, camera_x: float, size: tuple[int, int] = (32, 24)) -> bytes:
    """A flat depth frame (1 m everywhere) aligned to colour frame ``color_seq`` captured at ``utime``,
    its camera at x = ``camera_x`` m looking down (optical z = world −z)."""
    from lcm_types import depth_image_t
    from runtime.depth_image import encode_depth

    w, h = size
    msg = depth_image_t()
    msg.utime, msg.seq, msg.color_seq = utime, color_seq, color_seq
    msg.camera_name, msg.frame_id = "head_d435i", "head_camera_optical"
    msg.width, msg.height = w, h
    msg.depth_scale, msg.min_depth, msg.max_depth = 0.001, 0.1, 10.0
    msg.fx = msg.fy = 30.0
    msg.cx, msg.cy = (w - 1) / 2, (h - 1) / 2
    msg.distortion_model, msg.distortion = depth_image_t.DISTORTION_NONE, [0.0] * 5
    msg.camera_position = [camera_x, -0.2, 1.75]
    msg.camera_quaternion = [0.0, 1.0, 0.0, 0.0]  # 180 deg about x: optical z points down
    msg.scene, msg.scene_seed = "tool_poke", 0
    data = encode_depth(np.ones((h, w))).astype("<u2").tobytes()
    msg.size, msg.data = len(data), data
    return encode(channels.HEAD_CAMERA_DEPTH, msg)


def test_a_frame_is_localised_with_its_own_depth_frame_not_a_stale_one_of_the_same_seq() -> None:
    """A restarted bridge numbers frames from 0 again: the depth frame of colour frame 0 is the one with
    its capture time too. The oracle's estimate carries the pixel its camera projects the tomato to."""
    lc = lcm.LCM("memq://")
    labels: list[task_label_t] = []
    lc.subscribe(channels.TASK_LABEL, lambda ch, data: labels.append(decode(ch, data)))
    node = PerceptionNode(lc, load_question_tree(), SceneOracleBackend())
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
    lc.publish(channels.HEAD_CAMERA_DEPTH, _depth(0, 1_000, camera_x=0.0))  # the previous bridge's frame 0
    lc.handle_timeout(50)
    lc.handle_timeout(50)
    frame = image_to_frame(_image(), seq=0, utime=2_000, scene="tool_poke", scene_seed=0)
    lc.publish(channels.HEAD_CAMERA_RGB, encode(channels.HEAD_CAMERA_RGB, frame))
    lc.handle_timeout(50)
    lc.publish(channels.HEAD_CAMERA_DEPTH, _depth(0, 2_000, camera_x=0.47))  # this frame's, just after it
    _pump(lc, lambda: labels)
    node.close()
    assert len(labels) == 1 and labels[0].num_objects == 1, labels[0].localisation_reason if labels else "no label"
    est = labels[0].objects[0]
    assert est.is_oracle and est.object == "tomato" and est.arm == 1
    # the camera 1.03 m above the table, straight over the tomato (x 0.47, y -0.20): the image centre
    assert est.pixel[0] == pytest.approx(15.5, abs=0.5) and est.pixel[1] == pytest.approx(11.5, abs=0.5)


def test_without_a_depth_stream_labels_stop_waiting_for_one_after_a_few_frames() -> None:
    """A colour-only camera: the first frames wait ``depth_wait_s`` for a depth frame in vain, then the
    node stops waiting; every label is published, without a pixel for the positions."""
    lc = lcm.LCM("memq://")
    labels: list[task_label_t] = []
    lc.subscribe(channels.TASK_LABEL, lambda ch, data: labels.append(decode(ch, data)))
    node = PerceptionNode(lc, load_question_tree(), SceneOracleBackend(), depth_wait_s=0.3)
    lc.publish(channels.SIM_GROUND_TRUTH, encode(channels.SIM_GROUND_TRUTH, _truth(TOOL_POKE)))
    lc.handle_timeout(50)
    for seq in range(3):  # each waits its 0.3 s
        lc.publish(channels.HEAD_CAMERA_RGB, _frame(seq))
        _pump(lc, lambda n=seq: len(labels) > n)
    assert len(labels) == 3 and node._unpaired == 3
    node.depth_wait_s = 30.0  # a wait now would outlast the pump below
    lc.publish(channels.HEAD_CAMERA_RGB, _frame(3))
    _pump(lc, lambda: len(labels) > 3, timeout_s=10.0)
    node.close()
    assert len(labels) == 4, "no label within 10 s: the node still waited for a depth frame no stream sends"
    # the oracle needs no camera for the positions; the pixel is unknown without one
    assert labels[0].num_objects == 1 and list(labels[0].objects[0].pixel) == [-1.0, -1.0]
