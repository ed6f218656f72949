//! `.npy`/`.npz` against byte layouts written out by hand from NumPy's format spec
//! (numpy/lib/format.py, version 1.0) and against a zip written by another writer.

use std::io::Write;

use lavl_datafiles::npy::{self, Array, Data, NpyError, Npz};

/// NumPy's format 1.0 bytes of `descr` and `shape`, built independently of the crate.
fn numpy_bytes(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    with_header(header, data)
}

/// A format 1.0 stream of any header text (padded as NumPy pads it) and data.
fn with_header(mut header: String, data: &[u8]) -> Vec<u8> {
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(data);
    b
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The header dict and the data of a format 1.0 stream, checking its magic and alignment.
fn split(b: &[u8]) -> (String, &[u8]) {
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!(
        (10 + hlen) % 64,
        0,
        "data starts 64-byte aligned, as NumPy writes it"
    );
    let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(header.ends_with('\n'));
    (header.trim_end().to_string(), &b[10 + hlen..])
}

#[test]
fn writes_numpys_layout() {
    let v = [1.0f32, -2.5, 3.0, 4.0, 5.0, 6.0];
    let a = Array::f32_2d(2, 3, v.to_vec()).to_npy_bytes();
    let (header, data) = split(&a);
    // npyz writes the shape tuple with a trailing comma, `(2, 3, )`; Python reads both forms.
    assert!(
        header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3"),
        "{header}"
    );
    assert_eq!(data, f32_bytes(&v));
    let b = Array::vector(Data::Bool(vec![true, false, true])).to_npy_bytes();
    let (header, data) = split(&b);
    assert!(
        header.contains("'descr': '|b1'") && header.contains("(3,"),
        "{header}"
    );
    assert_eq!(data, [1, 0, 1]);
}

#[test]
fn reads_numpys_bytes_of_every_dtype() {
    let cases = [
        (
            numpy_bytes("<f4", "(1, 2)", &f32_bytes(&[0.5, 2.0])),
            Array::f32_2d(1, 2, vec![0.5, 2.0]),
        ),
        (
            numpy_bytes(
                "<f8",
                "(2,)",
                &[0.1f64.to_le_bytes(), 0.2f64.to_le_bytes()].concat(),
            ),
            Array::vector(Data::F64(vec![0.1, 0.2])),
        ),
        (
            numpy_bytes("|b1", "(2,)", &[0, 1]),
            Array::vector(Data::Bool(vec![false, true])),
        ),
        (
            numpy_bytes("<i8", "(1,)", &(-7i64).to_le_bytes()),
            Array::vector(Data::I64(vec![-7])),
        ),
    ];
    for (bytes, want) in cases {
        assert_eq!(Array::from_npy_bytes("t", &bytes).unwrap(), want);
        let written = want.to_npy_bytes();
        assert_eq!(
            split(&written).1,
            split(&bytes).1,
            "{want:?}: the same data bytes"
        );
        assert_eq!(Array::from_npy_bytes("t", &written).unwrap(), want);
    }
}

#[test]
fn rejects_garbage() {
    let e = Array::from_npy_bytes("t", b"hello").unwrap_err();
    assert!(matches!(e, NpyError::Format { .. }), "{e}");
}

#[test]
fn rejects_truncated_data() {
    let mut b = numpy_bytes("<f4", "(2, 2)", &f32_bytes(&[0.0; 4]));
    b.truncate(b.len() - 1);
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(e.starts_with("t: bad .npy data"), "{e}");
}

#[test]
fn rejects_unsupported_dtype_naming_it() {
    let b = numpy_bytes("<i4", "(1,)", &1i32.to_le_bytes());
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(e.contains("dtype '<i4' not supported"), "{e}");
}

#[test]
fn rejects_fortran_order() {
    let header = "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 2), }".to_string();
    let b = with_header(header, &f32_bytes(&[0.0; 4]));
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(e.contains("fortran_order"), "{e}");
}

#[test]
fn npz_roundtrip_and_lazy_reads() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sub/x.npz");
    let a = Array::f32_2d(1, 2, vec![1.0, 2.0]);
    let t = Array::vector(Data::Bool(vec![true]));
    npy::write_npz(&p, &[("observations", &a), ("terminals", &t)]).unwrap();
    let all = npy::read_npz(&p).unwrap();
    assert_eq!(npy::get(&p, &all, "observations").unwrap(), &a);
    let e = npy::get(&p, &all, "qpos").unwrap_err().to_string();
    assert!(
        e.contains("no array named 'qpos' (arrays in file: observations, terminals)"),
        "{e}"
    );

    let mut npz = Npz::open(&p).unwrap();
    assert_eq!(npz.names(), ["observations", "terminals"]);
    assert_eq!(npz.shape("observations").unwrap(), [1, 2]);
    assert_eq!(
        npz.f32_array("observations", 2).unwrap(),
        (vec![1.0, 2.0], vec![1, 2])
    );
    assert_eq!(
        npz.bool_array("terminals", 1).unwrap(),
        (vec![true], vec![1])
    );
}

