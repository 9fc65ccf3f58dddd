"""Export a ``tools/train.py`` checkpoint to ONNX with the metadata the runtime reads.

    python3 tools/dev.py tool export --checkpoint runs/train/bev/checkpoint.pt
        --out onboard/models/bev.onnx --name bev-adaptive [--version 1.0.0]
        [--opset 17] [--fp32-weights]

An adaptively resized model gets a dynamic input height and width (any
multiple of its stride); a fixed-size one keeps its training input size. One
output per feature level, ``stride8`` (, ``stride16``, ``stride32``), each
``[1, 4 + nc, H/s, W/s]`` (the ``onboard`` layout of
:mod:`onboard.core.boxes`). Weights are stored as float16 and cast to
float32 once, when onnxruntime loads the model (it folds the casts), so a
B0 with a pyramid fits in 10 MB and still computes in float32;
``--fp32-weights`` keeps them as they are.

``metadata_props``: ``onboard.name``, ``onboard.version``, ``onboard.layout``,
``onboard.classes``, ``onboard.strides``, ``onboard.input`` (channels, scale,
padding value), ``onboard.resize`` (adaptive or fixed), ``onboard.reference``
(the reference object, area and GSD an adaptive model was trained for),
``onboard.data`` (the training split's SHA-256 and size), ``onboard.training``
and ``onboard.evaluation`` (from ``train.json``). The export runs the ONNX
model against torch on one input and fails when they disagree.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any, Dict, List, Sequence

import numpy as np
import onnx
import torch
from onnx import TensorProto, helper, numpy_helper

from tools import nets

#: Agreement required between torch and onnxruntime on the check input: the
#: float16 storage of the weights moves logits by about 1e-2 in a deep net.
ABSOLUTE_TOLERANCE = 5e-2
RELATIVE_TOLERANCE = 1e-2


def metadata(record: Dict[str, Any], name: str, version: str) -> Dict[str, str]:
    """The ``metadata_props`` of a model from its training record."""
    training = dict(record["training"])
    training["parameters"] = record["parameters"]
    training["backbone"] = record.get("backbone", "b0")
    training["pretrained"] = record.get("pretrained")
    props = {
        "onboard.name": name,
        "onboard.version": version,
        "onboard.layout": "onboard",
        "onboard.classes": json.dumps(record["classes"]),
        "onboard.strides": json.dumps(record["strides"]),
        "onboard.input": json.dumps(record["input"]),
        "onboard.resize": record["resize"],
        "onboard.data": json.dumps(record["data"]),
        "onboard.training": json.dumps(training),
        "onboard.evaluation": json.dumps(record.get("evaluation", {})),
    }
    if record.get("reference"):
        props["onboard.reference"] = json.dumps(record["reference"])
    return props


def store_weights_fp16(model: onnx.ModelProto, min_elements: int = 64) -> int:
    """Float32 initializers → float16 plus a Cast back; returns the count converted."""
    graph = model.graph
    casts: List[onnx.NodeProto] = []
    kept: List[onnx.TensorProto] = []
    converted = 0
    for tensor in graph.initializer:
        if tensor.data_type != TensorProto.FLOAT or np.prod(tensor.dims) < min_elements:
            kept.append(tensor)
            continue
        half = numpy_helper.from_array(
            numpy_helper.to_array(tensor).astype(np.float16), tensor.name + "_fp16"
        )
        kept.append(half)
        casts.append(helper.make_node("Cast", [half.name], [tensor.name], to=TensorProto.FLOAT))
        converted += 1
    del graph.initializer[:]
    graph.initializer.extend(kept)
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(casts + nodes)
    return converted


def export(args: argparse.Namespace) -> Dict[str, Any]:
    checkpoint = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    record = checkpoint["record"]
    # Checkpoints from before the pretrained backbone carry no "backbone": B0.
    model = nets.build(record["net"], len(record["classes"]), record.get("backbone", "b0"))
    model.load_state_dict(checkpoint["state_dict"])
    model.eval()
    adaptive = record["resize"] == "adaptive"
    width, height = record["fixed_input_wh"] or (320, 192)
    example = torch.rand(1, 3, height, width)
    outputs = [f"stride{s}" for s in record["strides"]]
    dynamic = {"images": {2: "height", 3: "width"}} if adaptive else None
    if dynamic:
        dynamic.update({name: {2: f"{name}_rows", 3: f"{name}_cols"} for name in outputs})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of the dynamo one, which
        # needs onnxscript and gives nothing more for plain convolutional nets.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model,
            (example,),
            str(args.out),
            input_names=["images"],
            output_names=outputs,
            opset_version=args.opset,
            dynamic_axes=dynamic,
            dynamo=False,
        )
    onnx_model = onnx.load(str(args.out))
    if not args.fp32_weights:
        store_weights_fp16(onnx_model)
    for key, value in metadata(record, args.name, args.version).items():
        entry = onnx_model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx_model.producer_name = "onboard-detector tools/export.py"
    onnx.checker.check_model(onnx_model)
    onnx.save(onnx_model, str(args.out))

    import onnxruntime as ort

    session = ort.InferenceSession(str(args.out), providers=["CPUExecutionProvider"])
    check = torch.rand(1, 3, height + (64 if adaptive else 0), width)
    with torch.no_grad():
        expected = [t.numpy() for t in model(check)]
    got = session.run(None, {"images": check.numpy()})
    error = max(float(np.abs(e - g).max()) for e, g in zip(expected, got))
    scale = max(float(np.abs(e).max()) for e in expected)
    if error > ABSOLUTE_TOLERANCE + RELATIVE_TOLERANCE * scale:
        raise SystemExit(f"export: {args.out}: onnxruntime differs from torch by {error:.4f}")
    size_mb = args.out.stat().st_size / 1e6
    print(
        f"export: wrote {args.out} ({size_mb:.2f} MB, {record['parameters']:,} parameters, "
        f"{'dynamic' if adaptive else f'{width}×{height}'} input, outputs {', '.join(outputs)}); "
        f"onnxruntime agrees with torch to {error:.1e}"
    )
    return {"path": str(args.out), "size_mb": size_mb, "max_error": error}


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="export", description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True, type=Path)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--name", required=True)
    parser.add_argument("--version", default="1.0.0")
    parser.add_argument("--opset", type=int, default=17)
    parser.add_argument("--fp32-weights", action="store_true")
    args = parser.parse_args(argv)
    if args.opset < 13:
        raise SystemExit(f"export: --opset must be 13 or more, got {args.opset}")
    if not args.checkpoint.is_file():
        raise SystemExit(f"export: {args.checkpoint}: no such checkpoint")
    export(args)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
