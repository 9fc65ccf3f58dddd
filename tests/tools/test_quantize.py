"""tools/quantize: the graph made quantizable without changing it, and a real INT8 model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx", reason="the dev extra's onnx rewrites the graph")
ort = pytest.importorskip("onnxruntime")

from onnx import ModelProto, TensorProto, helper, numpy_helper  # noqa: E402

from onboard.config import default_config  # noqa: E402
from onboard.models import model_path  # noqa: E402
from onboard.pipeline import open_detector  # noqa: E402
from tools import quantize  # noqa: E402
from tools.make_dataset import make  # noqa: E402


def _run(model: ModelProto, tensor: np.ndarray) -> list:
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return session.run(None, {"images": tensor})


def test_the_rewritten_float_graph_computes_the_same_outputs() -> None:
    model = onnx.load(str(model_path("bev")))
    source = model.SerializeToString()
    assert quantize.fold_weight_casts(model) > 0
    assert quantize.constant_same_padding(model) == 3  # the backbone's stride-2 convolutions
    assert not [n for n in model.graph.node if n.op_type in ("Pad", "Cast", "Shape")]
    original = onnx.load_from_string(source)
    rng = np.random.default_rng(1)
    for height, width in ((144, 256), (216, 384)):  # multiples of the stride, as planned
        tensor = rng.random((1, 3, height, width), dtype=np.float32)
        for a, b in zip(_run(original, tensor), _run(model, tensor)):
            np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-4)


def _pad_conv(mode: str) -> ModelProto:
    weight = numpy_helper.from_array(np.ones((1, 1, 3, 3), dtype=np.float32), "w")
    pads = numpy_helper.from_array(np.array([0, 0, 0, 0, 0, 0, 1, 1], dtype=np.int64), "p")
    nodes = [
        helper.make_node("Pad", ["images", "p"], ["padded"], mode=mode),
        helper.make_node("Conv", ["padded", "w"], ["out"], kernel_shape=[3, 3], strides=[2, 2]),
    ]
    graph = helper.make_graph(
        nodes,
        "g",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 1, 8, 8])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, None)],
        [weight, pads],
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def test_only_a_zero_constant_pad_is_folded_into_its_convolution() -> None:
    model = _pad_conv("constant")
    tensor = np.random.default_rng(2).random((1, 1, 8, 8), dtype=np.float32)
    before = _run(model, tensor)[0]
    assert quantize.constant_same_padding(model) == 1
    conv = model.graph.node[0]
    assert conv.op_type == "Conv"
    assert list(conv.attribute[-1].ints) == [0, 0, 1, 1]
    np.testing.assert_allclose(_run(model, tensor)[0], before, atol=1e-6)
    with pytest.raises(quantize.QuantizeError, match=r"mode b?'reflect', not constant"):
        quantize.constant_same_padding(_pad_conv("reflect"))


def test_a_real_int8_model_from_training_frames(tmp_path: Path) -> None:
    dataset = tmp_path / "ds"
    make(dataset, 8, seed=5, frame_wh=(320, 180), oblique_fraction=0.0, progress=False)
    out = tmp_path / "bev.int8.onnx"
    args = ["--expert", "bev", "--dataset", str(dataset), "--out", str(out), "--frames", "4"]
    assert quantize.main(args) == 0
    detector = open_detector(out, default_config().detector)
    assert detector.spec.metadata["onboard.precision"] == "int8"
    calibration = json.loads(detector.spec.metadata["onboard.calibration"])
    assert calibration["split"] == "train"
    assert 1 <= calibration["frames"] <= 4
    assert detector.spec.strides == (8,)
    assert detector.spec.reference is not None
    assert not (tmp_path / "bev.int8.float.onnx").exists()


def test_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert quantize.main(["--expert", "bev", "--dataset", str(tmp_path), "--frames", "0"]) == 2
    assert "--frames must be >= 1" in capsys.readouterr().err
    args = ["--expert", "bev", "--dataset", str(tmp_path), "--out", str(tmp_path / "x.onnx")]
    assert quantize.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("quantize: ")
    assert "train.json" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "x.float.onnx").exists()  # the rewritten float graph, removed
