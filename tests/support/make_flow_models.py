#!/usr/bin/env python3
"""Builds small ONNX optical-flow models with known output, for the ONNX tracker's tests.

Every model has the contract of a RAFT-style export: two frames in ([1,3,H,W] float, RGB),
one flow field out ([1,2,H,W], x then y displacement in model-input pixels). The fields are
exact by construction, so tests can demand exact tracks:

  shift     flow = (dx, dy) everywhere
  rotation  flow = R(angle)·(p − c) + c − p about a centre c, from a fixed coordinate grid
  conv      a small random convolutional network (for timing; its flow means nothing)
  wrong     models that break the contract, to check the tracker refuses them

A flow model that ignores its inputs cannot tell frame t → t+1 from t+1 → t, so the
tracker's forward–backward check rejects every point. With --time-code the model reads the
direction of time from a grey block in its inputs: frame k carries the level
TIME_CODE_LEVELS[k % 3] (0..255 scale) in the rectangle, and the model turns the two levels
into a step count Δ ∈ {−1, 0, +1}; shift and rotation are then applied Δ times. Without a
time code Δ is always +1.

Usage: make_flow_models.py KIND --out PATH --height H --width W [options]; see --help.
   or: make_flow_models.py --batch, reading one JSON array of such arguments per line
       from standard input (importing onnx takes about a second: build many in one go).
"""

import argparse
import json
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

# Grey levels of the time code for frames k ≡ 0, 1, 2 (mod 3). 80 apart, so lossy video
# coding and resampling cannot confuse them.
TIME_CODE_LEVELS = (48.0, 128.0, 208.0)
TIME_CODE_STEP = 80.0

VALUE_RANGES = {"0..1": (0.0, 1.0), "0..255": (0.0, 255.0), "-1..1": (-1.0, 1.0)}
OPSET = 17
IR_VERSION = 8


class Graph:
    """Collects nodes and constants; names are generated."""

    def __init__(self):
        self.nodes = []
        self.initializers = []
        self.count = 0

    def name(self, stem):
        self.count += 1
        return f"{stem}_{self.count}"

    def const(self, array, stem="c"):
        name = self.name(stem)
        self.initializers.append(numpy_helper.from_array(np.asarray(array), name))
        return name

    def op(self, op_type, inputs, stem=None, **attrs):
        out = self.name(stem or op_type.lower())
        self.nodes.append(helper.make_node(op_type, inputs, [out], **attrs))
        return out


def channel_axis(layout):
    return 1 if layout == "nchw" else 3


def spatial_axes(layout):
    return (2, 3) if layout == "nchw" else (1, 2)


def plane_shape(layout, height, width, channels=1):
    """Shape of a per-pixel constant that broadcasts against the model's tensors."""
    if layout == "nchw":
        return (1, channels, height, width)
    return (1, height, width, channels)


def time_steps(g, args, first, second):
    """Δ: how many frames `second` lies after `first`, read from the time code (+1 without)."""
    if args.time_code is None:
        return g.const(np.ones((1, 1, 1, 1), np.float32), "one_step")
    x0, y0, x1, y1 = args.time_code
    ay, ax = spatial_axes(args.layout)
    lo, hi = VALUE_RANGES[args.value_range]
    to_255 = 255.0 / (hi - lo)

    def level(frame):
        block = g.op(
            "Slice",
            [
                frame,
                g.const(np.array([y0, x0], np.int64)),
                g.const(np.array([y1, x1], np.int64)),
                g.const(np.array([ay, ax], np.int64)),
            ],
        )
        mean = g.op("ReduceMean", [block], axes=[1, 2, 3], keepdims=1)
        return g.op(
            "Mul", [g.op("Sub", [mean, g.const(np.float32(lo))]), g.const(np.float32(to_255))]
        )

    difference = g.op("Sub", [level(second), level(first)])
    raw = g.op("Round", [g.op("Div", [difference, g.const(np.float32(TIME_CODE_STEP))])])
    # raw ∈ {−2..2} is the difference of k mod 3; fold it into {−1, 0, 1}.
    thirds = g.op("Round", [g.op("Div", [raw, g.const(np.float32(3.0))])])
    return g.op("Sub", [raw, g.op("Mul", [thirds, g.const(np.float32(3.0))])], "steps")


def spatial_grid(args):
    ys, xs = np.mgrid[0 : args.height, 0 : args.width].astype(np.float64)
    return xs, ys


