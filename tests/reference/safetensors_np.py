"""Minimal safetensors reading/writing with numpy, independent of the C++ reader.

Float tensors come back as float64 (BF16 widened through its bit pattern), integers as int64.
"""
import json
import struct

import numpy as np

_NUMPY = {
    "F64": np.float64, "F32": np.float32, "F16": np.float16,
    "I64": np.int64, "I32": np.int32, "I16": np.int16, "I8": np.int8,
    "U8": np.uint8, "U16": np.uint16, "U32": np.uint32, "U64": np.uint64, "BOOL": np.bool_,
}


def read(path):
    """Returns ({name: array}, metadata)."""
    with open(path, "rb") as f:
        blob = f.read()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8:8 + n])
    data = blob[8 + n:]
    metadata = header.pop("__metadata__", {})
    tensors = {}
    for name, info in header.items():
        begin, end = info["data_offsets"]
        raw = data[begin:end]
        if info["dtype"] == "BF16":
            bits = np.frombuffer(raw, dtype=np.uint16).astype(np.uint32) << 16
            array = bits.view(np.float32).astype(np.float64)
        else:
            array = np.frombuffer(raw, dtype=_NUMPY[info["dtype"]])
            array = array.astype(np.float64 if array.dtype.kind == "f" else np.int64)
        tensors[name] = array.reshape(info["shape"])
    return tensors, metadata


def write(path, tensors):
    """Writes int arrays as I64 and float arrays as F32; 0-d arrays keep their empty shape."""
    header, chunks, offset = {}, [], 0
    for name in sorted(tensors):
        a = np.asarray(tensors[name])
        a = a.astype(np.int64) if a.dtype.kind in "iu" else a.astype(np.float32)
        raw = a.tobytes(order="C")
        header[name] = {"dtype": "I64" if a.dtype == np.int64 else "F32", "shape": list(a.shape),
                        "data_offsets": [offset, offset + len(raw)]}
        chunks.append(raw)
        offset += len(raw)
    text = json.dumps(header).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + b"".join(chunks))
