"""A numpy structured dtype as one `struct.Struct`: the deploy side defines its binary layouts
(messages, Go1 packets) as numpy dtypes and packs them with `struct`, one C call a record."""

from __future__ import annotations

import struct

import numpy as np

_STRUCT_CODES = {
    "|u1": "B",
    "|i1": "b",
    "<u2": "H",
    "<i2": "h",
    "<u4": "I",
    "<i4": "i",
    "<u8": "Q",
    "<f4": "f",
    "<f8": "d",
}
"""numpy dtype string (little-endian) -> struct code, with the standard sizes of a `<` format."""


def _flatten(dtype: np.dtype, prefix: str, codes: list[str], index: dict[str, tuple[int, int]], position: int) -> int:
    """Append the struct codes of `dtype`'s scalars from tuple position `position`; index[field] =
    (first position, number of scalars). Returns the position after the last scalar."""
    for name in dtype.names:
        sub = dtype.fields[name][0]
        key = f"{prefix}{name}"
        count = int(np.prod(sub.shape)) if sub.shape else 1
        first = position
        if sub.base.names is None:
            codes.append(f"{count}{_STRUCT_CODES[sub.base.str]}")
            position += count
        else:
            for i in range(count):
                position = _flatten(sub.base, f"{key}[{i}]." if sub.shape else f"{key}.", codes, index, position)
        index[key] = (first, position - first)
    return position


def struct_of(dtype: np.dtype) -> tuple[struct.Struct, dict[str, tuple[int, int]], int]:
    """(the Struct of all of `dtype`'s scalars in order, where each field's values sit in the
    unpacked tuple: field -> (first position, number of values), nested fields as `outer.inner` and
    elements of structured arrays as `outer[i].inner`, the number of values)."""
    codes: list[str] = []
    index: dict[str, tuple[int, int]] = {}
    n_values = _flatten(dtype, "", codes, index, 0)
    packed = struct.Struct("<" + "".join(codes))
    assert packed.size == dtype.itemsize, "struct and dtype disagree (a dtype with padding?)"
    return packed, index, n_values
