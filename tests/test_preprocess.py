"""The shrink that prepares every nadir frame: OpenCV's INTER_AREA's result on its grid."""

from __future__ import annotations

from typing import Tuple

import cv2
import numpy as np
import pytest

from onboard.preprocess import shrink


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
