"""tools/paper_tables: the service path over a test split, and the tables it writes."""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.config import default_config
from onboard.models import model_path
from tools import paper_tables
from tools.make_dataset import make


def test_the_bundled_experts_stand_in_for_their_variants(tmp_path: Path) -> None:
    assert paper_tables.model_file("bev", tmp_path) == model_path("bev")
    assert paper_tables.model_file("fpn", tmp_path) == model_path("baseline")
    with pytest.raises(SystemExit, match=r"fpn640: no checkpoint.pt"):
        paper_tables.model_file("fpn640", tmp_path)


def test_evaluation_and_the_tables(tmp_path: Path) -> None:
    make(tmp_path, 6, seed=4, oblique_fraction=0.0, splits=(0.0, 0.0, 1.0), progress=False)
    truth = paper_tables.load_split(tmp_path)
    config = default_config()
    result = paper_tables.evaluate_model(
        model_path("bev"), truth, tmp_path, truth["images"][:2], config
    )
    assert result["fps"] > 0
    assert set(result) >= {"AP50", "AP70", "mAP", "by_altitude", "ms_by_side", "parameters"}
    assert len(result["by_altitude"]) == 5
    # Every table is filled from the results of its variants.
    results = {
        "main_nadir": dict.fromkeys(("fpn640", "fpn", "fpn_adaptive", "bev"), result),
        "main_oblique": dict.fromkeys(("fpn640", "fpn"), result),
        "shift_nadir": dict.fromkeys(("fpn", "shift_fpn", "bev", "shift_bev"), result),
    }
    counts = {"main_nadir": 2, "main_oblique": 0, "shift_nadir": 2}
    text = paper_tables.render(results, counts)
    for heading in ("## Table I", "## Table V", "## Table VI", "AP50 by altitude", "by class"):
        assert heading in text
    assert "| 1.00× |" in text  # the baseline against itself