#[test]
fn rejects_wrong_dtype_and_rank_naming_the_array() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.npz");
    let a = Array::vector(Data::F64(vec![1.0]));
    npy::write_npz(&p, &[("observations", &a)]).unwrap();
    let mut npz = Npz::open(&p).unwrap();
    let e = npz.f32_array("observations", 1).unwrap_err().to_string();
    assert!(
        e.ends_with("array `observations`: expected dtype float32 ('<f4'), found dtype '<f8'"),
        "{e}"
    );
    let e = npz.f32_array("observations", 2).unwrap_err().to_string();
    assert!(
        e.ends_with("array `observations`: expected a 2-D array, found shape [1]"),
        "{e}"
    );
    let e = npz.bool_array("terminals", 1).unwrap_err().to_string();
    assert!(e.contains("no array named 'terminals'"), "{e}");
}

#[test]
fn reads_an_npz_of_another_writer() {
    // zip 0.6 with stored members, as `np.savez` (uncompressed) writes them.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("np.npz");
    let mut z = zip::ZipWriter::new(std::fs::File::create(&p).unwrap());
    let opts =
        zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Stored);
    z.start_file("goal.npy", opts).unwrap();
    z.write_all(&numpy_bytes("<f4", "(2,)", &f32_bytes(&[3.0, 4.0])))
        .unwrap();
    z.finish().unwrap();
    let mut npz = Npz::open(&p).unwrap();
    assert_eq!(
        npz.array("goal").unwrap(),
        Array::vector(Data::F32(vec![3.0, 4.0]))
    );
}

#[test]
fn rejects_a_truncated_npz() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.npz");
    let a = Array::f32_2d(100, 3, (0..300).map(|i| i as f32).collect());
    npy::write_npz(&p, &[("observations", &a)]).unwrap();
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    let e = Npz::open(&p)
        .err()
        .expect("a truncated zip has no central directory");
    assert!(matches!(e, NpyError::Archive { .. }), "{e}");
    assert!(
        e.to_string().starts_with(&format!(
            "{}: expected a .npz (zip) archive, found ",
            p.display()
        )),
        "{e}"
    );
}

#[test]
fn rejects_headers_of_many_brackets_before_parsing_them() {
    // The `npz` fuzz target's hang: npyz's literal parser backtracks exponentially on this.
    let header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': {}",
        "[".repeat(40)
    );
    let b = with_header(header, &[]);
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(
        e.contains("a header with 41 opening brackets: expected at most 4"),
        "{e}"
    );
}

#[test]
fn rejects_non_ascii_headers_and_unknown_versions() {
    let mut b = numpy_bytes("<f4", "(1,)", &f32_bytes(&[1.0]));
    let k = b.iter().position(|&c| c == b'<').unwrap();
    b[k] = 0xC3;
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(e.contains("non-ASCII"), "{e}");
    let mut b = numpy_bytes("<f4", "(1,)", &f32_bytes(&[1.0]));
    b[6] = 9;
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(e.contains("format version 9: expected 1, 2 or 3"), "{e}");
}

#[test]
fn rejects_a_shape_whose_dimensions_overflow_before_npyz_multiplies_them() {
    // The `npz` fuzz target's panic: no elements, but npyz's stride 2 x 11111111111111111111
    // overflows (corpus/npz/regression-stride-overflow.npy).
    let b = numpy_bytes("<f8", "(0, 2, 11111111111111111111)", &[]);
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(
        e.contains(
            "shape [0, 2, 11111111111111111111]: expected dimensions whose product fits in 64 bits"
        ),
        "{e}"
    );
    // A dimension that is no integer, or no shape at all, is refused before npyz too.
    let b = numpy_bytes("<f8", "(2, x)", &[]);
    let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
    assert!(
        e.contains("a header without a shape tuple of integers"),
        "{e}"
    );
    // Empty arrays and ordinary shapes still read.
    let a = Array::from_npy_bytes("t", &numpy_bytes("<f8", "(0, 2)", &[])).unwrap();
    assert_eq!(a.shape, vec![0, 2]);
    let a = Array::from_npy_bytes("t", &numpy_bytes("<f4", "(1,)", &f32_bytes(&[1.5]))).unwrap();
    assert_eq!(a.shape, vec![1]);
}
