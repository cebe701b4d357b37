"""Image size checked from the header, before any pixel is decoded.

A small PNG can decode to 9000 x 9000 RGB (a 400 MB buffer and seconds of CPU). PNG dimensions
are read straight from the IHDR chunk (the first 24 bytes, no decoder involved); other formats
from Pillow's lazy ``Image.open`` (which parses only the header). Anything wider or taller than
:data:`MAX_SIDE` or with more than :data:`MAX_PIXELS` pixels is refused before decoding.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path

from PIL import Image

from perception.errors import FrameError

__all__ = ["MAX_PIXELS", "MAX_SIDE", "check_image_size", "open_bounded", "png_size"]

MAX_SIDE = 8192  # [px] a larger side is a corrupt header or an attack, not a camera
MAX_PIXELS = 4096 * 3072  # [px] 12.6 Mpx: a D435i frame is 0.3-2 Mpx
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR chunk; ``None`` when ``data`` is not a PNG.

    Raises:
        FrameError: a PNG signature without a valid IHDR chunk first.
    """
    if not data.startswith(_PNG_SIGNATURE):
        return None
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise FrameError("PNG without an IHDR chunk first (truncated or corrupt header)")
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


def check_image_size(width: int, height: int, where: str) -> None:
    """Refuse a size outside (0, MAX_SIDE] per side or above MAX_PIXELS.

    Raises:
        FrameError: naming ``where`` and the size.
    """
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE) or width * height > MAX_PIXELS:
        raise FrameError(f"{where}: image of {width}x{height} px refused before decoding "
                         f"(max {MAX_SIDE} px per side, {MAX_PIXELS} px in all)")


def open_bounded(source: bytes | str | Path, where: str, *, kind: str = "image") -> Image.Image:
    """Decode an encoded image (bytes or a file) into RGB, its size checked from the header first.

    Raises:
        FrameError: too large, or not decodable.
    """
    try:
        if isinstance(source, bytes):
            head = source[:24]
            fp: io.BytesIO | Path = io.BytesIO(source)
        else:
            fp = Path(source)
            with fp.open("rb") as f:
                head = f.read(24)
        size = png_size(head)
        if size is not None:
            check_image_size(*size, where)
        with Image.open(fp) as img:  # lazy: only the header is parsed here
            check_image_size(*img.size, where)
            return img.convert("RGB")
    except FrameError:
        raise
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise FrameError(f"{where}: cannot decode {kind} data: {exc}") from None
