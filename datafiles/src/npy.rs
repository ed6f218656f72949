//! `.npy` / `.npz` arrays through `npyz` (NumPy format 1.0 to 3.0 read, 1.0 written; C order,
//! little endian). Four element types are supported, the ones the project's files use:
//! float32 (`<f4`), float64 (`<f8`), bool (`|b1`) and int64 (`<i8`).

use std::fs::File;
use std::io::{BufReader, Read, Seek, Write};
use std::path::Path;

use npyz::WriterBuilder;
use npyz::npz::{NpzArchive, NpzWriter};

/// Errors reading or writing arrays; each names the file and the array.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// I/O failure (including a file that is not a zip archive).
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a readable zip archive (truncated, or not an `.npz` at all).
    #[error("{path}: expected a .npz (zip) archive, found {why}")]
    Archive {
        /// File.
        path: String,
        /// What the zip reader found.
        why: String,
    },
    /// Not a valid `.npy` stream.
    #[error("{name}: bad .npy data: {why}")]
    Format {
        /// `FILE` or `FILE:ARRAY`.
        name: String,
        /// The array inside an `.npz`; `None` for a bare `.npy`.
        array: Option<String>,
        /// Reason.
        why: String,
    },
    /// An array is missing from an `.npz`.
    #[error("{path}: no array named '{name}' (arrays in file: {present})")]
    Missing {
        /// File.
        path: String,
        /// Array.
        name: String,
        /// The arrays the file has, comma-separated.
        present: String,
    },
    /// An array has the wrong dtype, shape or contents for its role.
    #[error("{path}: array `{field}`: expected {expected}, found {found}")]
    Field {
        /// File.
        path: String,
        /// Array.
        field: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
}

impl NpyError {
    /// A [`NpyError::Field`].
    pub fn field(
        path: &Path,
        field: &str,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        NpyError::Field {
            path: path.display().to_string(),
            field: field.to_string(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }
}

fn io_err(path: &Path, source: std::io::Error) -> NpyError {
    NpyError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Where a `.npy` stream comes from, for its errors: a file, or an array inside an `.npz`.
struct Origin {
    name: String,
    array: Option<String>,
}

impl Origin {
    fn file(name: &str) -> Origin {
        Origin {
            name: name.to_string(),
            array: None,
        }
    }

    fn member(path: &Path, array: &str) -> Origin {
        Origin {
            name: format!("{}:{array}", path.display()),
            array: Some(array.to_string()),
        }
    }

    fn error(&self, why: String) -> NpyError {
        NpyError::Format {
            name: self.name.clone(),
            array: self.array.clone(),
            why,
        }
    }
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

impl Data {
    /// The NumPy type string (`<f4`, `<f8`, `|b1`, `<i8`).
    pub fn descr(&self) -> &'static str {
        match self {
            Data::F32(_) => "<f4",
            Data::F64(_) => "<f8",
            Data::Bool(_) => "|b1",
            Data::I64(_) => "<i8",
        }
    }

    fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::F64(v) => v.len(),
            Data::Bool(v) => v.len(),
            Data::I64(v) => v.len(),
        }
    }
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

    /// A 1-d array of `data`.
    pub fn vector(data: Data) -> Self {
        Array {
            shape: vec![data.len()],
            data,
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

    /// The elements as f32 when the dtype is float32 or float64 (narrowed), else `None`.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        match &self.data {
            Data::F32(v) => Some(v.clone()),
            Data::F64(v) => Some(v.iter().map(|&x| x as f32).collect()),
            _ => None,
        }
    }

    /// Serialises as a `.npy` byte stream (format 1.0, data 64-byte aligned as NumPy writes it).
    pub fn to_npy_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        self.write_npy_to(&mut out)
            .expect("writing to a Vec cannot fail");
        out
    }

    fn write_npy_to<W: Write>(&self, w: W) -> std::io::Result<()> {
        let shape: Vec<u64> = self.shape.iter().map(|&d| d as u64).collect();
        fn put<T: npyz::Serialize + npyz::AutoSerialize + Copy, W: Write>(
            w: W,
            shape: &[u64],
            v: &[T],
        ) -> std::io::Result<()> {
            let mut out = npyz::WriteOptions::new()
                .default_dtype()
                .shape(shape)
                .writer(w)
                .begin_nd()?;
            out.extend(v.iter().copied())?;
            out.finish()
        }
        match &self.data {
            Data::F32(v) => put(w, &shape, v),
            Data::F64(v) => put(w, &shape, v),
            Data::Bool(v) => put(w, &shape, v),
            Data::I64(v) => put(w, &shape, v),
        }
    }

