"""The `struct` format character of each numpy scalar dtype the deploy side's binary layouts use
(messages and Go1 packets are defined as numpy dtypes and packed with `struct`)."""

STRUCT_CODES = {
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
