"""An ONNX model at a fixed input shape: a dynamic-shape model as a fixed-shape engine sees it.

    python -m tools.fixed_input IN.onnx OUT.onnx --input 320x320 [--batch N]

Sets the input's height and width (and, with ``--batch``, the batch) to numbers and lets
ONNX's shape inference work out the outputs; the weights and the metadata are kept. The
bundled BEV expert at 320 × 320 is the fixed-input model of the GSD-tiles benchmark and
tests; for a real fixed-shape export, use the exporter's own option.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import onnx
import onnxruntime


def fix_input_shape(
    source: Path, target: Path, width: int, height: int, batch: Optional[int] = None
) -> Path:
    """Write ``source`` with its first input fixed at ``batch`` (unchanged: None; 0: a
    symbolic, dynamic batch) × C × ``height`` × ``width``; the outputs' shapes worked out
    again by running the model once."""
    model = onnx.load(str(source))
    dims = model.graph.input[0].type.tensor_type.shape.dim
    if batch is not None:
        dims[0].Clear()
        if batch:
            dims[0].dim_value = batch
        else:
            dims[0].dim_param = "batch"
    for dim, value in ((dims[2], height), (dims[3], width)):
        dim.Clear()
        dim.dim_value = value
    del model.graph.value_info[:]
    # The outputs' shapes as the model computes them at this input: run it once.
    for output in model.graph.output:
        output.type.tensor_type.shape.Clear()
    options = onnxruntime.SessionOptions()
    options.log_severity_level = 3  # the cleared output shapes are what is being mended
    session = onnxruntime.InferenceSession(model.SerializeToString(), options)
    feed = np.zeros((1, dims[1].dim_value or 3, height, width), np.float32)
    results = session.run(None, {session.get_inputs()[0].name: feed})
    for output, result in zip(model.graph.output, results):
        shape = output.type.tensor_type.shape
        for index, size in enumerate(result.shape):
            dim = shape.dim.add()
            if index == 0 and batch == 0:
                dim.dim_param = "batch"
            else:
                dim.dim_value = int(batch or size) if index == 0 else int(size)
    onnx.checker.check_model(model)
    onnx.save(model, str(target))
    return target


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.fixed_input", description=__doc__)
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    parser.add_argument("--input", default="320x320", metavar="WxH")
    parser.add_argument("--batch", type=int, help="fix the batch too (0: dynamic)")
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.input.lower().split("x"))
    except ValueError:
        print(f"fixed_input: --input must be WIDTHxHEIGHT, got {args.input!r}", file=sys.stderr)
        return 2
    fix_input_shape(args.source, args.target, width, height, args.batch)
    print(f"{args.target}: input fixed at {width} × {height}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