    /// Parses a `.npy` byte stream; `name` labels errors.
    pub fn from_npy_bytes(name: &str, b: &[u8]) -> Result<Self, NpyError> {
        let origin = Origin::file(name);
        Self::from_npy(&origin, guarded(&origin, b)?)
    }

    fn from_npy<R: Read>(origin: &Origin, npy: npyz::NpyFile<R>) -> Result<Self, NpyError> {
        let err = |why: String| origin.error(why);
        if npy.order() != npyz::Order::C {
            return Err(err("fortran_order arrays are not supported".into()));
        }
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        let descr = descr_of(&npy.dtype());
        let data = match descr.as_str() {
            "<f4" => npy.into_vec().map(Data::F32),
            "<f8" => npy.into_vec().map(Data::F64),
            "|b1" => npy.into_vec().map(Data::Bool),
            "<i8" => npy.into_vec().map(Data::I64),
            other => {
                return Err(err(format!(
                    "dtype '{other}' not supported (expected <f4, <f8, |b1 or <i8)"
                )));
            }
        }
        .map_err(|e| err(format!("data for shape {shape:?}: {e}")))?;
        let n: usize = shape.iter().product();
        if data.len() != n {
            return Err(err(format!(
                "expected {n} elements for shape {shape:?}, found {}",
                data.len()
            )));
        }
        Ok(Array { shape, data })
    }
}

/// The longest `.npy` header read. NumPy writes a few hundred bytes at most for the arrays of this
/// project; format 1.0 allows 65,535.
pub const MAX_HEADER_BYTES: usize = 65_535;

/// The most opening brackets a header may hold: NumPy writes two (the dict and its shape
/// tuple) for every plain dtype; a structured dtype has more and is refused later by name.
const MAX_HEADER_BRACKETS: usize = 4;

/// A `.npy` stream whose header [`guarded`] checked, with those bytes put back in front.
type Guarded<R> = npyz::NpyFile<std::io::Chain<std::io::Cursor<Vec<u8>>, R>>;

/// Reads the magic, version and header of a `.npy` stream and checks the header before `npyz`
/// parses it: ASCII, at most [`MAX_HEADER_BYTES`], at most four opening brackets. `npyz`'s
/// Python-literal parser backtracks exponentially in the brackets of a malformed header (the
/// `npz` fuzz target found a 305-byte header of nested `[` and a 282-byte one of `{{` pairs that
/// each ran for minutes), so such headers never reach it.
/// Returns the stream with the checked bytes put back in front.
fn guarded<R: Read>(origin: &Origin, mut r: R) -> Result<Guarded<R>, NpyError> {
    let err = |why: String| origin.error(why);
    let mut prefix = vec![0u8; 10];
    r.read_exact(&mut prefix)
        .map_err(|e| err(format!("reading the magic and header length: {e}")))?;
    if &prefix[..6] != b"\x93NUMPY" {
        return Err(err("missing \\x93NUMPY magic".into()));
    }
    let len = match prefix[6] {
        1 => u16::from_le_bytes([prefix[8], prefix[9]]) as usize,
        2 | 3 => {
            let mut more = [0u8; 2];
            r.read_exact(&mut more)
                .map_err(|e| err(format!("reading the header length: {e}")))?;
            prefix.extend_from_slice(&more);
            u32::from_le_bytes([prefix[8], prefix[9], more[0], more[1]]) as usize
        }
        v => return Err(err(format!("format version {v}: expected 1, 2 or 3"))),
    };
    if len > MAX_HEADER_BYTES {
        return Err(err(format!(
            "a header of {len} bytes: expected at most {MAX_HEADER_BYTES}"
        )));
    }
    let start = prefix.len();
    prefix.resize(start + len, 0);
    r.read_exact(&mut prefix[start..])
        .map_err(|e| err(format!("reading the {len}-byte header: {e}")))?;
    let mut brackets = 0usize;
    for &b in &prefix[start..] {
        if !b.is_ascii() {
            return Err(err("a header with non-ASCII bytes".into()));
        }
        brackets += usize::from(matches!(b, b'(' | b'[' | b'{'));
    }
    if brackets > MAX_HEADER_BRACKETS {
        return Err(err(format!(
            "a header with {brackets} opening brackets: expected at most {MAX_HEADER_BRACKETS} \
             (a plain dtype's dict and shape have 2)"
        )));
    }
    // npyz multiplies the dimensions unchecked (its strides), so a shape whose non-zero
    // dimensions overflow 64 bits must not reach it (the `npz` fuzz target found
    // `(0, 2, 11111111111111111111)`: no elements, yet an overflowing stride).
    let header = String::from_utf8_lossy(&prefix[start..]);
    let Some(dims) = shape_of(&header) else {
        return Err(err(
            "a header without a shape tuple of integers (as NumPy writes `'shape': (..)`)".into(),
        ));
    };
    let fits = dims
        .iter()
        .filter(|&&d| d != 0)
        .try_fold(1u64, |acc, &d| acc.checked_mul(d))
        .is_some();
    if !fits {
        return Err(err(format!(
            "shape {dims:?}: expected dimensions whose product fits in 64 bits"
        )));
    }
    npyz::NpyFile::new(std::io::Cursor::new(prefix).chain(r)).map_err(|e| err(e.to_string()))
}

