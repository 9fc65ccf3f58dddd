"""The shrink that prepares every nadir frame: OpenCV's INTER_AREA's result on its grid;
the model input written channel by channel, as the plain HWC float image would give it."""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple

import cv2
import numpy as np
import pytest

from onboard.preprocess import prepare_input, resize_for_plan, shrink
from onboard.types import ResizePlan


def _spot(shape_hw: Tuple[int, int], at_yx: Tuple[int, int]) -> np.ndarray:
    image = np.zeros((*shape_hw, 3), dtype=np.uint8)
    y, x = at_yx
    image[y : y + 24, x : x + 24] = 255
    return image


def _centroid(image: np.ndarray) -> Tuple[float, float]:
    weight = image[:, :, 0].astype(np.float64)
    ys, xs = np.mgrid[: image.shape[0], : image.shape[1]]
    return float((weight * xs).sum() / weight.sum()), float((weight * ys).sum() / weight.sum())


@pytest.mark.parametrize(
    ("shape_hw", "size_wh"),
    [
        ((720, 1280), (217, 122)),  # 5.9×: two halvings, then bilinear
        ((720, 1280), (867, 488)),  # 1.5×: bilinear only
        ((720, 1280), (640, 360)),  # exactly one halving
        ((719, 1277), (300, 169)),  # odd sides: the frame is padded before halving
        ((1080, 1920), (137, 77)),  # 14×: three halvings of a padded frame
    ],
)
def test_shrink_puts_things_where_inter_area_puts_them(
    shape_hw: Tuple[int, int], size_wh: Tuple[int, int]
) -> None:
    for at_yx in (
        (40, 60),
        (shape_hw[0] // 2, shape_hw[1] // 3),
        (shape_hw[0] - 30, shape_hw[1] - 30),
    ):
        image = _spot(shape_hw, at_yx)
        fast = shrink(image, size_wh)
        exact = cv2.resize(image, size_wh, interpolation=cv2.INTER_AREA)
        assert fast.shape == exact.shape == (size_wh[1], size_wh[0], 3)
        # A spot lands within a quarter of an output pixel of INTER_AREA's spot (the
        # bilinear step samples at a phase of its own: about 0.1 px; a grid off by half
        # a pixel, the classic resize bug, would fail by 0.5).
        assert _centroid(fast) == pytest.approx(_centroid(exact), abs=0.25)
        # The spot's light is kept, not aliased away (within 15 %: a spot of two output
        # pixels meets the bilinear step's sampling at a phase of its own, and each
        # halving rounds to whole grey levels).
        assert float(fast.sum()) == pytest.approx(float(exact.sum()), rel=0.15)


def test_shrink_keeps_a_photograph_close_to_inter_area() -> None:
    rng = np.random.default_rng(7)
    texture = cv2.GaussianBlur(rng.integers(0, 256, (720, 1280, 3), dtype=np.uint8), (0, 0), 2.0)
    for size_wh in ((217, 122), (434, 244), (867, 488)):
        fast = shrink(texture, size_wh).astype(np.float64)
        exact = cv2.resize(texture, size_wh, interpolation=cv2.INTER_AREA).astype(np.float64)
        assert np.abs(fast - exact).mean() < 3.0  # grey levels of 255


def _reference_input(
    image: np.ndarray,
    plan: ResizePlan,
    channels: str,
    scale: float,
    pad_value: float,
    mean: Optional[Sequence[float]] = None,
    std: Optional[Sequence[float]] = None,
) -> np.ndarray:
    """The model input the obvious way: each tile a padded HWC float image, then NCHW."""
    resized = resize_for_plan(image, plan)
    width, height = plan.input_wh
    left, top = plan.offset_xy
    tiles = []
    for x, y in plan.tiles or ((0, 0),):
        window = resized[y : y + height, x : x + width]
        canvas = np.full((height, width, 3), pad_value, dtype=np.float32)
        canvas[top : top + window.shape[0], left : left + window.shape[1]] = window
        if channels == "rgb":
            canvas = canvas[:, :, ::-1]
        canvas = canvas * np.float32(scale)
        if mean is not None:
            canvas = canvas - np.asarray(mean, dtype=np.float32)
        if std is not None:
            canvas = canvas / np.asarray(std, dtype=np.float32)
        tiles.append(canvas.transpose(2, 0, 1))
    return np.stack(tiles)


def _plan(
    resized_wh: Tuple[int, int],
    input_wh: Tuple[int, int],
    interpolation: str = "linear",
    tiles: Tuple[Tuple[int, int], ...] = (),
    offset_xy: Tuple[int, int] = (0, 0),
) -> ResizePlan:
    return ResizePlan(
        (1280, 720), 0.02, 0.02, 1.0, 1.0, None, resized_wh, input_wh, None, interpolation,
        tiles, offset_xy,
    )  # fmt: skip


@pytest.mark.parametrize(
    "plan",
    [
        _plan((1280, 720), (1280, 736)),  # the baseline's letterbox, padded below
        _plan((1280, 720), (1280, 736), offset_xy=(0, 8)),  # centred
        _plan((640, 360), (640, 384), "area"),  # a BEV bucket, shrunk
        _plan((1280, 720), (320, 320), tiles=((0, 0), (320, 0), (1120, 600), (960, 480))),
        _plan((700, 400), (704, 416), "area", offset_xy=(2, 8)),  # padding on every side
    ],
)
@pytest.mark.parametrize(
    "options",
    [
        {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 0},
        {"channels": "bgr", "scale": 1.0, "pad_value": 114},
        {"channels": "rgb", "scale": 1 / 255.0, "pad_value": 114,
         "mean": (0.485, 0.456, 0.406), "std": (0.229, 0.224, 0.225)},
    ],
)  # fmt: skip
def test_the_input_is_the_plain_float_image_bit_for_bit(
    plan: ResizePlan, options: Dict[str, Any]
) -> None:
    image = np.random.default_rng(7).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    expected = _reference_input(image, plan, **options)
    fresh = prepare_input(image, plan, **options)
    assert fresh.dtype == np.float32
    assert fresh.shape == expected.shape
    np.testing.assert_array_equal(fresh, expected)
    # Into a buffer that a detector reuses: the same values, in the buffer's memory.
    buffer = np.full(expected.size + 5, np.nan, dtype=np.float32)
    reused = prepare_input(image, plan, **options, out=buffer)
    assert np.shares_memory(reused, buffer)
    assert reused.flags.c_contiguous
    np.testing.assert_array_equal(reused, expected)
    # A buffer too small (or of another type) is not written: a new array comes back.
    small = np.zeros(expected.size - 1, dtype=np.float32)
    assert not np.shares_memory(prepare_input(image, plan, **options, out=small), small)
