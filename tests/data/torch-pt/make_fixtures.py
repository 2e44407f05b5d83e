#!/usr/bin/env python3
"""Writes the .pt fixtures of tests/torch_archive_test.cpp into this directory.

Run with Debian's python3-torch 1.13:  /usr/bin/python3 tests/data/torch-pt/make_fixtures.py

Three kinds of file:
- real torch.save output (torch 1.13): the reader must accept what PyTorch writes;
- a torch-2.x layout, which this machine cannot run: the pickle and storages torch 1.13 writes
  (the same bytes 2.x pickles for plain tensors: the same persistent id, the same
  _rebuild_tensor_v2 arguments) repacked the way torch >= 2.5 packs them (folder = file stem,
  records data.pkl, .format_version, .storage_alignment, byteorder, data/<key>, version,
  .data/serialization_id; 64-byte aligned; zip64 end records), by the small zip writer below;
- broken files for the named errors. Their pickles are assembled opcode by opcode; the one with a
  forbidden global (os.system) is never unpickled here or anywhere.
The values are fixed literals, so the C++ test can compare bits against constants of its own.
"""
import collections
import io
import os
import struct
import warnings
import zipfile
import zlib

import torch

HERE = os.path.dirname(os.path.abspath(__file__))

F32_VALUES = [0.1, -2.5, 3.0e-3, 1.0e30, -0.0, 7.0]           # shape [2, 3]
F16_BITS = [0x3C00, 0xC000, 0x3800, 0x7BFF, 0x0001, 0x8000]    # 1, -2, 0.5, 65504, 2^-24, -0
BF16_BITS = [0x3F80, 0xC000, 0x4049, 0x0001]                  # 1, -2, 3.140625, smallest subnormal


def path(name):
    return os.path.join(HERE, name)


def f16_tensor():
    return torch.frombuffer(bytearray(struct.pack("<6H", *F16_BITS)), dtype=torch.float16).clone()


def bf16_tensor():
    return torch.frombuffer(bytearray(struct.pack("<4H", *BF16_BITS)), dtype=torch.bfloat16).clone().reshape(2, 2)


class Dtypes(torch.nn.Module):
    """state_dict() of a module: an OrderedDict with `_metadata`, set through BUILD."""

    def __init__(self):
        super().__init__()
        self.w_f32 = torch.nn.Parameter(torch.tensor(F32_VALUES, dtype=torch.float32).reshape(2, 3))
        self.w_f16 = torch.nn.Parameter(f16_tensor())
        self.w_bf16 = torch.nn.Parameter(bf16_tensor())
        self.register_buffer("scale", torch.tensor(0.25, dtype=torch.float32))  # a 0-d tensor


def tied_state():
    embed = torch.arange(12, dtype=torch.float32).reshape(4, 3) * 0.5
    return collections.OrderedDict([
        ("model.embed_tokens.weight", embed),
        ("lm_head.weight", embed),                  # the same tensor object: memoized (BINGET)
        ("lm_head_alias.weight", embed.view(4, 3)), # another tensor, the same storage key
        ("lm_head_copy.weight", embed.clone()),     # its own storage
    ])


def offset_state():
    base = torch.arange(12, dtype=torch.float32).reshape(4, 3) - 5.0
    return {"tail": base[1:], "row": base[3], "head": base[:1]}  # storage offsets 3, 9, 0


def save_real_fixtures():
    torch.save(Dtypes().state_dict(), path("dtypes.pt"))                     # folder "dtypes"
    buffer = io.BytesIO()
    torch.save(tied_state(), buffer)                                         # folder "archive"
    open(path("tied.pt"), "wb").write(buffer.getvalue())
    torch.save(offset_state(), path("offset.pt"))
    torch.save({"state_dict": {"a": torch.ones(2)}}, path("wrapped.pt"))
    torch.save({"p": torch.nn.Parameter(torch.full((3,), 2.0))}, path("parameter.pt"))  # _rebuild_parameter
    torch.save({"t": torch.arange(6, dtype=torch.float32).reshape(2, 3).t()}, path("noncontiguous.pt"))
    torch.save({"ids": torch.arange(3)}, path("int64.pt"))
    torch.save({"a": torch.ones(2)}, path("legacy.pt"), _use_new_zipfile_serialization=False)


