"""GSD tiles for fixed-input models (pure): coverage, overlap, padding, the tile clamp, and
boxes back to the frame."""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.resize import (
    cut_by_tile_edge,
    plan_tiles_for_altitude,
    plan_tiles_for_scale,
    reference_length_px,
    tile_boxes_to_native,
)

CONFIG = default_config()
FRAME = (1280, 720)
TILE = (320, 320)


def reference_px(plan: object) -> float:
    return reference_length_px(plan, CONFIG.adaptive.reference_length_m)  # type: ignore[arg-type]


@given(
    altitude=st.floats(5.0, 150.0),
    tile=st.sampled_from([(320, 320), (416, 416), (640, 384)]),
)
def test_tiles_cover_the_resized_frame_overlapping_by_the_reference_object(
    altitude: float, tile: Tuple[int, int]
) -> None:
    plan = plan_tiles_for_altitude(FRAME, altitude, CONFIG.camera, CONFIG.adaptive, tile, 64)
    width, height = plan.resized_wh
    assert plan.input_wh == tile
    if not plan.tiles:
        assert width <= tile[0]
        assert height <= tile[1]
        return
    xs = sorted({x for x, _ in plan.tiles})
    ys = sorted({y for _, y in plan.tiles})
    assert len(plan.tiles) == len(xs) * len(ys)
    for starts, side, size in ((xs, tile[0], width), (ys, tile[1], height)):
        assert starts[0] == 0
        assert starts[-1] + side == size or (len(starts) == 1 and size <= side)
        overlap = min(math.ceil(reference_px(plan)), min(tile) // 2)
        for a, b in zip(starts, starts[1:]):
            assert a + side - b >= overlap  # every reference object lies whole in a tile


def test_a_frame_that_fits_one_tile_is_padded_and_the_scale_is_the_target() -> None:
    plan = plan_tiles_for_altitude(FRAME, 20.0, CONFIG.camera, CONFIG.adaptive, TILE, 16)
    assert plan.tiles == ()
    assert plan.model_runs == 1
    assert plan.clamp is None
    assert reference_px(plan) == pytest.approx(33.5, abs=0.1)
    assert plan.pad_wh == (320 - plan.resized_wh[0], 320 - plan.resized_wh[1])


def test_the_tile_count_is_bounded_and_the_clamp_recorded() -> None:
    free = plan_tiles_for_altitude(FRAME, 120.0, CONFIG.camera, CONFIG.adaptive, TILE, 64)
    bounded = plan_tiles_for_altitude(FRAME, 120.0, CONFIG.camera, CONFIG.adaptive, TILE, 4)
    assert len(free.tiles) > 4
    assert 1 <= bounded.model_runs <= 4
    assert bounded.clamp == "max_tiles"
    assert bounded.scale < free.scale
    assert reference_px(bounded) < reference_px(free)


def test_boxes_go_back_to_the_frame_from_their_tile() -> None:
    plan = plan_tiles_for_scale(FRAME, 0.8, CONFIG.adaptive, TILE, 16)
    origin = plan.tiles[1]
    in_tile = np.array([[10.0, 20.0, 50.0, 40.0]])
    native = tile_boxes_to_native(in_tile, plan, origin)
    scale_x, scale_y = plan.scale_xy
    expected = [
        (10 + origin[0]) / scale_x,
        (20 + origin[1]) / scale_y,
        (50 + origin[0]) / scale_x,
        (40 + origin[1]) / scale_y,
    ]
    np.testing.assert_allclose(native[0], expected)


def test_boxes_cut_by_an_inner_tile_edge_are_found_and_frame_edges_are_not() -> None:
    plan = plan_tiles_for_scale(FRAME, 0.8, CONFIG.adaptive, TILE, 16)
    first = plan.tiles[0]  # the top-left tile: its left and top edges are the frame's
    boxes = np.array(
        [
            [0.0, 0.0, 30.0, 30.0],  # at the frame's corner: whole
            [300.0, 100.0, 320.0, 130.0],  # at the tile's right edge, inside the frame: cut
            [100.0, 100.0, 140.0, 130.0],  # inside: whole
        ]
    )
    assert cut_by_tile_edge(boxes, plan, first).tolist() == [False, True, False]


@pytest.mark.parametrize("bad", [(0, 320), (320, -1)])
def test_tiles_must_be_positive(bad: Tuple[int, int]) -> None:
    with pytest.raises(ValueError, match="tiles must be positive"):
        plan_tiles_for_scale(FRAME, 0.5, CONFIG.adaptive, bad, 4)


def test_a_coarser_model_stride_rounds_the_policy_up() -> None:
    from onboard.core.resize import plan_for_altitude, policy_for_stride

    policy = policy_for_stride(CONFIG.adaptive, 32)
    assert policy.stride_px == 32
    assert all(b % 32 == 0 for b in policy.buckets_px)
    assert policy.buckets_px[-1] == policy.max_input_side_px
    assert policy_for_stride(CONFIG.adaptive, 4) == CONFIG.adaptive  # 8 is a multiple of 4
    for altitude in (12.0, 47.0, 93.0, 120.0):
        plan = plan_for_altitude(FRAME, altitude, CONFIG.camera, policy)
        assert plan.input_wh[0] % 32 == 0
        assert plan.input_wh[1] % 32 == 0


def test_centred_padding_round_trips_boxes() -> None:
    from onboard.core.resize import (
        boxes_input_to_native,
        boxes_native_to_input,
        centred,
        plan_letterbox,
    )

    plan = centred(plan_letterbox(FRAME, (640, 640)))
    assert plan.offset_xy == (0, 140)
    boxes = np.array([[100.0, 50.0, 300.0, 200.0]])
    np.testing.assert_allclose(
        boxes_input_to_native(boxes_native_to_input(boxes, plan), plan), boxes
    )
    assert boxes_native_to_input(boxes, plan)[0, 1] == pytest.approx(50 * 0.5 + 140)
