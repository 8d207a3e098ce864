"""ros2msg schemas as numpy dtypes: a flat fixed-layout CDR message is a numpy record, so a chunk of
one channel's Message records is a structured array with a fixed stride."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from epsrig.log.records import MSG_HDR

_REC_HDR_FIELDS = [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("lt", "<u8"),
                   ("pt", "<u8")]
_PRIM = {  # ros2msg primitive → (numpy dtype, size)
    "float64": ("<f8", 8), "float32": ("<f4", 4), "int64": ("<i8", 8), "uint64": ("<u8", 8),
    "int32": ("<i4", 4), "uint32": ("<u4", 4), "int16": ("<i2", 2), "uint16": ("<u2", 2),
    "int8": ("i1", 1), "uint8": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "bool": ("?", 1),
}
_ROS_FIELD = re.compile(r"^[a-z](?:_?[a-z0-9]+)*$")


def parse_ros2msg(text: str) -> tuple[list[tuple[str, str, int | None]], bool]:
    """Fields of a flat ros2msg schema: [(name, primitive, array_len or None)], and whether the layout
    is fixed (no strings, no unbounded arrays, no nested types)."""
    fields: list[tuple[str, str, int | None]] = []
    fixed = True
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or "=" in line.split()[-1]:  # blank, comment or constant
            continue
        parts = line.split()
        if len(parts) < 2:
            continue
        typ, name = parts[0], parts[1]
        n: int | None = None
        if "[" in typ:
            base, rest = typ.split("[", 1)
            rest = rest.rstrip("]")
            if rest.isdigit():
                n = int(rest)
            else:
                fixed = False
                n = -1
            typ = base
        if typ not in _PRIM:
            fixed = False
        fields.append((name, typ, n))
    return fields, fixed



def ros2_field_names(names: Sequence[str]) -> list[str]:
    """Schema field names that ROS 2 tools (Foxglove's ros2msg parser) accept: lowercase letters,
    digits and single inner underscores (``T_sen`` → ``t_sen``), made unique.  The signal names as
    given are kept in the channel metadata ``signals``."""
    out: list[str] = []
    for n in names:
        f = re.sub(r"_+", "_", re.sub(r"[^a-z0-9]", "_", n.lower())).strip("_") or "x"
        if not f[0].isalpha():
            f = "s" + f if f[0].isdigit() else "s_" + f
        base, k = f, 2
        while f in out or not _ROS_FIELD.match(f):
            f = f"{base}_{k}" if _ROS_FIELD.match(f"{base}_{k}") else f"s{k}"
            k += 1
        out.append(f)
    return out


def payload_dtype(text: str, names: Sequence[str] | None = None) -> np.dtype | None:
    """numpy dtype of a fixed-layout CDR payload (after the 4-byte encapsulation header), with CDR
    alignment (each primitive aligned to its size from the payload start); None if not fixed.
    ``names`` renames the fields (same order)."""
    fields, fixed = parse_ros2msg(text)
    if not fixed or not fields:
        return None
    if names is not None and len(names) == len(fields):
        fields = [(str(nm), typ, n) for nm, (_f, typ, n) in zip(names, fields, strict=True)]
    names, formats, offsets = [], [], []
    off = 0
    for name, typ, n in fields:
        fmt, size = _PRIM[typ]
        off = (off + size - 1) // size * size
        names.append(name)
        formats.append((fmt, (n,)) if n else fmt)
        offsets.append(off)
        off += size * (n or 1)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})


def record_dtype(payload: np.dtype) -> np.dtype:
    """dtype of a whole MCAP Message record (opcode ... publish_time, CDR header, payload)."""
    names = [n for n, _ in _REC_HDR_FIELDS] + ["enc"]
    formats = [f for _, f in _REC_HDR_FIELDS] + [("u1", (4,))]
    offsets = [0, 1, 9, 11, 15, 23, 31]
    for n in payload.names:
        fmt, off = payload.fields[n][:2]
        names.append(n)
        formats.append(fmt)
        offsets.append(MSG_HDR + 4 + off)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": MSG_HDR + 4 + payload.itemsize})

