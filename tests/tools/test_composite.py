"""tools/composite: frames on real ground with vehicles of real sizes, deterministic by seed.

A photograph stands in here as a generated texture (numpy only, so these run
on Python 3.8 too); tests/tools/test_real_imagery.py composes on the real ones.
"""

from __future__ import annotations

import math
import random
from typing import Any, List

import cv2
import numpy as np

from tools import composite


def _photo() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(40, 160, (600, 800, 3), dtype=np.uint8)


def test_the_same_seed_gives_the_same_frame_and_boxes() -> None:
    photos = [(_photo(), 0.10)]
    a = composite.compose(photos, (640, 360), 0.08, random.Random(4), negative=False)
    b = composite.compose(photos, (640, 360), 0.08, random.Random(4), negative=False)
    c = composite.compose(photos, (640, 360), 0.08, random.Random(5), negative=False)
    assert np.array_equal(a[0], b[0])
    assert a[1] == b[1]
    assert not np.array_equal(a[0], c[0])


def test_a_hard_negative_has_no_object_of_any_class() -> None:
    photos = [(_photo(), 0.10)]
    for seed in range(8):
        image, placed = composite.compose(photos, (640, 360), 0.1, random.Random(seed), True)
        assert placed == []
        assert image.shape == (360, 640, 3)


def test_boxes_lie_in_the_frame_and_have_their_class_size_at_the_gsd() -> None:
    photos = [(_photo(), 0.10)]
    gsd = 0.05
    seen = set()
    for seed in range(12):
        _, placed = composite.compose(photos, (1280, 720), gsd, random.Random(seed), False)
        for p in placed:
            x0, y0, x1, y1 = p.box_xyxy
            assert 0 <= x0 < x1 <= 1280
            assert 0 <= y0 < y1 <= 720
            seen.add(p.label)
            if x0 > 0 and y0 > 0 and x1 < 1280 and y1 < 720:  # whole, not cut by an edge
                kinds = [k for k, label in composite.LABEL.items() if label == p.label]
                longest = max(composite.SIZES_M[k][0][1] for k in kinds)
                widest = max(composite.SIZES_M[k][1][1] for k in kinds)
                shortest = min(composite.SIZES_M[k][0][0] for k in kinds)
                # A rotated footprint's box: no larger than its diagonal, no smaller than
                # the length's projection at 45°.
                assert max(x1 - x0, y1 - y0) <= math.hypot(longest, widest) / gsd + 2
                assert math.hypot(x1 - x0, y1 - y0) >= shortest / gsd - 2
    assert {"car", "truck", "person"} <= seen


def test_the_background_keeps_the_photographs_scale() -> None:
    # A photograph of sine stripes 10 px apart at 0.1 m/px: 1 m apart on the ground,
    # so 20 px apart at 0.05 m/px whatever the rotation (along some direction).
    stripes = 128 + 100 * np.sin(2 * np.pi * np.arange(400) / 10.0)
    photo = np.repeat(np.tile(stripes, (400, 1))[..., None], 3, axis=2).astype(np.uint8)
    frame = composite.background(photo, 0.10, (200, 200), 0.05, random.Random(1))
    spectrum = np.abs(np.fft.fft2(frame[..., 0].astype(float) - frame[..., 0].mean()))
    fy, fx = np.unravel_index(int(np.argmax(spectrum)), spectrum.shape)
    cycles = math.hypot(min(fx, 200 - fx), min(fy, 200 - fy))
    assert 18.0 < 200 / cycles < 22.0


def test_in_town_no_vehicle_stands_on_a_building(monkeypatch: Any) -> None:
    photos = [(_photo(), 0.10)]
    covered: List[np.ndarray] = []
    town = composite._town

    def recorded(*args: Any) -> List[np.ndarray]:
        covered[:] = town(*args)
        return covered

    monkeypatch.setattr(composite, "_town", recorded)
    placed_any = 0
    for seed in range(6):
        image, placed = composite.compose(
            photos, (1280, 720), 0.06, random.Random(seed), False, True
        )
        assert covered, "a town frame has buildings"
        for p in placed:
            x0, y0, x1, y1 = p.box_xyxy
            centre = ((x0 + x1) / 2, (y0 + y1) / 2)
            assert not composite._on(covered, centre, 0.0), (seed, p)
        placed_any += len(placed)
        # The roofs are drawn: under them the frame is not the one without a town.
        country, _ = composite.compose(photos, (1280, 720), 0.06, random.Random(seed), False, False)
        inside = np.zeros(image.shape[:2], np.uint8)
        cv2.fillPoly(inside, [np.round(covered[0]).astype(np.int32)], (1,))
        assert np.abs(image.astype(int) - country)[inside > 0].mean() > 10
    assert placed_any > 0
    # A town negative holds buildings and squares and still no object.
    for seed in range(4):
        _, placed = composite.compose(photos, (640, 360), 0.08, random.Random(seed), True, True)
        assert placed == []


def test_long_vehicles_have_their_real_lengths() -> None:
    gsd = 0.05
    canvas = composite.Canvas(np.zeros((400, 1400, 3), np.uint8))
    light = composite.Light((1.0, 0.0), 0.5)
    for kind, (low, high) in (("articulated", (17.5, 18.75)), ("tram", (24.0, 32.0))):
        for seed in range(5):
            placed = composite.draw_vehicle(
                canvas, kind, (700.0, 200.0), 0.0, gsd, light, random.Random(seed)
            )
            x0, _, x1, _ = placed.box_xyxy
            assert placed.label == "truck"
            assert low / gsd - 1 <= x1 - x0 <= high / gsd + 1
