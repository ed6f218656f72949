//! Minimal `.npy` / `.npz` reading and writing (NumPy format 1.0, C order, little endian).
//!
//! `.npz` files are zip archives of `NAME.npy` members, deflate-compressed as
//! `np.savez_compressed` writes them, so `np.load` and OGBench's `load_dataset` read them.

use std::io::{Read, Seek, Write};
use std::path::Path;

/// Errors reading or writing arrays.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// I/O failure.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Zip container failure.
    #[error("{path}: zip: {source}")]
    Zip {
        /// File.
        path: String,
        /// Cause.
        source: zip::result::ZipError,
    },
    /// Not a valid `.npy` stream.
    #[error("{name}: bad .npy data: {why}")]
    Format {
        /// Array or file name.
        name: String,
        /// Reason.
        why: String,
    },
    /// An array is missing from an `.npz`.
    #[error("{path}: no array named '{name}'")]
    Missing {
        /// File.
        path: String,
        /// Array.
        name: String,
    },
}

/// Element data of an array.
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    /// `<f4`.
    F32(Vec<f32>),
    /// `<f8`.
    F64(Vec<f64>),
    /// `|b1`.
    Bool(Vec<bool>),
    /// `<i8`.
    I64(Vec<i64>),
}

/// An n-d array.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    /// Shape.
    pub shape: Vec<usize>,
    /// Elements in C order.
    pub data: Data,
}

impl Array {
    /// A 2-d f32 array.
    pub fn f32_2d(rows: usize, cols: usize, data: Vec<f32>) -> Self {
        debug_assert_eq!(rows * cols, data.len());
        Array {
            shape: vec![rows, cols],
            data: Data::F32(data),
        }
    }

    /// Elements converted to f64 (bools as 0/1).
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::F64(v) => v.clone(),
            Data::Bool(v) => v.iter().map(|&b| b as u8 as f64).collect(),
            Data::I64(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    fn descr(&self) -> &'static str {
        match self.data {
            Data::F32(_) => "<f4",
            Data::F64(_) => "<f8",
            Data::Bool(_) => "|b1",
            Data::I64(_) => "<i8",
        }
    }

    /// Serialises as a `.npy` byte stream.
    pub fn to_npy_bytes(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
            self.descr(),
            shape
        );
        // Magic (6) + version (2) + header length (2) + header, padded with spaces and a final
        // newline so the data starts at a multiple of 64 bytes.
        let total = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - total % 64) % 64));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.byte_len());
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        match &self.data {
            Data::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Data::F64(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Data::Bool(v) => v.iter().for_each(|&b| out.push(b as u8)),
            Data::I64(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        }
        out
    }

    fn byte_len(&self) -> usize {
        match &self.data {
            Data::F32(v) => 4 * v.len(),
            Data::F64(v) => 8 * v.len(),
            Data::I64(v) => 8 * v.len(),
            Data::Bool(v) => v.len(),
        }
    }

    /// Parses a `.npy` byte stream; `name` labels errors.
    pub fn from_npy_bytes(name: &str, b: &[u8]) -> Result<Self, NpyError> {
        let err = |why: String| NpyError::Format {
            name: name.to_string(),
            why,
        };
        if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
            return Err(err("missing \\x93NUMPY magic".into()));
        }
        let (hlen, hstart) = match b[6] {
            1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
            2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
            v => return Err(err(format!("unsupported format version {v}"))),
        };
        let header = b
            .get(hstart..hstart + hlen)
            .ok_or_else(|| err("truncated header".into()))?;
        let header = std::str::from_utf8(header).map_err(|_| err("header is not UTF-8".into()))?;
        let field = |key: &str| -> Result<&str, NpyError> {
            let k = header
                .find(&format!("'{key}':"))
                .ok_or_else(|| err(format!("header has no '{key}'")))?;
            Ok(header[k + key.len() + 3..].trim_start())
        };
        let descr = field("descr")?;
        let descr = descr
            .strip_prefix('\'')
            .and_then(|d| d.split('\'').next())
            .ok_or_else(|| err("bad descr".into()))?;
        if field("fortran_order")?.starts_with("True") {
            return Err(err("fortran_order arrays are not supported".into()));
        }
        let shape_s = field("shape")?;
        let close = shape_s.find(')').ok_or_else(|| err("bad shape".into()))?;
        let shape: Vec<usize> = shape_s[1..close]
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<usize>()
                    .map_err(|_| err(format!("bad shape entry '{s}'")))
            })
            .collect::<Result<_, _>>()?;
        let n: usize = shape.iter().product();
        let body = &b[hstart + hlen..];
        let need = |size: usize| -> Result<&[u8], NpyError> {
            body.get(..n * size).ok_or_else(|| {
                err(format!(
                    "expected {} data bytes for shape {:?}, found {}",
                    n * size,
                    shape,
                    body.len()
                ))
            })
        };
        let data = match descr {
            "<f4" => Data::F32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            "<f8" => Data::F64(
                need(8)?
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            "|b1" => Data::Bool(need(1)?.iter().map(|&x| x != 0).collect()),
            "<i8" => Data::I64(
                need(8)?
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            other => {
                return Err(err(format!(
                    "dtype '{other}' not supported (expected <f4, <f8, |b1 or <i8)"
                )));
            }
        };
        Ok(Array { shape, data })
    }
}