def records_of(data):
    """The records of a torch.save archive, without their folder, in file order."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return [(i.filename.split("/", 1)[1], z.read(i.filename)) for i in z.infolist()]


def write_zip(file_name, folder, records, force_zip64=False):
    """Stored entries the way PyTorch's miniz writer lays them out: local header with zero sizes
    (flag bit 3, data descriptor after the data), an 'FB' extra field padding the data to 64
    bytes, central directory, zip64 end record + locator, classic end record. With force_zip64
    every central entry carries its sizes and offset in a zip64 extra field (as >4 GB files do)."""
    out, central = bytearray(), bytearray()
    for name, data in records:
        full = (folder + "/" + name).encode()
        offset = len(out)
        pad = (-(offset + 30 + len(full) + 4)) % 64
        extra = b"FB" + struct.pack("<H", pad) + b"Z" * pad
        crc = zlib.crc32(data)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 0, 0x808, 0, 0, 0x21, 0, 0, 0, len(full), len(extra))
        out += full + extra + data + struct.pack("<IIII", 0x08074B50, crc, len(data), len(data))
        if force_zip64:
            sizes, at, cextra = (0xFFFFFFFF, 0xFFFFFFFF), 0xFFFFFFFF, struct.pack("<HHQQQ", 1, 24, len(data), len(data), offset)
        else:
            sizes, at, cextra = (len(data), len(data)), offset, b""
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 0x031E, 0x2D, 0x808, 0, 0, 0x21, crc, sizes[1], sizes[0],
                               len(full), len(cextra), 0, 0, 0, 0, at) + full + cextra
    cd_offset, n = len(out), len(records)
    out += central
    zip64_end = len(out)
    out += struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 0x031E, 0x2D, 0, 0, n, n, len(central), cd_offset)
    out += struct.pack("<IIQI", 0x07064B50, 0, zip64_end, 1)
    if force_zip64:
        out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    else:
        out += struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, len(central), cd_offset, 0)
    open(path(file_name), "wb").write(bytes(out))


def torch2_records(state):
    buffer = io.BytesIO()
    torch.save(state, buffer)
    old = dict(records_of(buffer.getvalue()))
    storages = sorted((k for k in old if k.startswith("data/")), key=lambda k: int(k[5:]))
    return ([("data.pkl", old["data.pkl"]), (".format_version", b"1"), (".storage_alignment", b"64"),
             ("byteorder", b"little")] + [(k, old[k]) for k in storages] +
            [("version", b"3\n"), (".data/serialization_id", b"1234567890123456789012345678901234567890")])


# --- pickles assembled opcode by opcode (protocol 2, as torch.save writes them) ---
def s(text):
    b = text.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def global_(module, name):
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def int_tuple(values):
    return b"(" + b"".join(b"J" + struct.pack("<i", v) for v in values) + b"t"


def tensor(storage_type, key, numel, offset, size, stride):
    pid = b"(" + s("storage") + global_("torch", storage_type) + s(key) + s("cpu") + b"J" + struct.pack("<i", numel) + b"tQ"
    hooks = global_("collections", "OrderedDict") + b")R"
    return (global_("torch._utils", "_rebuild_tensor_v2") + b"(" + pid + b"J" + struct.pack("<i", offset) +
            int_tuple(size) + int_tuple(stride) + b"\x89" + hooks + b"tR")


def state_pickle(entries):
    return b"\x80\x02}(" + b"".join(s(name) + t for name, t in entries) + b"u."


def version_records(pickle):
    return [("data.pkl", pickle), ("version", b"3\n")]


def f32_bytes(n):
    return struct.pack("<%df" % n, *[float(i) for i in range(n)])


def stamped(name):
    """A zipfile entry with a fixed date, so rerunning the script rewrites the same bytes."""
    return zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))


def write_overlapping_zip(file_name):
    """Two central entries whose ranges overlap: data.pkl's local header lies inside version's data."""
    pickle = state_pickle([])
    inner_name = b"overlap/data.pkl"
    inner = struct.pack("<IHHHHHIIIHH", 0x04034B50, 0, 0, 0, 0, 0, zlib.crc32(pickle), len(pickle), len(pickle),
                        len(inner_name), 0) + inner_name + pickle
    outer_name = b"overlap/version"
    outer_data = b"3\n" + inner
    out = bytearray(struct.pack("<IHHHHHIIIHH", 0x04034B50, 0, 0, 0, 0, 0, zlib.crc32(outer_data), len(outer_data),
                                len(outer_data), len(outer_name), 0) + outer_name + outer_data)
    inner_at = 30 + len(outer_name) + 2
    central = bytearray()
    for name, data, at in [(outer_name, outer_data, 0), (inner_name, pickle, inner_at)]:
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 0x031E, 0x14, 0, 0, 0, 0, zlib.crc32(data), len(data),
                               len(data), len(name), 0, 0, 0, 0, 0, at) + name
    cd_offset = len(out)
    out += central + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 2, 2, len(central), cd_offset, 0)
    open(path(file_name), "wb").write(bytes(out))


def save_crafted_fixtures():
    write_zip("steps_7_pytorch_model.pt", "steps_7_pytorch_model", torch2_records(tied_state()))
    write_zip("zip64_forced.pt", "zip64_forced", torch2_records({"b": bf16_tensor()}), force_zip64=True)
    write_zip("big_endian.pt", "big_endian", [r if r[0] != "byteorder" else ("byteorder", b"big")
                                              for r in torch2_records({"a": torch.ones(2)})])
    # os.system('echo owned'): GLOBAL + REDUCE. Written as bytes only.
    write_zip("forbidden_global.pt", "forbidden_global",
              version_records(b"\x80\x02" + global_("os", "system") + s("echo owned") + b"\x85R."))
    good = tensor("FloatStorage", "0", 6, 0, [2, 3], [3, 1])
    write_zip("missing_storage.pt", "missing_storage", version_records(state_pickle([("w", good)])))
    write_zip("tensor_too_large.pt", "tensor_too_large",
              version_records(state_pickle([("w", tensor("FloatStorage", "0", 6, 2, [2, 3], [3, 1]))])) +
              [("data/0", f32_bytes(6))])
    write_zip("storage_size_mismatch.pt", "storage_size_mismatch",
              version_records(state_pickle([("w", good)])) + [("data/0", f32_bytes(5))])
    write_zip("bad_strides.pt", "bad_strides",
              version_records(state_pickle([("w", tensor("FloatStorage", "0", 6, 0, [2, 3], [1, 2]))])) +
              [("data/0", f32_bytes(6))])
    write_zip("nested_value.pt", "nested_value",
              version_records(b"\x80\x02}(" + s("w") + good + s("step") + b"K\x07u.") + [("data/0", f32_bytes(6))])
    write_overlapping_zip("overlap.pt")
    with zipfile.ZipFile(path("duplicate.pt"), "w") as z, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate it is asked to write
        for name, data in version_records(state_pickle([])) + [("version", b"3\n")]:
            z.writestr(stamped("duplicate/" + name), data)
    with zipfile.ZipFile(path("traversal.pt"), "w") as z:
        for name, data in version_records(state_pickle([])) + [("../../etc/passwd", b"x")]:
            z.writestr(stamped("traversal/" + name), data)
    # The dtypes fixture with its data.pkl deflated, as a re-zipping tool would leave it.
    with zipfile.ZipFile(path("dtypes.pt")) as src, zipfile.ZipFile(path("compressed.pt"), "w") as dst:
        for info in src.infolist():
            method = zipfile.ZIP_DEFLATED if info.filename.endswith("data.pkl") else zipfile.ZIP_STORED
            dst.writestr(stamped(info.filename), src.read(info.filename), compress_type=method)


if __name__ == "__main__":
    save_real_fixtures()
    save_crafted_fixtures()
