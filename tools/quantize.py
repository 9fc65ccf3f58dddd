"""INT8 experts: a bundled float model made static-INT8 (ONNX Runtime's QDQ format).

    python3 tools/dev.py tool quantize --expert bev --dataset data/synth
        [--model onboard/models/bev.onnx] [--out onboard/models/bev.int8.onnx]
        [--frames 96]

Three steps, each checked:

1. **The graph made quantizable.** The float16 weights and their casts become
   float32 weights (the quantizer reads weights only as initializers), and the
   TensorFlow-"same" padding of the backbone's stride-2 convolutions, a
   ``Pad`` fed by a chain of ``Shape``/``Ceil``/``Sub`` nodes, becomes the
   convolution's own constant ``pads`` (:func:`constant_same_padding`). That
   holds for inputs whose side is a multiple of the network's largest stride,
   which is every input the service makes (the resize plan rounds to it, the
   baseline's 1280 × 736 is one); a computed ``Pad`` keeps the convolution out
   of the quantizer's reach (it measured 1.05× without this step). The result
   is checked against the float model on calibration inputs: the same outputs.
2. **Calibration** on frames of the *training* split of a dataset made by
   ``make_dataset`` (the rendered world and the real ground of the training
   photographs; never the evaluation photographs, never ``../shared``), each
   prepared as the service prepares it for that expert (``frame_plan``: the
   BEV expert's adaptive plan from the frame's altitude, the baseline's
   letterbox).
3. **Quantization**: ``onnxruntime.quantization.quantize_static``, QDQ format,
   weights signed INT8 per output channel in 7 bits (``reduce_range``),
   activations unsigned INT8 per tensor; the ``onboard.*`` metadata copied,
   with ``onboard.precision`` and ``onboard.calibration`` (the frames, the
   dataset's SHA-256, the method). Why 7 bits: x86 CPUs without VNNI (AVX2,
   this machine's) multiply u8 × s8 pairs into 16-bit sums that saturate at
   full range; measured on the real nadir photographs, 8-bit weights lost 0.04
   of the vehicle recall and 6.7 AP50, 7-bit ones nothing and 2.4.
   Histogram calibration (percentile, entropy) needs one input shape and the
   BEV expert's vary, so the ranges are MinMax over the calibration frames.

The float model is untouched; the INT8 one is written beside it.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import sys
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence

import numpy as np
import onnx
from onnx import helper, numpy_helper

from onboard.config import Config, default_config
from onboard.models import model_path
from onboard.pipeline import Detector, frame_plan, open_detector
from tools.dataset_splits import recorded_camera


class QuantizeError(Exception):
    """A one-line reason why a model cannot be quantized as asked."""


def fold_weight_casts(model: onnx.ModelProto) -> int:
    """Float16 initializers read through a ``Cast`` to float become float32 initializers
    of the cast's output name; returns how many were folded."""
    graph = model.graph
    initializers = {i.name: i for i in graph.initializer}
    folded = 0
    for node in list(graph.node):
        if node.op_type != "Cast" or node.input[0] not in initializers:
            continue
        to = next(a.i for a in node.attribute if a.name == "to")
        if to != onnx.TensorProto.FLOAT:
            continue
        values = numpy_helper.to_array(initializers[node.input[0]]).astype(np.float32)
        graph.initializer.append(numpy_helper.from_array(values, node.output[0]))
        initializers[node.output[0]] = graph.initializer[-1]
        graph.node.remove(node)
        folded += 1
    # The baseline's head, shared by its levels, reads some weights through
    # Identity nodes: its convolutions are given the initializers themselves.
    for node in [n for n in graph.node if n.op_type == "Identity" and n.input[0] in initializers]:
        for user in graph.node:
            for k, name in enumerate(user.input):
                if name == node.output[0]:
                    user.input[k] = node.input[0]
        for output in graph.output:
            if output.name == node.output[0]:
                raise QuantizeError(f"Identity {node.name}: an initializer as a graph output")
        graph.node.remove(node)
    prune(model)
    return folded


def _attribute(node: onnx.NodeProto, name: str, default: Any) -> Any:
    for attribute in node.attribute:
        if attribute.name == name:
            return helper.get_attribute_value(attribute)
    return default