/// Writes one `.npy` file.
pub fn write_npy(path: &Path, a: &Array) -> Result<(), NpyError> {
    atomic_write(path, |mut file| {
        file.write_all(&a.to_npy_bytes())
            .map_err(|source| io_err(path, source))
    })
}

/// Reads one `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array, NpyError> {
    let b = std::fs::read(path).map_err(|source| io_err(path, source))?;
    Array::from_npy_bytes(&path.display().to_string(), &b)
}

/// Writes a compressed `.npz` (`np.savez_compressed` layout) with arrays in the given order.
pub fn write_npz(path: &Path, arrays: &[(&str, &Array)]) -> Result<(), NpyError> {
    atomic_write(path, |file| {
        let mut zw = zip::ZipWriter::new(std::io::BufWriter::new(file));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            // Data arrays exceed 4 GiB only for very large runs, but allow it rather than fail.
            .large_file(true);
        let zerr = |source| NpyError::Zip {
            path: path.display().to_string(),
            source,
        };
        for (name, a) in arrays {
            zw.start_file(format!("{name}.npy"), opts).map_err(zerr)?;
            zw.write_all(&a.to_npy_bytes())
                .map_err(|source| io_err(path, source))?;
        }
        let mut inner = zw.finish().map_err(zerr)?;
        inner.flush().map_err(|source| io_err(path, source))?;
        Ok(())
    })
}

/// Writes through `fill` into `PATH.tmp` (creating missing parent directories), then renames it
/// onto `path`, so an interrupted run never leaves a truncated file under the final name.
fn atomic_write(
    path: &Path,
    fill: impl FnOnce(std::fs::File) -> Result<(), NpyError>,
) -> Result<(), NpyError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| io_err(dir, source))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let file = std::fs::File::create(&tmp).map_err(|source| io_err(&tmp, source))?;
    if let Err(e) = fill(file) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|source| io_err(path, source))
}

/// Reads every array of an `.npz`, in archive order.
pub fn read_npz(path: &Path) -> Result<Vec<(String, Array)>, NpyError> {
    let file = std::fs::File::open(path).map_err(|source| io_err(path, source))?;
    read_npz_from(path, file)
}

fn read_npz_from<R: Read + Seek>(path: &Path, r: R) -> Result<Vec<(String, Array)>, NpyError> {
    let zerr = |source| NpyError::Zip {
        path: path.display().to_string(),
        source,
    };
    let mut z = zip::ZipArchive::new(r).map_err(zerr)?;
    let mut out = Vec::new();
    for k in 0..z.len() {
        let mut f = z.by_index(k).map_err(zerr)?;
        let name = f.name().trim_end_matches(".npy").to_string();
        let mut b = Vec::new();
        f.read_to_end(&mut b)
            .map_err(|source| io_err(path, source))?;
        out.push((name.clone(), Array::from_npy_bytes(&name, &b)?));
    }
    Ok(out)
}

/// Finds array `name` in the result of [`read_npz`].
pub fn get<'a>(
    path: &Path,
    arrays: &'a [(String, Array)],
    name: &str,
) -> Result<&'a Array, NpyError> {
    arrays
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, a)| a)
        .ok_or_else(|| NpyError::Missing {
            path: path.display().to_string(),
            name: name.to_string(),
        })
}

fn io_err(path: &Path, source: std::io::Error) -> NpyError {
    NpyError::Io {
        path: path.display().to_string(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_all_dtypes() {
        for a in [
            Array::f32_2d(2, 3, vec![1.0, -2.5, 3.0, 4.0, 5.0, 6.0]),
            Array {
                shape: vec![3],
                data: Data::Bool(vec![true, false, true]),
            },
            Array {
                shape: vec![2, 1],
                data: Data::F64(vec![0.1, 0.2]),
            },
            Array {
                shape: vec![1],
                data: Data::I64(vec![-7]),
            },
        ] {
            let b = a.to_npy_bytes();
            let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
            assert_eq!((10 + hlen) % 64, 0, "data must be 64-byte aligned");
            assert_eq!(Array::from_npy_bytes("t", &b).unwrap(), a);
        }
    }

    #[test]
    fn rejects_garbage() {
        assert!(Array::from_npy_bytes("t", b"hello").is_err());
        let mut b = Array::f32_2d(2, 2, vec![0.0; 4]).to_npy_bytes();
        b.truncate(b.len() - 1);
        let e = Array::from_npy_bytes("t", &b).unwrap_err().to_string();
        assert!(e.contains("expected 16 data bytes"), "{e}");
    }

    #[test]
    fn npz_roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npz");
        let a = Array::f32_2d(1, 2, vec![1.0, 2.0]);
        let t = Array {
            shape: vec![1],
            data: Data::Bool(vec![true]),
        };
        write_npz(&p, &[("observations", &a), ("terminals", &t)]).unwrap();
        let r = read_npz(&p).unwrap();
        assert_eq!(get(&p, &r, "observations").unwrap(), &a);
        assert_eq!(get(&p, &r, "terminals").unwrap(), &t);
        assert!(get(&p, &r, "qpos").is_err());
    }
}