/// The dimensions of a header's `'shape': (a, b, ...)` tuple, `None` when it has none that reads
/// as decimal integers (npyz then never sees the header).
fn shape_of(header: &str) -> Option<Vec<u64>> {
    let at = header
        .find("'shape'")
        .or_else(|| header.find("\"shape\""))?;
    let rest = &header[at + "'shape'".len()..];
    let open = rest.find('(')?;
    if !rest[..open]
        .chars()
        .all(|c| c == ':' || c.is_ascii_whitespace())
    {
        return None;
    }
    let close = open + rest[open..].find(')')?;
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.parse::<u64>().ok())
        .collect()
}

/// `<f4` for a plain dtype; NumPy's repr for any other (structured, ...).
fn descr_of(dtype: &npyz::DType) -> String {
    match dtype {
        npyz::DType::Plain(ts) => ts.to_string(),
        other => other.descr(),
    }
}

/// Writes one `.npy` file, atomically.
pub fn write_npy(path: &Path, a: &Array) -> Result<(), NpyError> {
    crate::write_atomic_with(path, |w| a.write_npy_to(w)).map_err(|e| io_err(path, e))
}

/// Reads one `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array, NpyError> {
    let f = File::open(path).map_err(|e| io_err(path, e))?;
    let origin = Origin::file(&path.display().to_string());
    Array::from_npy(&origin, guarded(&origin, BufReader::new(f))?)
}

/// Writes a compressed `.npz` (`np.savez_compressed` layout: deflate, one `NAME.npy` member per
/// array, in the given order), atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, &Array)]) -> Result<(), NpyError> {
    crate::write_atomic_with(path, |w| {
        let mut npz = NpzWriter::new(w);
        let opts = zip::write::FileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            // Datasets exceed 4 GiB only for very large runs; allow it rather than fail.
            .large_file(true);
        for (name, a) in arrays {
            npz.zip_writer()
                .start_file(npyz::npz::file_name_from_array_name(name), opts)
                .map_err(std::io::Error::other)?;
            a.write_npy_to(npz.zip_writer())?;
        }
        npz.zip_writer()
            .finish()
            .map_err(std::io::Error::other)?
            .flush()
    })
    .map_err(|e| io_err(path, e))
}

/// An open `.npz` whose arrays are read on demand (a dataset's `qpos` is not read when only its
/// `observations` are wanted).
pub struct Npz<R: Read + Seek = BufReader<File>> {
    path: std::path::PathBuf,
    archive: NpzArchive<R>,
    names: Vec<String>,
}

impl Npz {
    /// Opens `path` and lists its arrays.
    pub fn open(path: &Path) -> Result<Npz, NpyError> {
        let file = File::open(path).map_err(|e| io_err(path, e))?;
        Npz::from_reader(path, BufReader::new(file))
    }
}

