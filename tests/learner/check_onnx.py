"""The ONNX export checked by an independent implementation.

learner_onnx_export_sample writes policies and the actions Polyak's C++ policy takes for
random observations; `polyak export` exports the run. This script parses each model with
the onnx package (its own protobuf classes), runs onnx.checker with shape inference, and
evaluates the graph node by node in NumPy (ONNX 1.12 has no reference evaluator): the
model's actions must equal the C++ ones to 1e-5.

usage: check_onnx.py SAMPLE_BIN POLYAK_BIN
"""
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

try:
    import numpy as np
    import onnx
    from onnx import helper, mapping, numpy_helper
except ImportError as e:
    sys.exit(f"check_onnx: {e}: install python3-onnx and python3-numpy (deploy/setup.sh), "
             f"and run this with Debian's /usr/bin/python3 (cmake -DPOLYAK_PYTHON3=...)")

TOLERANCE = 1e-5


def gemm(a, b, c=None, alpha=1.0, beta=1.0, transA=0, transB=0):
    a = a.T if transA else a
    b = b.T if transB else b
    y = np.float32(alpha) * (a @ b)
    return y if c is None else y + np.float32(beta) * c


def conv(x, w, b, kernel_shape, pads, strides):
    # NCHW, square kernels, symmetric zero padding: each output pixel the sum over its field.
    n, c, h, wd = x.shape
    m, _, k, _ = w.shape
    p, s = pads[0], strides[0]
    xp = np.zeros((n, c, h + 2 * p, wd + 2 * p), dtype=np.float32)
    xp[:, :, p:p + h, p:p + wd] = x
    oh, ow = (h + 2 * p - k) // s + 1, (wd + 2 * p - k) // s + 1
    y = np.zeros((n, m, oh, ow), dtype=np.float32)
    for i in range(oh):
        for j in range(ow):
            field = xp[:, :, i * s:i * s + k, j * s:j * s + k]  # n, c, k, k
            y[:, :, i, j] = np.tensordot(field, w, axes=([1, 2, 3], [1, 2, 3])) + b
    return y


def batch_norm(x, scale, bias, mean, var, epsilon):
    # Inference: per channel (axis 1) of (N, C) or (N, C, H, W).
    shape = (1, -1) + (1,) * (x.ndim - 2)
    return ((x - mean.reshape(shape)) / np.sqrt(var.reshape(shape) + np.float32(epsilon))
            * scale.reshape(shape) + bias.reshape(shape)).astype(np.float32)


def slice_(x, starts, ends, axes):
    index = [slice(None)] * x.ndim
    for s, e, a in zip(starts, ends, axes):
        index[a] = slice(s, e)
    return x[tuple(index)]


# The operators a Polyak actor uses; any other one fails the check.
OPS = {
    "Reshape": lambda x, shape: x.reshape(shape),
    "Transpose": lambda x, perm: np.transpose(x, perm),
    "Flatten": lambda x, axis: x.reshape(x.shape[0], -1),
    "Conv": conv,
    "BatchNormalization": batch_norm,
    "ReduceMean": lambda x, axes: x.mean(axis=tuple(axes), keepdims=True, dtype=np.float64).astype(np.float32),
    "Sub": np.subtract,
    "Div": np.divide,
    "Sqrt": np.sqrt,
    "Slice": slice_,
    "Gemm": gemm,
    "Relu": lambda x: np.maximum(x, x.dtype.type(0)),
    "Tanh": np.tanh,
    "Clip": lambda x, lo, hi: np.clip(x, lo, hi),
    "Cast": lambda x, to: x.astype(mapping.TENSOR_TYPE_TO_NP_TYPE[to]),
    "Add": np.add,
    "Mul": np.multiply,
}


def evaluate(graph, obs):
    values = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    values[graph.input[0].name] = obs
    for node in graph.node:
        if node.op_type not in OPS:
            raise AssertionError(f"operator {node.op_type} ({node.name}) is not one a Polyak actor uses")
        attributes = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        values[node.output[0]] = OPS[node.op_type](*[values[i] for i in node.input], **attributes)
    return values[graph.output[0].name]


def shape(value):
    return [d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]


def check(model_path, csv_path):
    with open(csv_path) as f:
        rows = list(csv.reader(f))
    header, table = rows[0], np.array(rows[1:], dtype=np.float64)
    od = sum(h.startswith("obs_") for h in header)
    obs, expected = table[:, :od].astype(np.float32), table[:, od:].astype(np.float32)

    model = onnx.load(str(model_path))
    onnx.checker.check_model(model, full_check=True)
    graph = model.graph
    assert [i.name for i in graph.input] == ["observation"], graph.input
    assert [o.name for o in graph.output] == ["action"], graph.output
    assert shape(graph.input[0]) == ["batch", od], shape(graph.input[0])
    assert shape(graph.output[0]) == ["batch", expected.shape[1]], shape(graph.output[0])

    got = evaluate(graph, obs)
    assert got.dtype == np.float32 and got.shape == expected.shape, (got.dtype, got.shape)
    single = evaluate(graph, obs[:1])  # a batch of one, as NetworkPolicy::act runs
    diff = max(np.abs(got - expected).max(), np.abs(single - expected[:1]).max())
    print(f"{model_path.name}: {len(obs)} observations, {len(graph.node)} nodes, "
          f"max |onnx - polyak| = {diff:.3g}")
    assert diff <= TOLERANCE, f"{model_path.name}: actions differ from Polyak's by {diff} > {TOLERANCE}"


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sample, polyak = sys.argv[1], sys.argv[2]
    with tempfile.TemporaryDirectory(prefix="polyak-onnx-") as tmp:
        d = Path(tmp)
        subprocess.run([sample, str(d)], check=True)
        subprocess.run([polyak, "export", str(d / "run"), "--out", str(d / "run.onnx")], check=True)
        check(d / "box.onnx", d / "box.csv")
        check(d / "run.onnx", d / "run.csv")
        subprocess.run([polyak, "export", str(d / "sac"), "--out", str(d / "sac.onnx")], check=True)
        check(d / "sac.onnx", d / "sac.csv")
        check(d / "pixels.onnx", d / "pixels.csv")
        check(d / "sac_layers.onnx", d / "sac_layers.csv")


if __name__ == "__main__":
    main()
