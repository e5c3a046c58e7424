"""Make ``face_detection_full_range.tflite`` (dense, float32) from MediaPipe's sparse model.

Not imported by faceapp: this is how the vendored file was made (see PROVENANCE.md), kept so that
anyone can check it or redo it.  OpenCV's TFLite importer (``cv2.dnn.readNetFromTFLite``) has no
``DENSIFY`` operator, and MediaPipe ships the full-range BlazeFace detector only as
``face_detection_full_range_sparse.tflite``, whose convolution weights are float16 constants stored
sparse (CSR along the last axis) and expanded at load time by ``DENSIFY`` then ``DEQUANTIZE``.
OpenCV has no ``DEPTH_TO_SPACE`` either, which the two output heads end with: the graph is cut
just before it (see below).  This script does the expansion once, offline: every ``DENSIFY``/``DEQUANTIZE`` whose input is a
constant is evaluated, its output tensor becomes a float32 constant, and the operator is removed.
The network's arithmetic is otherwise untouched (same graph, same weights up to the exact
float16 -> float32 widening that ``DEQUANTIZE`` does at run time).

Needs, only for this one-off step: ``flatbuffers`` and the TFLite schema module
``schema_py_generated.py`` (in the mediapipe 0.10.21 wheel at ``mediapipe/tasks/metadata/``)::

    python densify_tflite.py SCHEMA_DIR face_detection_full_range_sparse.tflite face_detection_full_range.tflite
"""
from __future__ import annotations

import sys

import numpy as np

FLOAT32, FLOAT16 = 0, 1
DENSE, SPARSE_CSR = 0, 1


def _sparse_to_dense(S, tensor, data: np.ndarray) -> np.ndarray:
    """A TFLite sparse constant (identity traversal order, no blocks) as a dense array."""
    sp = tensor.sparsity
    shape = [int(d) for d in tensor.shape]
    if list(sp.traversalOrder) != list(range(len(shape))) or sp.blockMap is not None:
        raise SystemExit(f"{tensor.name!r}: only identity traversal order without blocks is handled")
    dims = sp.dimMetadata
    if any(d.format != DENSE for d in dims[:-1]) or dims[-1].format != SPARSE_CSR:
        raise SystemExit(f"{tensor.name!r}: only dense leading dimensions with a CSR last one are handled")
    seg = np.asarray(dims[-1].arraySegments.values, dtype=np.int64)
    idx = np.asarray(dims[-1].arrayIndices.values, dtype=np.int64)
    rows = int(np.prod(shape[:-1]))
    dense = np.zeros((rows, shape[-1]), dtype=data.dtype)
    for r in range(rows):
        dense[r, idx[seg[r]:seg[r + 1]]] = data[seg[r]:seg[r + 1]]
    return dense.reshape(shape)


def densify(schema_dir: str, src: str, dst: str) -> None:
    sys.path.insert(0, schema_dir)
    import flatbuffers
    import schema_py_generated as S

    model = S.ModelT.InitFromPackedBuf(bytearray(open(src, "rb").read()), 0)
    names = {v: k for k, v in vars(S.BuiltinOperator).items() if not k.startswith("_")}
    codes = [names.get(max(c.builtinCode, c.deprecatedBuiltinCode)) for c in model.operatorCodes]
    g = model.subgraphs[0]
    const: dict[int, np.ndarray] = {}   # tensor index -> value, for the constants met so far

    def value(ti: int) -> np.ndarray | None:
        if ti in const:
            return const[ti]
        t = g.tensors[ti]
        b = model.buffers[t.buffer]
        if b.data is None or len(b.data) == 0:
            return None
        dt = {FLOAT32: np.float32, FLOAT16: np.float16}.get(t.type)
        if dt is None:
            return None
        raw = np.frombuffer(bytes(bytearray(b.data)), dtype=dt)
        return raw if t.sparsity is not None else raw.reshape([int(d) for d in t.shape])

    kept, folded = [], 0
    for op in g.operators:
        kind = codes[op.opcodeIndex]
        if kind in ("DENSIFY", "DEQUANTIZE") and len(op.inputs) == 1:
            v = value(op.inputs[0])
            if v is not None:
                t_in = g.tensors[op.inputs[0]]
                v = _sparse_to_dense(S, t_in, v) if kind == "DENSIFY" else v.astype(np.float32)
                const[op.outputs[0]] = v
                folded += 1
                continue
        kept.append(op)
    # Write the folded constants that the remaining operators read; drop every other constant data.
    used = {i for op in kept for i in op.inputs if i >= 0}
    for ti, v in const.items():
        if ti in used:
            t = g.tensors[ti]
            v32 = np.ascontiguousarray(v, dtype=np.float32)
            buf = S.BufferT()
            buf.data = np.frombuffer(v32.tobytes(), dtype=np.uint8)
            model.buffers.append(buf)
            t.buffer = len(model.buffers) - 1
            t.type = FLOAT32
            t.sparsity = None
            t.shape = np.array(v32.shape, dtype=np.int32)
    for ti, t in enumerate(g.tensors):
        if ti not in used and t.buffer and model.buffers[t.buffer].data is not None and t.sparsity is not None:
            model.buffers[t.buffer].data = None   # the sparse originals are no longer read
    for ti, t in enumerate(g.tensors):
        if ti not in used and ti not in g.outputs and t.type == FLOAT16 and t.buffer:
            model.buffers[t.buffer].data = None
    # OpenCV has no DEPTH_TO_SPACE either: end the graph at the two heads' inputs to it (the
    # classifier, 24x24x4, and the regressor, 24x24x64); faceapp does that rearrangement and the
    # final RESHAPE in numpy (faceapp_dlib.blazeface.depth_to_space).
    d2s = [op for op in kept if codes[op.opcodeIndex] == "DEPTH_TO_SPACE"]
    if d2s:
        dropped = {id(op) for op in d2s}
        tails = {op.inputs[0] for op in d2s}
        d2s_out = {op.outputs[0] for op in d2s}
        dropped |= {id(op) for op in kept if codes[op.opcodeIndex] == "RESHAPE" and op.inputs[0] in d2s_out}
        kept = [op for op in kept if id(op) not in dropped]
        g.outputs = np.array(sorted(tails), dtype=np.int32)
    g.operators = kept
    builder = flatbuffers.Builder(1 << 22)
    builder.Finish(model.Pack(builder), file_identifier=b"TFL3")
    open(dst, "wb").write(builder.Output())
    print(f"folded {folded} constant DENSIFY/DEQUANTIZE operators; {len(kept)} operators left -> {dst}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    densify(*sys.argv[1:])
