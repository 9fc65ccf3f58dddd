"""Image preparation: a frame as a model input, the same in training and in flight.

Pure functions (no I/O, no state): the runtime's detector
(:mod:`onboard.adapters.detector`) and the training tools
(``tools/train.py``) both call :func:`prepare_input`, so a model sees in
flight exactly what it saw when it learnt.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray

from onboard.core.ground_plane import GroundView
from onboard.types import ResizePlan

_INTERPOLATION = {"area-exact": cv2.INTER_AREA, "linear": cv2.INTER_LINEAR}


def shrink(image: NDArray[np.uint8], size_wh: Tuple[int, int]) -> NDArray[np.uint8]:
    """``image`` shrunk to ``size_wh`` without aliasing, on the pixel grid of
    ``cv2.resize`` (pixel centres map as ``(x + 0.5) · scale − 0.5``).

    Box averages of 2 × 2 pixels (OpenCV's fast path) as often as the image stays at
    least as large as ``size_wh``, then bilinear for the rest, a factor below 2 that
    bilinear sampling does not alias. OpenCV's own INTER_AREA at a factor that is not a
    whole number costs 5–13 ms on a 1280 × 720 frame on one core, a third to half of
    the BEV expert's frame; this costs 1–3 ms, and differs from it by about 1–3 grey
    levels on average (an image is padded by its edge pixels to a multiple of the
    halvings' total factor first, so that each halving is exact).
    """
    height, width = image.shape[:2]
    target_w, target_h = size_wh
    halvings = max(0, math.floor(math.log2(min(width / target_w, height / target_h))))
    factor = 1 << halvings
    pad_bottom, pad_right = -height % factor, -width % factor
    level = image
    if pad_bottom or pad_right:
        level = cv2.copyMakeBorder(image, 0, pad_bottom, 0, pad_right, cv2.BORDER_REPLICATE)
    for _ in range(halvings):
        level_h, level_w = level.shape[:2]
        level = cv2.resize(level, (level_w // 2, level_h // 2), interpolation=cv2.INTER_AREA)
    if not (pad_bottom or pad_right):
        # The halvings covered the frame exactly: cv2.resize keeps the grid.
        return np.asarray(cv2.resize(level, size_wh, interpolation=cv2.INTER_LINEAR))
    # The padded level is larger than the frame: map the frame's extent, not the level's.
    step_x, step_y = width / (target_w * factor), height / (target_h * factor)
    to_level = np.array([[step_x, 0.0, 0.5 * step_x - 0.5], [0.0, step_y, 0.5 * step_y - 0.5]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    return np.asarray(
        cv2.warpAffine(level, to_level, size_wh, flags=flags, borderMode=cv2.BORDER_REPLICATE)
    )


def resize_for_plan(image_bgr: NDArray[np.uint8], plan: ResizePlan) -> NDArray[np.uint8]:
    """The frame resized as the plan says: :func:`shrink` for "area", bilinear for
    enlarging ("linear"), OpenCV's INTER_AREA for "area-exact" (the reference the
    benchmark ``bench resize`` compares :func:`shrink` with)."""
    if plan.interpolation == "area":
        return shrink(image_bgr, plan.resized_wh)
    interpolation = _INTERPOLATION.get(plan.interpolation)
    if interpolation is None:
        return image_bgr
    return np.asarray(cv2.resize(image_bgr, plan.resized_wh, interpolation=interpolation))


def warp_to_ground(
    image_bgr: NDArray[np.uint8], view: GroundView, pad_value: float
) -> NDArray[np.uint8]:
    """The frame's ground plane as ``view`` says: shrunk by its prescale (area averaging,
    so that no part finer than the raster aliases), then warped through its homography;
    the raster's pixels outside the frame are ``pad_value``."""
    source = image_bgr
    if view.prescaled_wh != (image_bgr.shape[1], image_bgr.shape[0]):
        source = cv2.resize(image_bgr, view.prescaled_wh, interpolation=cv2.INTER_AREA)
    pad = float(pad_value)
    warped: NDArray[np.uint8] = cv2.warpPerspective(
        source,
        view.source_from_raster,
        view.raster_wh,
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(pad, pad, pad),
    )
    return warped


def prepare_input(
    image_bgr: NDArray[np.uint8],
    plan: ResizePlan,
    channels: str,
    scale: float,
    pad_value: float,
    mean: Optional[Sequence[float]] = None,
    std: Optional[Sequence[float]] = None,
    out: Optional[NDArray[np.float32]] = None,
) -> NDArray[np.float32]:
    """A frame as the model input ``[N, 3, H, W]``: resized, placed at the plan's offset
    in the padding (the top-left corner, or the middle), scaled
    (then, for models that want it, less ``mean`` and over ``std`` per channel, in the
    model's channel order). N is 1, or the plan's number of GSD tiles — each the window of
    the resized frame at its origin, padded where it passes the frame's edge.

    ``out``: a flat float32 buffer to write into when it is large enough (the result is
    a view of its start, valid until the buffer is written again); else a new array.
    Each channel is written straight into its plane of the batch: no frame-sized float
    image in between (a 1280 × 736 input is 11 MB of float32 a copy, and a detector
    that made two a frame kept the allocator's heap growing in flight).
    """
    resized = resize_for_plan(image_bgr, plan)
    origins = plan.tiles or ((0, 0),)
    width, height = plan.input_wh
    left, top = plan.offset_xy
    shape = (len(origins), 3, height, width)
    size = len(origins) * 3 * height * width
    if out is not None and out.dtype == np.float32 and out.ndim == 1 and len(out) >= size:
        batch = out[:size].reshape(shape)
    else:
        batch = np.empty(shape, dtype=np.float32)
    # Model channel c takes the frame's channel sources[c] (BGR frames).
    sources = (2, 1, 0) if channels == "rgb" else (0, 1, 2)
    scale32 = np.float32(scale)
    means = None if mean is None else np.asarray(mean, dtype=np.float32)
    stds = None if std is None else np.asarray(std, dtype=np.float32)
    pads = np.full(3, np.float32(pad_value) * scale32, dtype=np.float32)
    if means is not None:
        pads -= means
    if stds is not None:
        pads /= stds
    for index, (x, y) in enumerate(origins):
        window = resized[y : y + height, x : x + width]
        rows, cols = window.shape[:2]
        for channel, source in enumerate(sources):
            plane = batch[index, channel]
            pad = pads[channel]
            plane[:top] = pad
            plane[top + rows :] = pad
            plane[top : top + rows, :left] = pad
            plane[top : top + rows, left + cols :] = pad
            region = plane[top : top + rows, left : left + cols]
            np.multiply(window[:, :, source], scale32, out=region)
            if means is not None:
                region -= means[channel]
            if stds is not None:
                region /= stds[channel]
    return batch