def constant_same_padding(model: onnx.ModelProto) -> int:
    """Each computed ``Pad`` feeding one ``Conv`` alone becomes that convolution's constant
    ``pads``: TensorFlow's "same" padding for an input whose side is a multiple of the
    stride (total ``(k − 1)·d + 1 − s``, the smaller half first). Returns how many.

    Raises :class:`QuantizeError` for a ``Pad`` that is not a zero constant pad of the
    spatial axes only, the kind this rewriting would change."""
    graph = model.graph
    consumers: Dict[str, List[onnx.NodeProto]] = {}
    for node in graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    rewritten = 0
    for pad in [n for n in graph.node if n.op_type == "Pad"]:
        users = consumers.get(pad.output[0], [])
        if len(users) != 1 or users[0].op_type != "Conv":
            continue
        conv = users[0]
        mode = _attribute(pad, "mode", b"constant")
        if mode not in (b"constant", "constant"):
            raise QuantizeError(f"Pad {pad.name}: mode {mode!r}, not constant")
        if len(pad.input) > 2 and pad.input[2]:
            value = _constant(model, pad.input[2])
            if value is None or np.any(value != 0):
                raise QuantizeError(f"Pad {pad.name}: a pad value other than 0")
        if any(_attribute(conv, "pads", [0, 0, 0, 0])):
            raise QuantizeError(f"Conv {conv.name}: padded twice")
        kernel = _attribute(conv, "kernel_shape", None)
        strides = _attribute(conv, "strides", [1, 1])
        dilations = _attribute(conv, "dilations", [1, 1])
        if kernel is None:
            raise QuantizeError(f"Conv {conv.name}: no kernel_shape")
        begins, ends = [], []
        for k, s, d in zip(kernel, strides, dilations):
            total = max((k - 1) * d + 1 - s, 0)
            begins.append(total // 2)
            ends.append(total - total // 2)
        conv.input[0] = pad.input[0]
        for attribute in [a for a in conv.attribute if a.name == "pads"]:
            conv.attribute.remove(attribute)
        conv.attribute.append(helper.make_attribute("pads", [*begins, *ends]))
        graph.node.remove(pad)
        rewritten += 1
    prune(model)
    return rewritten


def _constant(model: onnx.ModelProto, name: str) -> Optional[np.ndarray]:
    for initializer in model.graph.initializer:
        if initializer.name == name:
            return numpy_helper.to_array(initializer)
    for node in model.graph.node:
        if node.op_type == "Constant" and node.output[0] == name:
            return numpy_helper.to_array(_attribute(node, "value", None))
    return None


def prune(model: onnx.ModelProto) -> None:
    """Remove the nodes and initializers no graph output depends on."""
    graph = model.graph
    needed = {o.name for o in graph.output}
    kept: List[onnx.NodeProto] = []
    for node in reversed(list(graph.node)):
        if any(o in needed for o in node.output):
            kept.append(node)
            needed.update(i for i in node.input if i)
    del graph.node[:]
    graph.node.extend(reversed(kept))
    unused = [i for i in graph.initializer if i.name not in needed]
    for initializer in unused:
        graph.initializer.remove(initializer)


def calibration_inputs(
    detector: Detector, dataset: Path, frames: int, config: Config, seed: int = 0
) -> Iterator[np.ndarray]:
    """Model inputs of ``frames`` training-split frames, spread over the split by a seeded
    draw, prepared as the service prepares them for ``detector`` (nadir frames with an
    altitude only, for an adaptive model)."""
    import cv2  # lazy: the tool's other steps need no OpenCV

    truth = json.loads((dataset / "train.json").read_text())
    adaptive = detector.spec.fixed_input_wh is None
    images = [
        i
        for i in truth["images"]
        if not adaptive or (i.get("off_nadir_deg", 0.0) <= 15.0 and i.get("altitude_agl_m"))
    ]
    if not images:
        raise QuantizeError(f"{dataset}/train.json: no training frame for this expert")
    order = np.random.default_rng(seed).permutation(len(images))[:frames]
    for k in sorted(order):
        image = images[int(k)]
        frame = cv2.imread(str(dataset / image["file_name"]), cv2.IMREAD_COLOR)
        if frame is None:
            raise QuantizeError(f"{dataset / image['file_name']}: not a readable image")
        wh = (int(frame.shape[1]), int(frame.shape[0]))
        seen_by = dataclasses.replace(config, camera=recorded_camera(config.camera, image))
        plan = frame_plan(detector, wh, image.get("altitude_agl_m"), seen_by)
        yield np.array(detector.prepare(frame, plan))


def quantize(args: argparse.Namespace) -> Dict[str, Any]:
    """Write the INT8 model; returns what was done and measured."""
    from onnxruntime.quantization import (  # lazy: only this tool quantizes
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    source = Path(args.model) if args.model else model_path(args.expert)
    out = Path(args.out) if args.out else source.with_suffix(".int8.onnx")
    config = default_config()
    model = onnx.load(str(source))
    folded = fold_weight_casts(model)
    padded = constant_same_padding(model)
    float_path = out.with_suffix(".float.onnx")
    onnx.save(model, str(float_path))
    try:
        detector = open_detector(str(source), config.detector)
        inputs = list(calibration_inputs(detector, args.dataset, args.frames, config, args.seed))
        check_rewritten(source, float_path, inputs[:4])

        class Reader(CalibrationDataReader):
            def __init__(self) -> None:
                self.items = iter(inputs)

            def get_next(self) -> Optional[Dict[str, np.ndarray]]:
                item = next(self.items, None)
                return None if item is None else {"images": item}

        # The quantizer's advice to pre-process (shape inference and fusions) is logged
        # at WARNING; the rewriting above is that pre-processing, checked.
        logging.getLogger().setLevel(logging.ERROR)
        quantize_static(
            str(float_path),
            str(out),
            Reader(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            reduce_range=True,
        )
    finally:
        float_path.unlink(missing_ok=True)
    quantized = onnx.load(str(out))
    # The activations' Clip folded into the quantized ranges leave their bounds behind.
    prune(quantized)
    del quantized.metadata_props[:]
    calibration = {
        "frames": len(inputs),
        "split": "train",
        "dataset_sha256": hashlib.sha256((args.dataset / "train.json").read_bytes()).hexdigest(),
        "method": "minmax",
        "weights": "int8 per channel, 7-bit range",
        "seed": args.seed,
    }
    for entry in model.metadata_props:
        quantized.metadata_props.add(key=entry.key, value=entry.value)
    quantized.metadata_props.add(key="onboard.precision", value="int8")
    quantized.metadata_props.add(key="onboard.calibration", value=json.dumps(calibration))
    onnx.save(quantized, str(out))
    size_mb = out.stat().st_size / 1e6
    print(
        f"quantize: wrote {out} ({size_mb:.2f} MB; {folded} weight casts folded, {padded} "
        f"computed pads made constant; calibrated on {len(inputs)} training frames)"
    )
    return {"path": str(out), "folded": folded, "padded": padded, **calibration}


def check_rewritten(source: Path, rewritten: Path, inputs: Sequence[np.ndarray]) -> None:
    """The rewritten float graph gives the source's outputs on ``inputs``, or this raises."""
    import onnxruntime as ort  # lazy: as in quantize

    a = ort.InferenceSession(str(source), providers=["CPUExecutionProvider"])
    b = ort.InferenceSession(str(rewritten), providers=["CPUExecutionProvider"])
    for tensor in inputs:
        for x, y in zip(a.run(None, {"images": tensor}), b.run(None, {"images": tensor})):
            if not np.allclose(x, y, atol=1e-4, rtol=1e-4):
                raise QuantizeError(
                    f"{rewritten}: the rewritten graph differs from {source} by "
                    f"{float(np.abs(x - y).max()):.2e} on an input of {tensor.shape}"
                )


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="quantize", description=__doc__.split("\n")[0])
    parser.add_argument("--expert", choices=("bev", "baseline"), required=True)
    parser.add_argument("--dataset", type=Path, required=True, help="made by make_dataset")
    parser.add_argument("--model", help="the float model (default: the bundled expert)")
    parser.add_argument("--out", help="default: beside the model, .int8.onnx")
    parser.add_argument("--frames", type=int, default=96, help="calibration frames")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.frames < 1:
        print("quantize: --frames must be >= 1", file=sys.stderr)
        return 2
    try:
        quantize(args)
    except (QuantizeError, OSError, ValueError) as error:
        print(f"quantize: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
