"""Camera image -> network input: one fixed resize, shared by training, evaluation and inference.

The network sees the head-camera RGB image resized to :data:`INPUT_WIDTH` x :data:`INPUT_HEIGHT`
(192 x 144 px, the 4:3 aspect of the 640 x 480 camera; at 128 x 96 small objects such as the egg
in the hand were not learnable, see ``/work/shared/ENVIRONMENT.md``). The data set is stored
already resized by :func:`resize_image`, so a training image and a live frame go through exactly
the same interpolation.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from PIL import Image

__all__ = ["INPUT_HEIGHT", "INPUT_WIDTH", "MEAN", "STD", "resize_image", "to_input_array"]

INPUT_WIDTH: Final = 192  # [px]
INPUT_HEIGHT: Final = 144  # [px]
MEAN: Final = 0.5  # input normalisation: (x / 255 - MEAN) / STD, per channel
STD: Final = 0.25


def resize_image(image: Image.Image) -> Image.Image:
    """``image`` as RGB, resized to the network input size (bilinear, antialiased)."""
    rgb = image.convert("RGB")
    if rgb.size == (INPUT_WIDTH, INPUT_HEIGHT):
        return rgb
    return rgb.resize((INPUT_WIDTH, INPUT_HEIGHT), Image.Resampling.BILINEAR)


def to_input_array(image: Image.Image) -> np.ndarray:
    """The normalised network input of one image, float32 of shape (3, INPUT_HEIGHT, INPUT_WIDTH)."""
    arr = np.asarray(resize_image(image), dtype=np.float32)
    return ((arr / 255.0 - MEAN) / STD).transpose(2, 0, 1).copy()
