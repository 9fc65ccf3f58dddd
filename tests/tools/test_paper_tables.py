"""tools/paper_tables: the service path over a test split, and the tables it writes."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from onboard.config import default_config
from onboard.models import model_path
from tools import paper_tables, real_imagery
from tools.make_dataset import make


def test_the_bundled_experts_stand_in_for_their_variants(tmp_path: Path) -> None:
    assert paper_tables.model_file("bev", tmp_path) == model_path("bev")
    assert paper_tables.model_file("fpn", tmp_path) == model_path("baseline")
    with pytest.raises(SystemExit, match=r"fpn640: no checkpoint.pt"):
        paper_tables.model_file("fpn640", tmp_path)


def test_evaluation_and_the_tables(tmp_path: Path) -> None:
    make(
        tmp_path,
        6,
        seed=4,
        oblique_fraction=0.0,
        splits=(0.0, 0.0, 1.0),
        progress=False,
    )
    truth = paper_tables.load_split(tmp_path)
    config = default_config()
    result = paper_tables.evaluate_model(
        model_path("bev"), truth, tmp_path, truth["images"][:2], config
    )
    assert result["fps"] > 0
    assert set(result) >= {
        *("AP50", "AP70", "mAP", "by_altitude", "ms_by_side", "parameters", "vehicles")
    }
    assert set(result["vehicles"]["AP50_by_size"]) == set(paper_tables.SIZE_LABELS)
    assert len(result["by_altitude"]) == 5
    # Every table is filled from the results of its variants.
    results = {
        subset: dict.fromkeys(names, result) for subset, names in paper_tables.SUBSETS.items()
    }
    negative = {"megapixels": 4.0, "false_vehicles": 2, "false_vehicles_per_mp": 0.5}
    negatives = dict.fromkeys(paper_tables.NEGATIVE_ROWS, negative)
    counts = {"nadir": 2, "oblique": 0, "real": 0}
    text = paper_tables.render(results, negatives, counts)
    for heading in (
        "## Table I",
        "## Table V",
        "## Table VI",
        "## The reference area R",
        "The controls (synthetic world): the adaptive net trained on a random sample",
        "The controls (real ground)",
        "## Real ground",
        "## False vehicles on real vehicle-free imagery",
        "AP50 by altitude",
        "by class",
        "| AP50 any vehicle | 0–16 px | 16–32 px | 32–96 px | ≥ 96 px |",
        "Seed 2 of both rows below 25 % (synthetic world): baseline",
    ):
        assert heading in text
    assert "| 1.00× |" in text  # the baseline against itself
    # The budget every row had is stated once, from the constants the rows are trained with.
    assert f"{paper_tables.BUDGET_ITERATIONS} iterations" in text
    assert "| 4.00 | 2 | 0.50 |" in text


def test_every_row_has_the_same_budget() -> None:
    budget = paper_tables.budget_args()
    assert budget[budget.index("--iterations") + 1] == str(paper_tables.BUDGET_ITERATIONS)
    for name, variant in paper_tables.VARIANTS.items():
        # A recipe says what is trained, never how long: the budget is the table's.
        assert not {"--iterations", "--max-minutes", "--threads"} & set(variant.train_args), name
        # Every row samples its images the same way: rare classes repeated (Table VI's trucks).
        args = list(variant.train_args)
        assert args[args.index("--repeat-threshold") + 1] == "0.5", name
    rows = {n for names in paper_tables.SUBSETS.values() for n in names}
    assert rows | set(paper_tables.NEGATIVE_ROWS) <= set(paper_tables.VARIANTS)


def test_subsets_split_synthetic_nadir_real_ground_and_oblique() -> None:
    truth = {
        "images": [
            {"id": 1, "off_nadir_deg": 1.0},
            {"id": 2, "off_nadir_deg": 1.0, "ground": "real"},
            {"id": 3, "off_nadir_deg": 40.0},
        ]
    }
    picked = {
        s: [i["id"] for i in paper_tables.subset_images(truth, s)] for s in paper_tables.SUBSETS
    }
    assert picked == {"nadir": [1], "real": [2], "oblique": [3]}


def test_the_page_trains_only_its_own_rows() -> None:
    page = paper_tables.page_rows()
    shown = {n for names in paper_tables.SUBSETS.values() for n in names}
    assert set(page) == shown | set(paper_tables.NEGATIVE_ROWS)
    # Both nets' second seed below 25 % of the altitudes (Table VI's spread) are on it.
    assert {"bev_low25_seed2", "fpn_low25_seed2"} <= set(page)
    assert list(page) == [n for n in paper_tables.VARIANTS if n in page]


def test_rows_print_ap_by_altitude_and_class_and_false_vehicles(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    make(tmp_path, 4, seed=5, oblique_fraction=0.0, splits=(0.0, 0.0, 1.0), progress=False)
    out = tmp_path / "rows.json"
    runs = tmp_path / "runs"
    args = ["--dataset", str(tmp_path), "--runs", str(runs), "--rows", "bev", "--json", str(out)]
    assert paper_tables.main(args) == 0
    printed = capsys.readouterr().out
    assert "| AP50 car / van / truck / person |" in printed
    assert "| bev (" in printed
    figures = json.loads(out.read_text())
    # The dataset's 4 frames are all synthetic: the real-ground subset has none, and its
    # FPS is no number, not a mean of nothing.
    assert math.isnan(figures["bev"]["real"]["fps"])
    real = [r.split("|") for r in printed.splitlines() if "| real |" in r]
    assert [cells[5].strip() for cells in real] == ["—"], printed  # row, subset, AP50, AP70, FPS
    if real_imagery.available("test"):
        # No photographs (deepforest is installed for Python >= 3.10 only): said, not a crash.
        assert "paper_tables: no false vehicles measured: deepforest is not installed" in printed
        assert set(figures["bev"]) == {"nadir", "real"}
        return
    negatives = figures["bev"]["negatives"]
    assert negatives["megapixels"] > 1.0
    assert f"bev: {negatives['false_vehicles_per_mp']:.2f} false vehicles per megapixel" in printed
    assert set(figures["bev"]) == {"nadir", "real", "negatives"}
