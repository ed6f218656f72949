"""Every malformed blob raises lavl.LoadError with the runtime's message (FORMAT.md 2.3,
runtime/tests/rejects.rs). Faults of the prelude and framing are made here from a valid blob's
bytes with the message spelled out; faults inside the header come from the reference example
(python/examples/reference.rs), which records the runtime's own message for each."""

import re
import struct
import zlib

import pytest

import lavl

MAGIC = b"LAVLBLOB"


@pytest.fixture(scope="module")
def valid(reference):
    return (reference["dir"] / "valid.bin").read_bytes()


@pytest.fixture(scope="module")
def padded(reference):
    """A valid blob whose header is followed by padding (not every header length needs it)."""
    for c in reference["cases"]:
        blob = (reference["dir"] / c["blob"]).read_bytes()
        if (24 + len(split(blob)[0])) % 64 != 0:
            return blob
    pytest.fail("no reference blob has header padding")


def split(blob):
    """(header bytes, weight section) of a valid blob."""
    header_len, data_len = struct.unpack_from("<II", blob, 12)
    data_offset = -(-(24 + header_len) // 64) * 64
    return blob[24 : 24 + header_len], blob[data_offset:]


def assemble(header, data):
    """A blob from header bytes and a weight section, as the runtime's `assemble_raw` lays it."""
    data_offset = -(-(24 + len(header)) // 64) * 64
    payload = header + bytes(data_offset - 24 - len(header)) + data
    return MAGIC + struct.pack("<HHIII", 1, 0, len(header), len(data), zlib.crc32(payload)) + payload


def reseal(blob):
    b = bytearray(blob)
    struct.pack_into("<I", b, 20, zlib.crc32(bytes(b[24:])))
    return bytes(b)


def refused(blob, kind, message):
    with pytest.raises(lavl.LoadError) as e:
        lavl.Policy.from_bytes(blob)
    assert isinstance(e.value, ValueError)
    assert e.value.kind == kind
    assert str(e.value) == message
    return e.value


def test_the_valid_blob_loads(valid):
    assert lavl.Policy.from_bytes(valid).dims["obs_dim"] == 2
    assert assemble(*split(valid)) == valid


def test_rejects_empty():
    refused(b"", "Empty", "model blob is empty (0 bytes)")


def test_rejects_bad_magic(valid):
    b = b"X" + valid[1:]
    refused(b, "BadMagic", f"not a lavl model blob: expected magic {list(MAGIC)}, found {list(b[:8])}")


def test_rejects_a_short_file_that_is_not_a_blob():
    found = list(b"PK\x03\x04") + [0, 0, 0, 0]
    refused(b"PK\x03\x04", "BadMagic", f"not a lavl model blob: expected magic {list(MAGIC)}, found {found}")


def test_rejects_truncated_prelude(valid):
    refused(valid[:12], "Truncated", "model blob truncated in the prelude: expected at least 24 bytes, found 12")


@pytest.mark.parametrize("section", ["header", "header padding", "weight section"])
def test_rejects_truncated(padded, section):
    valid = padded
    header, _ = split(valid)
    cut = {"header": 24 + len(header) // 2, "header padding": 24 + len(header) + 1, "weight section": len(valid) - 1}[section]
    refused(
        valid[:cut], "Truncated", f"model blob truncated in the {section}: expected at least {len(valid)} bytes, found {cut}"
    )


def test_rejects_unsupported_version(valid):
    b = bytearray(valid)
    b[8] = 9
    refused(bytes(b), "UnsupportedVersion", "unsupported blob format version: expected 1, found 9")


def test_rejects_non_zero_reserved_prelude(valid):
    b = bytearray(valid)
    b[11] = 1
    refused(bytes(b), "NonZeroReserved", "reserved byte at offset 10: expected 0, found non-zero")


def test_rejects_a_header_over_the_cap(valid):
    b = bytearray(valid)
    struct.pack_into("<I", b, 12, 1 << 20)
    refused(bytes(b), "TooLarge", f"header over the size cap: at most {16 << 10} bytes, found {1 << 20}")


def test_rejects_a_blob_over_the_cap(valid):
    b = bytearray(valid)
    struct.pack_into("<I", b, 16, 64 << 20)
    header_len = struct.unpack_from("<I", b, 12)[0]
    data_offset = -(-(24 + header_len) // 64) * 64
    refused(bytes(b), "TooLarge", f"blob over the size cap: at most {64 << 20} bytes, found {data_offset + (64 << 20)}")


def test_rejects_trailing_bytes(valid):
    n = len(valid)
    refused(
        valid + b"\0",
        "TrailingBytes",
        f"trailing bytes after the weight section: expected {n} bytes in all, found {n + 1}",
    )


def test_rejects_crc_mismatch(valid):
    b = bytearray(valid)
    b[-1] ^= 0x40
    stored = struct.unpack_from("<I", b, 20)[0]
    found = zlib.crc32(bytes(b[24:]))
    refused(
        bytes(b),
        "CrcMismatch",
        f"payload CRC-32 mismatch: expected {stored:#010x}, found {found:#010x} (corrupted blob)",
    )


def test_rejects_malformed_header(valid):
    _, data = split(valid)
    e = refused(assemble(b"\xff" * 40, data), "MalformedHeader", "malformed blob header: bad varint")
    assert e.kind == "MalformedHeader"


def test_rejects_header_length_mismatch(valid):
    header, data = split(valid)
    n = len(header)
    refused(
        assemble(header + b"\0\0\0", data),
        "HeaderLength",
        f"header length: the prelude says {n + 3} bytes, the header decodes from {n}",
    )


def test_rejects_non_zero_header_padding(padded):
    valid = padded
    header, _ = split(valid)
    pad = 24 + len(header)
    assert pad % 64 != 0, "this blob has header padding"
    b = bytearray(valid)
    b[pad] = 1
    refused(reseal(b), "NonZeroReserved", f"reserved byte at offset {pad}: expected 0, found non-zero")


# Faults inside the header: case name -> the runtime's variant, and a part of its message that
# names the field (the whole message is compared with the one the runtime gave the reference).
HEADER_CASES = {
    "capacity": ("Capacity", "obs_dim: at most 256"),
    "dim_mismatch": ("DimMismatch", "high_actor: input_dim: expected 5, found 4"),
    "action_bounds_length": ("DimMismatch", "action_low: expected 2, found 1"),
    "zero_dim": ("BadField", "action_dim: expected a dimension of at least 1"),
    "duplicate_network": ("DuplicateNetwork", "network low_actor appears twice"),
    "missing_network": ("MissingNetwork", "network high_actor is required but absent"),
    "missing_rep": ("MissingNetwork", "network rep is required but absent"),
    "tensor_size": ("TensorSize", "low_actor layer 0 weight: expected"),
    "tensor_out_of_bounds": ("TensorOutOfBounds", "high_actor layer 0 bias: ends at byte"),
    "misaligned_tensor": ("MisalignedTensor", "high_actor layer 0 weight: offset expected a multiple of 64, found 4"),
    "unsupported_dtype": ("UnsupportedDtype", "rep layer 0 bias: dtype expected F32, found F16"),
    "i8_without_scales": ("BadField", "weight_scale: expected present for an I8 weight"),
    "scales_on_float_weight": ("BadField", "weight_scale: expected absent unless the weight is I8"),
    "i8_scales_length": ("TensorSize", "low_actor layer 1 weight_scale: expected 64 elements, found 63"),
    "layer_norm_on_output": ("BadField", "layer_norm: expected none on a network's output layer"),
    "bad_action_bounds": ("BadActionBounds", "action bounds [1]: expected finite low <= high"),
    "bad_discount": ("BadField", "discount: expected a number in (0, 1]"),
    "bad_subgoal_steps": ("BadField", "subgoal_steps: expected at least 1"),
    "non_finite_bias": ("NonFiniteWeight", "high_actor layer 1 bias[3]: expected a finite weight"),
    "non_finite_f16_weight": ("NonFiniteWeight", "low_actor layer 0 weight[7]: expected a finite weight"),
}


def test_the_reference_has_every_header_case(reference):
    assert sorted(r["name"] for r in reference["rejects"]) == sorted(HEADER_CASES)


@pytest.mark.parametrize("name", sorted(HEADER_CASES))
def test_rejects_header_fault(reference, name):
    kind, part = HEADER_CASES[name]
    (r,) = [r for r in reference["rejects"] if r["name"] == name]
    assert r["kind"] == kind and part in r["message"], r
    blob = (reference["dir"] / r["blob"]).read_bytes()
    refused(blob, kind, r["message"])
    # The file loader raises the same.
    path = reference["dir"] / r["blob"]
    with pytest.raises(lavl.LoadError, match="^" + re.escape(r["message"]) + "$"):
        lavl.Policy.load(path)