impl<R: Read + Seek> Npz<R> {
    /// Reads an archive from `reader` (e.g. a `Cursor` over bytes); `path` labels errors.
    pub fn from_reader(path: &Path, reader: R) -> Result<Npz<R>, NpyError> {
        let mut archive = NpzArchive::new(reader).map_err(|e| match e.kind() {
            std::io::ErrorKind::InvalidData | std::io::ErrorKind::UnexpectedEof => {
                NpyError::Archive {
                    path: path.display().to_string(),
                    why: e.to_string(),
                }
            }
            _ => io_err(path, e),
        })?;
        // `array_names` follows a hash map; list the members by index to keep archive order.
        let zip = archive.zip_archive();
        let mut names = Vec::with_capacity(zip.len());
        for k in 0..zip.len() {
            let member = zip.by_index_raw(k).map_err(|e| io_err(path, e.into()))?;
            if let Some(n) = npyz::npz::array_name_from_file_name(member.name()) {
                names.push(n.to_string());
            }
        }
        Ok(Npz {
            path: path.to_path_buf(),
            archive,
            names,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Array names, in archive order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// True when the file has array `name`.
    pub fn has(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    fn missing(&self, name: &str) -> NpyError {
        NpyError::Missing {
            path: self.path.display().to_string(),
            name: name.to_string(),
            present: self.names.join(", "),
        }
    }

    fn open_array(&mut self, name: &str) -> Result<Guarded<zip::read::ZipFile<'_>>, NpyError> {
        if !self.has(name) {
            return Err(self.missing(name));
        }
        let origin = Origin::member(&self.path, name);
        let path = self.path.clone();
        let file_name = npyz::npz::file_name_from_array_name(name);
        match self.archive.zip_archive().by_name(&file_name) {
            Ok(member) => guarded(&origin, member),
            // Listed (`has` above) under a name that does not map back to its member.
            Err(zip::result::ZipError::FileNotFound) => {
                Err(origin.error(format!("no member {file_name} for this array")))
            }
            Err(zip::result::ZipError::Io(e)) => Err(io_err(&path, e)),
            Err(e) => Err(origin.error(e.to_string())),
        }
    }

    /// The shape of array `name`, read from its header only.
    pub fn shape(&mut self, name: &str) -> Result<Vec<usize>, NpyError> {
        Ok(self
            .open_array(name)?
            .shape()
            .iter()
            .map(|&d| d as usize)
            .collect())
    }

    /// Reads array `name`.
    pub fn array(&mut self, name: &str) -> Result<Array, NpyError> {
        let origin = Origin::member(&self.path, name);
        let npy = self.open_array(name)?;
        Array::from_npy(&origin, npy)
    }

    /// Reads array `name`, which must be float32 with `ndim` dimensions: its elements and shape.
    /// Errors name the array, the dtype or shape expected and the one found.
    pub fn f32_array(
        &mut self,
        name: &str,
        ndim: usize,
    ) -> Result<(Vec<f32>, Vec<usize>), NpyError> {
        self.typed(name, ndim, "float32 ('<f4')", |d| match d {
            Data::F32(v) => Ok(v),
            other => Err(other),
        })
    }

    /// Reads array `name`, which must be bool with `ndim` dimensions.
    pub fn bool_array(
        &mut self,
        name: &str,
        ndim: usize,
    ) -> Result<(Vec<bool>, Vec<usize>), NpyError> {
        self.typed(name, ndim, "bool ('|b1')", |d| match d {
            Data::Bool(v) => Ok(v),
            other => Err(other),
        })
    }

    fn typed<T>(
        &mut self,
        name: &str,
        ndim: usize,
        dtype: &str,
        take: impl FnOnce(Data) -> Result<Vec<T>, Data>,
    ) -> Result<(Vec<T>, Vec<usize>), NpyError> {
        let path = self.path.clone();
        let origin = Origin::member(&path, name);
        let npy = self.open_array(name)?;
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        if shape.len() != ndim {
            return Err(NpyError::field(
                &path,
                name,
                format!("a {ndim}-D array"),
                format!("shape {shape:?}"),
            ));
        }
        let descr = descr_of(&npy.dtype());
        if !["<f4", "<f8", "|b1", "<i8"].contains(&descr.as_str()) {
            return Err(NpyError::field(
                &path,
                name,
                format!("dtype {dtype}"),
                format!("dtype '{descr}'"),
            ));
        }
        let a = Array::from_npy(&origin, npy)?;
        take(a.data).map(|v| (v, shape)).map_err(|d| {
            NpyError::field(
                &path,
                name,
                format!("dtype {dtype}"),
                format!("dtype '{}'", d.descr()),
            )
        })
    }
}

/// Reads every array of an `.npz`, in archive order.
pub fn read_npz(path: &Path) -> Result<Vec<(String, Array)>, NpyError> {
    let mut npz = Npz::open(path)?;
    let names = npz.names().to_vec();
    names
        .into_iter()
        .map(|n| npz.array(&n).map(|a| (n, a)))
        .collect()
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
            present: arrays
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
}
