"""``camera_image_t`` <-> PIL image, with every size and format field checked."""

from __future__ import annotations

import time

import numpy as np
from PIL import Image

from lcm_types import camera_image_t
from perception.errors import FrameError
from perception.image_limits import open_bounded

__all__ = ["frame_to_image", "image_to_frame"]

_MAX_SIDE = 8192  # [px] anything larger is a corrupt header, not a camera


def frame_to_image(msg: camera_image_t) -> Image.Image:
    """Decode a camera frame into an RGB PIL image.

    Raises:
        FrameError: bad width/height/row_stride/size, unknown ``pixel_format``, or undecodable PNG/JPEG.
    """
    w, h, fmt = int(msg.width), int(msg.height), int(msg.pixel_format)
    data = bytes(msg.data)
    if len(data) != msg.size:
        raise FrameError(f"frame {msg.seq}: size field {msg.size} != {len(data)} data bytes")
    if fmt == camera_image_t.PIXEL_RGB8:
        if not (0 < w <= _MAX_SIDE and 0 < h <= _MAX_SIDE):
            raise FrameError(f"frame {msg.seq}: bad RGB8 size {w}x{h} px")
        stride = int(msg.row_stride) or 3 * w
        if stride < 3 * w:
            raise FrameError(f"frame {msg.seq}: row_stride {stride} B < 3 * width ({3 * w} B)")
        if len(data) < stride * (h - 1) + 3 * w:
            raise FrameError(f"frame {msg.seq}: {len(data)} B is too short for {w}x{h} RGB8 with row_stride {stride}")
        rows = np.frombuffer(data, dtype=np.uint8, count=stride * (h - 1) + 3 * w)
        pixels = np.lib.stride_tricks.as_strided(rows, shape=(h, w, 3), strides=(stride, 3, 1))
        return Image.fromarray(np.ascontiguousarray(pixels))
    if fmt in (camera_image_t.PIXEL_PNG, camera_image_t.PIXEL_JPEG):
        # Dimensions from the header first (a small PNG can decode to 9000 x 9000): image_limits.
        return open_bounded(data, f"frame {msg.seq}", kind="PNG" if fmt == camera_image_t.PIXEL_PNG else "JPEG")
    raise FrameError(f"frame {msg.seq}: unknown pixel_format {fmt}")


def image_to_frame(image: Image.Image, *, seq: int = 0, utime: int | None = None, scene: str = "", scene_seed: int = -1,
                   camera_name: str = "head_d435i", fovy: float = 58.0) -> camera_image_t:
    """An RGB8 ``camera_image_t`` of ``image`` (tests and tools; the sim bridge has its own publisher)."""
    rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
    msg = camera_image_t()
    msg.utime = int(time.time() * 1e6) if utime is None else int(utime)
    msg.seq = int(seq)
    msg.camera_name = camera_name
    msg.frame_id = "head_camera"
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.row_stride = 3 * msg.width
    msg.pixel_format = camera_image_t.PIXEL_RGB8
    msg.fovy = float(fovy)
    msg.scene = scene
    msg.scene_seed = int(scene_seed)
    msg.data = rgb.tobytes()
    msg.size = len(msg.data)
    return msg