def shift_flow(g, args, first, steps):
    shape = plane_shape(args.layout, 1, 1, 2)
    per_step = g.const(np.array([args.dx, args.dy], np.float32).reshape(shape), "shift")
    if args.dynamic:
        # No constant grid can match a dynamic size: make zeros shaped like the input.
        zeros = g.op(
            "Mul",
            [
                g.op(
                    "Slice",
                    [
                        first,
                        g.const(np.array([0], np.int64)),
                        g.const(np.array([2], np.int64)),
                        g.const(np.array([channel_axis(args.layout)], np.int64)),
                    ],
                ),
                g.const(np.float32(0.0)),
            ],
        )
    else:
        zeros = g.const(
            np.zeros(plane_shape(args.layout, args.height, args.width, 2), np.float32), "zeros"
        )
    flow = g.op("Add", [zeros, g.op("Mul", [per_step, steps])])
    if args.inconsistent_backward_from_x is not None:
        # Backward passes (Δ < 0) see no motion right of the boundary: a forward–backward
        # inconsistency at a known place.
        xs, _ = spatial_grid(args)
        right = (xs >= args.inconsistent_backward_from_x).astype(np.float32)
        right = g.const(right.reshape(plane_shape(args.layout, args.height, args.width)), "right")
        backward = g.op("Relu", [g.op("Neg", [steps])])
        keep = g.op("Sub", [g.const(np.float32(1.0)), g.op("Mul", [backward, right])])
        flow = g.op("Mul", [flow, keep])
    return flow


def rotation_flow(g, args, steps):
    xs, ys = spatial_grid(args)
    shape = plane_shape(args.layout, args.height, args.width)
    rel_x = g.const((xs - args.cx).astype(np.float32).reshape(shape), "rel_x")
    rel_y = g.const((ys - args.cy).astype(np.float32).reshape(shape), "rel_y")
    angle = g.op("Mul", [steps, g.const(np.float32(np.deg2rad(args.degrees_per_frame)))])
    cos_minus_one = g.op("Sub", [g.op("Cos", [angle]), g.const(np.float32(1.0))])
    sin = g.op("Sin", [angle])
    flow_x = g.op("Sub", [g.op("Mul", [cos_minus_one, rel_x]), g.op("Mul", [sin, rel_y])])
    flow_y = g.op("Add", [g.op("Mul", [sin, rel_x]), g.op("Mul", [cos_minus_one, rel_y])])
    return g.op("Concat", [flow_x, flow_y], axis=channel_axis(args.layout))


def conv_flow(g, args, first, second):
    """A small encoder–decoder: two stride-2 stages, three 3×3 layers at 1/4 size, upsample."""
    rng = np.random.default_rng(args.seed)
    x = g.op("Concat", [first, second], axis=1)
    # Normalise to −1..1 inside the network, as RAFT does.
    x = g.op("Sub", [g.op("Div", [x, g.const(np.float32(127.5))]), g.const(np.float32(1.0))])
    macs = 0
    height, width = args.height, args.width
    for c_in, c_out, stride in [(6, 32, 2), (32, 64, 2), (64, 64, 1), (64, 64, 1), (64, 64, 1)]:
        weight = rng.normal(0.0, np.sqrt(2.0 / (9 * c_in)), (c_out, c_in, 3, 3)).astype(np.float32)
        x = g.op(
            "Conv",
            [x, g.const(weight, "w"), g.const(np.zeros(c_out, np.float32), "b")],
            kernel_shape=[3, 3],
            pads=[1, 1, 1, 1],
            strides=[stride, stride],
        )
        x = g.op("Relu", [x])
        height, width = height // stride, width // stride
        macs += c_in * c_out * 9 * height * width
    weight = rng.normal(0.0, 0.01, (2, 64, 3, 3)).astype(np.float32)
    x = g.op(
        "Conv",
        [x, g.const(weight, "w"), g.const(np.zeros(2, np.float32), "b")],
        kernel_shape=[3, 3],
        pads=[1, 1, 1, 1],
    )
    macs += 64 * 2 * 9 * height * width
    scales = g.const(np.array([1.0, 1.0, 4.0, 4.0], np.float32))
    flow = g.op("Resize", [x, "", scales], mode="linear")
    print(f"conv model: {macs / 1e6:.0f} M multiply-adds per inference", file=sys.stderr)
    return flow


