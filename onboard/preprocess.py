"""Image preparation: a frame as a model input, the same in training and in flight.

Pure functions (no I/O, no state): the runtime's detector
(:mod:`onboard.adapters.detector`) and the training tools
(``tools/train.py``) both call :func:`prepare_input`, so a model sees in
flight exactly what it saw when it learnt.
"""

from __future__ import annotations

from typing import Optional, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from onboard.types import ResizePlan

_INTERPOLATION = {"area": cv2.INTER_AREA, "linear": cv2.INTER_LINEAR}


def resize_for_plan(image_bgr: NDArray[np.uint8], plan: ResizePlan) -> NDArray[np.uint8]:
    """The frame resized as the plan says (area for shrinking, linear for enlarging)."""
    interpolation = _INTERPOLATION.get(plan.interpolation)
    if interpolation is None:
        return image_bgr
    return np.asarray(cv2.resize(image_bgr, plan.resized_wh, interpolation=interpolation))


def prepare_input(
    image_bgr: NDArray[np.uint8],
    plan: ResizePlan,
    channels: str,
    scale: float,
    pad_value: float,
    mean: Optional[Sequence[float]] = None,
    std: Optional[Sequence[float]] = None,
) -> NDArray[np.float32]:
    """A frame as the model input ``[N, 3, H, W]``: resized, placed at the plan's offset
    in the padding (the top-left corner, or the middle), scaled
    (then, for models that want it, less ``mean`` and over ``std`` per channel, in the
    model's channel order). N is 1, or the plan's number of GSD tiles — each the window of
    the resized frame at its origin, padded where it passes the frame's edge."""
    resized = resize_for_plan(image_bgr, plan)
    origins = plan.tiles or ((0, 0),)
    width, height = plan.input_wh
    left, top = plan.offset_xy
    batch = np.empty((len(origins), 3, height, width), dtype=np.float32)
    for index, (x, y) in enumerate(origins):
        window = resized[y : y + height, x : x + width]
        canvas = np.full((height, width, 3), pad_value, dtype=np.float32)
        canvas[top : top + window.shape[0], left : left + window.shape[1]] = window
        if channels == "rgb":
            canvas = canvas[:, :, ::-1]
        canvas *= np.float32(scale)
        if mean is not None:
            canvas -= np.asarray(mean, dtype=np.float32)
        if std is not None:
            canvas /= np.asarray(std, dtype=np.float32)
        batch[index] = canvas.transpose(2, 0, 1)
    return batch
