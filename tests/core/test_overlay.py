"""What the operator's video draws: the frame fitted into the stream with its aspect kept,
each box where its detection is, inside the picture, in its class's colour with class,
score and track, and a heads-up line that says "?" for what is not known."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.core import overlay as ov
from onboard.core.foxglove import PALETTE


def test_a_frame_of_the_streams_aspect_fills_it() -> None:
    placement = ov.fit((1920, 1080), (1280, 720))
    assert placement.size_wh == (1280, 720)
    assert placement.offset_xy == (0, 0)
    assert placement.point(960, 540) == (640, 360)


def test_a_frame_of_another_aspect_is_centred_between_bars() -> None:
    placement = ov.fit((4000, 3000), (1280, 720))  # 4:3 into 16:9: bars left and right
    assert placement.size_wh == (960, 720)
    assert placement.offset_xy == (160, 0)
    assert placement.point(0, 0) == (160, 0)
    assert placement.point(4000, 3000) == (1120, 720)


@given(st.integers(1, 10_000), st.integers(1, 10_000), st.integers(2, 4000), st.integers(2, 4000))
def test_the_fitted_frame_never_leaves_the_picture(fw: int, fh: int, ow: int, oh: int) -> None:
    placement = ov.fit((fw, fh), (ow, oh))
    (w, h), (x, y) = placement.size_wh, placement.offset_xy
    assert 1 <= w <= ow
    assert 1 <= h <= oh
    assert x >= 0
    assert y >= 0
    assert x + w <= ow
    assert y + h <= oh
    # The aspect kept: each side the frame's times one scale, to a pixel, and one side fills.
    assert abs(w - fw * placement.scale) <= 1
    assert abs(h - fh * placement.scale) <= 1
    assert w == ow or h == oh


def test_an_empty_size_is_refused() -> None:
    for frame, output in (((0, 10), (10, 10)), ((10, 10), (10, 0))):
        with pytest.raises(ValueError, match="cannot fit"):
            ov.fit(frame, output)


def test_boxes_are_placed_clamped_coloured_and_labelled() -> None:
    placement = ov.fit((1920, 1080), (1280, 720))
    drawn = ov.overlay(
        placement,
        [[300, 150, 600, 450], [-50, 1000, 2500, 1200], [float("nan"), 0, 10, 10]],
        ["car 0.91 #4", "person 0.55", "lost"],
        [0, 3, 1],
        "hud",
    )
    assert [b.label for b in drawn.boxes] == ["car 0.91 #4", "person 0.55"]
    first, second = drawn.boxes
    assert (first.top_left, first.bottom_right) == ((200, 100), (400, 300))
    assert (second.top_left, second.bottom_right) == ((0, 667), (1279, 719))
    r, g, b, _ = PALETTE[3]
    assert second.colour_bgr == (round(b * 255), round(g * 255), round(r * 255))
    assert ov.class_colour(0) == ov.class_colour(len(PALETTE))
    assert drawn.hud == "hud"


def test_labels_and_the_heads_up_line_say_what_is_known_and_nothing_else() -> None:
    assert ov.box_label("car", 0.914, 12) == "car 0.91 #12"
    assert ov.box_label("car", 0.914, None) == "car 0.91"
    line = ov.hud_line(17, "bev", 64.25, 3.4, 5)
    assert line == "#17  bev  AGL 64.2 m  off-nadir 3 deg  5 found"
    unknown = ov.hud_line(3, "baseline", None, math.nan, 0)
    assert unknown == "#3  baseline  AGL ?  off-nadir ?  0 found"
