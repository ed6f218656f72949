#!/usr/bin/env python3
"""Mean V(s, g) per maze cell along a path, from a value landscape's files.

Usage: scripts/value_cells.py STATES.npz VALUES.npy CELL...
       scripts/value_cells.py selftest      (synthetic files with known means; CI runs it)

STATES.npz is what `sim-harness value-states` writes (its `observations`, one row per grid
point, start with the point's xy); VALUES.npy is V for each row (`lavl-train value` for a
checkpoint, `sim-harness value` for a blob). Each CELL is `i,j` (row, column of the maze map,
docs/ogbench.md 1.2: the cell centre is x = 4 j - 4, y = 4 i - 4). For each cell it prints the
mean of V over the grid points within 1 unit of the centre, in the order given, so that a path
through the maze reads as a value profile (where it should rise step by step towards the goal).
Standard library only (the .npy reader takes the little-endian float32/float64 C-order arrays
those commands write).
"""

import ast
import struct
import sys
import zipfile


def read_npy(data: bytes, what: str):
    """(shape, flat values) of a little-endian float32/float64 C-order .npy."""
    if data[:6] != b"\x93NUMPY":
        sys.exit(f"{what}: expected a .npy (magic \\x93NUMPY), found {data[:6]!r}")
    major = data[6]
    if major == 1:
        (header_len,), start = struct.unpack("<H", data[8:10]), 10
    elif major in (2, 3):
        (header_len,), start = struct.unpack("<I", data[8:12]), 12
    else:
        sys.exit(f"{what}: expected .npy version 1 to 3, found {major}")
    header = ast.literal_eval(data[start:start + header_len].decode("latin1"))
    fmt = {"<f4": "f", "<f8": "d"}.get(header["descr"])
    if fmt is None or header.get("fortran_order"):
        sys.exit(f"{what}: expected C-order <f4 or <f8, found {header['descr']} "
                 f"(fortran_order {header.get('fortran_order')})")
    count = 1
    for dim in header["shape"]:
        count *= dim
    body = data[start + header_len:]
    size = struct.calcsize(fmt) * count
    if len(body) < size:
        sys.exit(f"{what}: expected {size} bytes of values for shape {header['shape']}, "
                 f"found {len(body)}")
    return header["shape"], struct.unpack(f"<{count}{fmt}", body[:size])


def write_npy(values, shape) -> bytes:
    """A little-endian float32 C-order .npy (version 1) of `values`."""
    header = repr({"descr": "<f4", "fortran_order": False, "shape": tuple(shape)}).encode()
    header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"
    return (b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header
            + struct.pack(f"<{len(values)}f", *values))


def selftest() -> None:
    """Cell means of a synthetic grid against hand-computed ones."""
    import io
    import os
    import tempfile
    # Grid points at cell (1, 1)'s centre (0, 0), 0.5 and 1.5 from it, and at cell (2, 3)'s
    # centre (8, 4); D = 3 (xy and one more coordinate, ignored).
    rows = [(0.0, 0.0, 9.0), (0.5, -0.5, 9.0), (1.5, 0.0, 9.0), (8.0, 4.0, 9.0)]
    values = [-1.0, -3.0, -100.0, -7.5]
    with tempfile.TemporaryDirectory() as d:
        states, vals = os.path.join(d, "s.npz"), os.path.join(d, "v.npy")
        with zipfile.ZipFile(states, "w") as z:
            z.writestr("observations.npy", write_npy([c for r in rows for c in r], (4, 3)))
        with open(vals, "wb") as f:
            f.write(write_npy(values, (4,)))
        out = io.StringIO()
        stdout, sys.stdout = sys.stdout, out
        try:
            report(states, vals, ["1,1", "2,3"])
        finally:
            sys.stdout = stdout
    lines = out.getvalue().splitlines()
    # (1, 1): the points within 1 unit are the first two (the third is 1.5 away): mean -2.0.
    expected = ["| (1, 1) | (0, 0) | -2.0 | 2 |", "| (2, 3) | (8, 4) | -7.5 | 1 |"]
    if lines[2:] != expected:
        sys.exit(f"value_cells selftest: expected {expected}, found {lines[2:]}")
    print("value_cells selftest: ok")


def main() -> None:
    if sys.argv[1:] == ["selftest"]:
        selftest()
        return
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    report(sys.argv[1], sys.argv[2], sys.argv[3:])


def report(states: str, values: str, cells: list) -> None:
    """Prints the table of mean V per cell."""
    with zipfile.ZipFile(states) as z:
        shape, obs = read_npy(z.read("observations.npy"), f"{states}: observations")
    vshape, v = read_npy(open(values, "rb").read(), values)
    if len(shape) != 2 or shape[1] < 2:
        sys.exit(f"{states}: observations: expected n x D with D >= 2, found {shape}")
    n, dim = shape
    if len(v) != n:
        sys.exit(f"{values}: expected {n} values (one per state), found shape {vshape}")
    print("| cell | centre xy | mean V | grid points |")
    print("| --- | --- | --- | --- |")
    for cell in cells:
        try:
            i, j = (int(c) for c in cell.split(","))
        except ValueError:
            sys.exit(f"cell {cell!r}: expected i,j (two integers)")
        x, y = 4 * j - 4, 4 * i - 4
        near = [v[k] for k in range(n)
                if abs(obs[k * dim] - x) <= 1.0 + 1e-6 and abs(obs[k * dim + 1] - y) <= 1.0 + 1e-6]
        if not near:
            sys.exit(f"cell {cell}: no grid point within 1 unit of ({x}, {y}) (a wall?)")
        print(f"| ({i}, {j}) | ({x}, {y}) | {sum(near) / len(near):.1f} | {len(near)} |")


if __name__ == "__main__":
    main()
