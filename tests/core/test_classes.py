"""Class names from the model and the class map (pure)."""

from __future__ import annotations

import pytest

from onboard.core.classes import (
    COCO_CLASSES,
    COCO_MAP,
    default_map,
    map_classes,
    parse_labels,
    resolve_class_names,
)
from onboard.core.decode import unknown_threshold_class


def test_names_come_from_the_first_source_that_has_them() -> None:
    found, problem = resolve_class_names(
        [
            ("metadata onboard.classes", None),
            ("metadata names", ["a", "b"]),
            ("labels", ["x", "y"]),
        ],
        2,
    )
    assert problem is None
    assert found is not None
    assert (found.names, found.source, found.warning) == (("a", "b"), "metadata names", None)


def test_without_names_the_count_gives_placeholders_and_a_warning() -> None:
    found, problem = resolve_class_names([("metadata names", None)], 3)
    assert problem is None
    assert found is not None
    assert found.names == ("class_0", "class_1", "class_2")
    assert found.warning is not None
    assert "3 classes" in found.warning


@pytest.mark.parametrize(
    ("names", "count", "fragment"),
    [
        (["a", "b"], 80, "the model's output has 80 classes but labels names 2"),
        ([], 2, "labels lists no class names"),
        (None, None, "does not say how many"),
    ],
)
def test_names_that_cannot_serve_are_a_problem(names: object, count: object, fragment: str) -> None:
    found, problem = resolve_class_names([("labels", names)], count)  # type: ignore[list-item,arg-type]
    assert found is None
    assert problem is not None
    assert fragment in problem


def test_labels_files_skip_blank_lines_and_comments() -> None:
    assert parse_labels("# header\ncar\n\n  bus  # a comment\n") == ("car", "bus")


def test_a_coco_model_gets_the_coco_map_and_others_none() -> None:
    assert default_map(COCO_CLASSES) == COCO_MAP
    assert default_map(("car", "van")) == {}
    mapped, problem = map_classes(COCO_CLASSES, COCO_MAP, keep_unmapped=False)
    assert problem is None
    assert mapped[COCO_CLASSES.index("bus")] == "truck"
    assert mapped[COCO_CLASSES.index("dog")] is None
    kept, _ = map_classes(COCO_CLASSES, COCO_MAP, keep_unmapped=True)
    assert kept[COCO_CLASSES.index("dog")] == "dog"


def test_unknown_names_in_a_map_or_a_threshold_table_are_named() -> None:
    _, problem = map_classes(("car", "bus"), {"buss": "truck"}, True)
    assert problem == "class_map names 'buss', no class of the model (did you mean 'bus'?)"
    assert unknown_threshold_class((("car", 0.3),), ("car",)) is None
    problem = unknown_threshold_class((("persn", 0.3),), ("person", "car"))
    assert problem == "class_score_thresholds names 'persn', no class (did you mean 'person'?)"