def frame_input(name, args, channels=3):
    if args.dynamic:
        dims = plane_shape(args.layout, "height", "width", channels)
    else:
        dims = plane_shape(args.layout, args.height, args.width, channels)
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, list(dims))


def build(args):
    g = Graph()
    first, second = "frame1", "frame2"
    inputs = [frame_input(first, args), frame_input(second, args)]
    out_channels = 2
    out_height, out_width = args.height, args.width

    if args.kind == "shift":
        flow = shift_flow(g, args, first, time_steps(g, args, first, second))
    elif args.kind == "rotation":
        flow = rotation_flow(g, args, time_steps(g, args, first, second))
    elif args.kind == "conv":
        if args.layout != "nchw" or args.dynamic:
            sys.exit("conv models are fixed-size NCHW")
        flow = conv_flow(g, args, first, second)
    elif args.kind == "wrong":
        if args.dynamic:
            sys.exit("wrong-shape models are fixed-size")
        args.time_code = None
        steps = time_steps(g, args, first, second)
        if args.variant == "one-input":
            inputs = inputs[:1]
            flow = shift_flow(g, args, first, steps)
        elif args.variant == "grey-input":
            inputs = [frame_input(first, args, 1), frame_input(second, args, 1)]
            flow = shift_flow(g, args, first, steps)
        elif args.variant == "three-channel-flow":
            out_channels = 3
            flow = g.const(
                np.zeros(plane_shape(args.layout, args.height, args.width, 3), np.float32)
            )
            flow = g.op("Identity", [flow])
        elif args.variant == "half-size-flow":
            out_height, out_width = args.height // 2, args.width // 2
            flow = g.op(
                "Identity",
                [g.const(np.zeros(plane_shape(args.layout, out_height, out_width, 2), np.float32))],
            )
        else:
            sys.exit(f"unknown variant {args.variant}")
    else:
        sys.exit(f"unknown kind {args.kind}")

    g.nodes.append(helper.make_node("Identity", [flow], ["flow"]))
    if args.dynamic:
        out_dims = plane_shape(args.layout, "height", "width", out_channels)
    else:
        out_dims = plane_shape(args.layout, out_height, out_width, out_channels)
    output = helper.make_tensor_value_info("flow", TensorProto.FLOAT, list(out_dims))
    graph = helper.make_graph(g.nodes, f"{args.kind}_flow", inputs, [output], g.initializers)
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="spinrate-tests",
        ir_version=IR_VERSION,
    )
    if args.range_metadata:
        helper.set_model_props(model, {"spinrate.value_range": args.value_range})
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, args.out)


def rectangle(text):
    parts = [int(v) for v in text.split(",")]
    if len(parts) != 4 or parts[0] >= parts[2] or parts[1] >= parts[3]:
        raise argparse.ArgumentTypeError("expected X0,Y0,X1,Y1 with X0 < X1 and Y0 < Y1")
    return tuple(parts)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("kind", choices=["shift", "rotation", "conv", "wrong"])
    p.add_argument("--out", required=True)
    p.add_argument("--height", type=int, required=True)
    p.add_argument("--width", type=int, required=True)
    p.add_argument("--layout", choices=["nchw", "nhwc"], default="nchw")
    p.add_argument("--dynamic", action="store_true", help="symbolic height and width")
    p.add_argument("--value-range", choices=sorted(VALUE_RANGES), default="0..255")
    p.add_argument(
        "--range-metadata",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="record the value range as model metadata `spinrate.value_range`",
    )
    p.add_argument(
        "--time-code",
        type=rectangle,
        metavar="X0,Y0,X1,Y1",
        help="read the direction of time from this block (model-input pixels, end exclusive)",
    )
    p.add_argument("--dx", type=float, default=0.0)
    p.add_argument("--dy", type=float, default=0.0)
    p.add_argument("--inconsistent-backward-from-x", type=int, metavar="X")
    p.add_argument("--cx", type=float, default=0.0)
    p.add_argument("--cy", type=float, default=0.0)
    p.add_argument("--degrees-per-frame", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--variant",
        choices=["one-input", "grey-input", "three-channel-flow", "half-size-flow"],
        default="one-input",
    )
    return p.parse_args(argv)


if __name__ == "__main__":
    if sys.argv[1:] == ["--batch"]:
        for line in sys.stdin:
            if line.strip():
                build(parse_args(json.loads(line)))
    else:
        build(parse_args(sys.argv[1:]))
