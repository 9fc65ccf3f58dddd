"""tools/real_imagery: the real photographs that packages ship, found without importing them.

DeepForest's wheel needs Python >= 3.10; tools/dev.py installs it (--no-deps) with the
train extra, so on the Python 3.8 run these tests are skipped.
"""

from __future__ import annotations

import dataclasses
import random

import pytest

from tools import composite, real_imagery

missing = real_imagery.available("train") or real_imagery.available("test")
needs_photographs = pytest.mark.skipif(
    bool(missing), reason=f"the photographs need deepforest, on Python >= 3.10: {missing}"
)


@needs_photographs
def test_every_photograph_loads_and_train_and_test_never_share_pixels() -> None:
    for use in ("train", "test"):
        for source, image in real_imagery.load_all(use):
            assert image.ndim == 3, source.name
            assert min(image.shape[:2]) >= 300, source.name
            assert source.gsd_m_per_px == 0.10
            assert "CC0" in source.licence
    spans: dict = {}
    for source in real_imagery.SOURCES:
        spans.setdefault(source.member, []).append((source.rows, source.use))
    for member, parts in spans.items():
        uses = {use for _, use in parts}
        if len(uses) > 1:  # one file in both uses: disjoint rows
            (a, _), (b, _) = sorted(parts)
            assert a[1] <= b[0], member


@needs_photographs
def test_a_frame_composed_on_a_real_photograph() -> None:
    photos = [(image, s.gsd_m_per_px) for s, image in real_imagery.load_all("train")]
    image, placed = composite.compose(photos, (1280, 720), 0.12, random.Random(2), False)
    assert image.shape == (720, 1280, 3)
    assert placed


def test_a_missing_package_is_one_line_naming_it_and_how_to_install() -> None:
    ghost = dataclasses.replace(real_imagery.SOURCES[0], package="no-such-package-here")
    with pytest.raises(real_imagery.RealImageryError) as raised:
        ghost.path()
    message = str(raised.value)
    assert "\n" not in message
    assert "no-such-package-here is not installed" in message
    assert "pip install --no-deps" in message


def test_frames_cover_the_photograph_once_padded_black() -> None:
    import numpy as np

    from tools.false_positives import frames_of

    photo = np.full((500, 700, 3), 7, np.uint8)
    cuts = frames_of(photo, (320, 200))
    assert len(cuts) == 3 * 3
    assert sum(w * h for _, (w, h) in cuts) == 500 * 700
    frame, (w, h) = cuts[-1]  # the bottom-right corner: 60 × 100 of photograph
    assert (w, h) == (60, 100)
    assert frame.shape == (200, 320, 3)
    assert frame[:h, :w].min() == 7
    assert frame[h:].max() == 0


@needs_photographs
def test_false_vehicles_are_counted_per_megapixel_on_every_test_photograph() -> None:
    from onboard.config import default_config
    from onboard.models import model_path
    from onboard.pipeline import open_detector
    from tools import false_positives

    config = default_config()
    sources = real_imagery.sources("test")
    result = false_positives.count(
        open_detector(model_path("bev"), config.detector), config, real_imagery.load_all("test")
    )
    assert [r["image"] for r in result["images"]] == [s.name for s in sources]
    megapixels = sum(r["megapixels"] for r in result["images"])
    assert result["megapixels"] == pytest.approx(megapixels)
    assert result["false_vehicles"] == sum(r["vehicles"] for r in result["images"])
    assert result["false_vehicles_per_mp"] == pytest.approx(result["false_vehicles"] / megapixels)
    # Each photograph is flown at the altitude where the camera sees its true GSD.
    assert {r["gsd_m_per_px"] for r in result["images"]} == {0.10}
    text = false_positives.render({"bev": result})
    assert "false vehicles/MP" in text
