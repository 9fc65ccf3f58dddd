"""Small ONNX models built here, run for real by onnxruntime in the tests.

Each outputs fixed candidates (a constant) added to 0 × the input's mean, so
that the graph depends on its input and onnxruntime runs it whole.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Optional, Sequence, Union

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def constant_detector(
    path: Path,
    candidates: Union[np.ndarray, Dict[str, np.ndarray]],
    input_hw: Sequence[Union[int, str]] = ("h", "w"),
    metadata: Optional[Dict[str, str]] = None,
) -> Path:
    """A model whose output is ``candidates`` (any layout's array), whatever the image.

    A dict gives several outputs, by name, in its order.
    """
    named = candidates if isinstance(candidates, dict) else {"output": candidates}
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, *input_hw])
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["mean"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
    ]
    outputs, constants = [], [numpy_helper.from_array(np.zeros(1, np.float32), name="zero")]
    for name, array in named.items():
        outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(array.shape)))
        constants.append(numpy_helper.from_array(array.astype(np.float32), name=f"{name}_value"))
        nodes.append(helper.make_node("Add", [f"{name}_value", "nothing"], [name]))
    graph = helper.make_graph(nodes, "constant_detector", [images], outputs, constants)
    return saved(graph, path, metadata)


def saved(graph: onnx.GraphProto, path: Path, metadata: Optional[Dict[str, str]]) -> Path:
    """``graph`` as a checked opset-13 model at ``path``, with ``metadata``."""
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8  # readable by onnxruntime 1.19 (the Jetson's) and newer
    for key, value in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def yolov8_candidates(
    boxes_cxcywh: Sequence[Sequence[float]], scores: Sequence[Sequence[float]]
) -> np.ndarray:
    rows = [list(b) + list(s) for b, s in zip(boxes_cxcywh, scores)]
    return np.array(rows, dtype=np.float64).T[None]  # [1, 4 + nc, N]


def onboard_metadata(layout: str, classes: Sequence[str]) -> Dict[str, str]:
    return {
        "onboard.layout": layout,
        "onboard.classes": json.dumps(list(classes)),
        "onboard.name": "test-model",
    }


def hanging_detector(
    path: Path, candidates: np.ndarray, metadata: Optional[Dict[str, str]] = None
) -> Path:
    """A model that outputs ``candidates`` at once for noise (the warm-up's) or a flat
    image, and never, in practice, for a natural one: an ONNX Loop of 10¹² × max(0,
    spread − 6 × mean |horizontal neighbour difference|) iterations, run by onnxruntime's
    own loop. Uniform noise has neighbours a third of its spread apart (no iterations); a
    photograph's are close (hours). A detector that hangs for real.
    """
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, "h", "w"])
    body = helper.make_graph(
        [
            helper.make_node("Identity", ["cond_in"], ["cond_out"]),
            helper.make_node("Add", ["count_in", "one"], ["count_out"]),
        ],
        "spin",
        [
            helper.make_tensor_value_info("i", TensorProto.INT64, []),
            helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
            helper.make_tensor_value_info("count_in", TensorProto.FLOAT, [1]),
        ],
        [
            helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
            helper.make_tensor_value_info("count_out", TensorProto.FLOAT, [1]),
        ],
        [numpy_helper.from_array(np.ones(1, np.float32), name="one")],
    )
    nodes = [
        helper.make_node("ReduceMax", ["images"], ["high"], keepdims=0),
        helper.make_node("ReduceMin", ["images"], ["low"], keepdims=0),
        helper.make_node("Sub", ["high", "low"], ["spread"]),
        helper.make_node("Slice", ["images", "from_1", "to_end", "axis_w"], ["right"]),
        helper.make_node("Slice", ["images", "from_0", "to_last", "axis_w"], ["left"]),
        helper.make_node("Sub", ["right", "left"], ["dx"]),
        helper.make_node("Abs", ["dx"], ["adx"]),
        helper.make_node("ReduceMean", ["adx"], ["roughness"], keepdims=0),
        helper.make_node("Mul", ["roughness", "six"], ["noise_floor"]),
        helper.make_node("Sub", ["spread", "noise_floor"], ["smooth"]),
        helper.make_node("Relu", ["smooth"], ["structure"]),
        helper.make_node("Mul", ["structure", "many"], ["trips_f"]),
        helper.make_node("Cast", ["trips_f"], ["trips"], to=TensorProto.INT64),
        helper.make_node("Loop", ["trips", "true", "start"], ["count"], body=body),
        helper.make_node("Mul", ["count", "zero"], ["nothing"]),
        helper.make_node("Add", ["output_value", "nothing"], ["output"]),
    ]
    constants = [
        numpy_helper.from_array(np.array(1e12, np.float32), name="many"),
        numpy_helper.from_array(np.array(6.0, np.float32), name="six"),
        numpy_helper.from_array(np.array([1], np.int64), name="from_1"),
        numpy_helper.from_array(np.array([0], np.int64), name="from_0"),
        numpy_helper.from_array(np.array([2**62], np.int64), name="to_end"),
        numpy_helper.from_array(np.array([-1], np.int64), name="to_last"),
        numpy_helper.from_array(np.array([3], np.int64), name="axis_w"),
        numpy_helper.from_array(np.array(True), name="true"),
        numpy_helper.from_array(np.zeros(1, np.float32), name="start"),
        numpy_helper.from_array(np.zeros(1, np.float32), name="zero"),
        numpy_helper.from_array(candidates.astype(np.float32), name="output_value"),
    ]
    output = helper.make_tensor_value_info("output", TensorProto.FLOAT, list(candidates.shape))
    graph = helper.make_graph(nodes, "hanging_detector", [images], [output], constants)
    return saved(graph, path, metadata)
