//! The model-file container, generic over the estimator: the one reader and writer of the
//! `GKPCAMDL` format, used by [`Model`](crate::Model) and, through `gkpca._core`, by every
//! Python estimator (`gkpca.save` / `gkpca.load`).
//!
//! A [`ModelFile`] is a JSON header (a [`serde_json`] object: `format`, `gkpca_version`,
//! `estimator`, `params`, `scalars`, optionally `motion`, plus the `arrays` descriptors,
//! `data_nbytes` and `data_crc32` the writer computes) and named arrays ([`ArrayData`]: `<f8`
//! or `<i8`, any shape) in the order they are stored. [`ModelFile::from_bytes`] makes every
//! check of the format (see the [module docs](crate::model)); [`ModelFile::to_bytes`] refuses
//! what the reader would refuse, so a written file always reads back.

use std::fs;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use ndarray::{Array1, Array2, ArrayD, IxDyn};
use serde_json::{Map, Value};

use crate::error::{GkpcaError, Result};

/// The eight bytes every model file starts with.
pub const MAGIC: [u8; 8] = *b"GKPCAMDL";
/// The format version this crate writes, and the newest it reads (version 1 files, without
/// the header checksum, are still read).
pub const FORMAT_VERSION: u32 = 2;
/// The largest JSON header accepted, in bytes (64 MiB).
pub const MAX_HEADER_LEN: u64 = 64 << 20;
/// Length of the fixed prefix common to every version: magic, version, header length.
pub const PREFIX_LEN: usize = 20;
/// The header's `"format"` value.
pub const FORMAT_NAME: &str = "gkpca-model";
/// The arrays of a learned pre-image (stored exactly when `params.preimage` is `"learned"`).
pub const LEARNED_ARRAYS: [&str; 3] = ["preimage_beta", "preimage_coef", "preimage_mean"];

/// Where the JSON header starts in a file of format `version`: after the common prefix, and
/// from version 2 on after the header's CRC-32 too.
///
/// # Example
/// ```
/// assert_eq!(gkpca::model::header_offset(1), 20);
/// assert_eq!(gkpca::model::header_offset(2), 24);
/// ```
pub fn header_offset(version: u32) -> usize {
    if version >= 2 {
        PREFIX_LEN + 4
    } else {
        PREFIX_LEN
    }
}

pub(crate) fn fmt_err(msg: impl Into<String>) -> GkpcaError {
    GkpcaError::Format(msg.into())
}

/// One stored array: 64-bit floats (`"<f8"`) or integers (`"<i8"`), any shape, C order.
///
/// # Example
/// ```
/// use gkpca::model::format::ArrayData;
/// let a = ArrayData::from(ndarray::array![[1.0, 2.0], [3.0, 4.0]]);
/// assert_eq!((a.dtype(), a.shape()), ("<f8", &[2usize, 2][..]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// `"<f8"`: finite 64-bit floats.
    F64(ArrayD<f64>),
    /// `"<i8"`: 64-bit integers.
    I64(ArrayD<i64>),
}

impl ArrayData {
    /// The dtype's name in the header: `"<f8"` or `"<i8"`.
    pub fn dtype(&self) -> &'static str {
        match self {
            ArrayData::F64(_) => "<f8",
            ArrayData::I64(_) => "<i8",
        }
    }
    /// The array's shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            ArrayData::F64(a) => a.shape(),
            ArrayData::I64(a) => a.shape(),
        }
    }
    /// The number of bytes the array takes in the data section (8 per element).
    pub fn nbytes(&self) -> usize {
        8 * self.shape().iter().product::<usize>()
    }
    /// The elements' little-endian bytes, in logical (C) order whatever the memory layout.
    fn write_le(&self, out: &mut Vec<u8>) {
        match self {
            ArrayData::F64(a) => a
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            ArrayData::I64(a) => a
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        }
    }
    /// Position and value of the first non-finite float, if any.
    fn first_non_finite(&self) -> Option<(usize, f64)> {
        match self {
            ArrayData::F64(a) => a.iter().copied().enumerate().find(|(_, x)| !x.is_finite()),
            ArrayData::I64(_) => None,
        }
    }
}

impl From<ArrayD<f64>> for ArrayData {
    fn from(a: ArrayD<f64>) -> Self {
        ArrayData::F64(a)
    }
}
impl From<Array2<f64>> for ArrayData {
    fn from(a: Array2<f64>) -> Self {
        ArrayData::F64(a.into_dyn())
    }
}
impl From<Array1<f64>> for ArrayData {
    fn from(a: Array1<f64>) -> Self {
        ArrayData::F64(a.into_dyn())
    }
}
impl From<Vec<i64>> for ArrayData {
    fn from(v: Vec<i64>) -> Self {
        ArrayData::I64(Array1::from(v).into_dyn())
    }
}

/// A model file in memory: the JSON header and the named arrays, of any estimator.
///
/// # Example
/// ```
/// use gkpca::model::format::{ArrayData, ModelFile};
/// let mut f = ModelFile::new("PCADenoiser");
/// f.params_mut().insert("n_components".into(), 1.into());
/// f.push("mean", ndarray::array![0.5, 1.5]).unwrap();
/// f.push("steps", vec![3i64, -1]).unwrap();
/// let back = ModelFile::from_bytes(&f.to_bytes().unwrap()).unwrap();
/// assert_eq!(back.estimator(), "PCADenoiser");
/// assert_eq!(back.array("steps"), Some(&ArrayData::from(vec![3i64, -1])));
/// assert_eq!(back.f64_1("mean").unwrap().to_vec(), vec![0.5, 1.5]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFile {
    header: Map<String, Value>,
    arrays: Vec<(String, ArrayData)>,
    version: u32,
}

impl ModelFile {
    /// An empty file for `estimator`: no parameters, scalars or arrays.
    pub fn new(estimator: &str) -> ModelFile {
        let mut header = Map::new();
        header.insert("format".into(), FORMAT_NAME.into());
        header.insert("gkpca_version".into(), env!("CARGO_PKG_VERSION").into());
        header.insert("estimator".into(), estimator.into());
        header.insert("params".into(), Value::Object(Map::new()));
        header.insert("scalars".into(), Value::Object(Map::new()));
        ModelFile {
            header,
            arrays: Vec::new(),
            version: FORMAT_VERSION,
        }
    }

    /// A file from a header object (`estimator`, `params`, `scalars`, optionally
    /// `gkpca_version` and `motion`; `format`, `arrays`, `data_nbytes` and `data_crc32` are
    /// ignored: the writer sets them) and arrays, in the order they are to be stored. Every
    /// check of the reader is made here.
    ///
    /// # Errors
    /// [`GkpcaError::Format`] naming the field or array the reader would refuse.
    ///
    /// # Example
    /// ```
    /// use gkpca::model::format::ModelFile;
    /// let h = serde_json::json!({"estimator": "X", "params": {}, "scalars": {"window": 0}});
    /// let err = ModelFile::from_parts(h, vec![]).unwrap_err();
    /// assert!(err.to_string().contains("scalars.window"));
    /// ```
    pub fn from_parts(header: Value, arrays: Vec<(String, ArrayData)>) -> Result<ModelFile> {
        let Value::Object(mut header) = header else {
            return Err(fmt_err("header is not a JSON object"));
        };
        for key in ["arrays", "data_nbytes", "data_crc32"] {
            header.remove(key);
        }
        header.insert("format".into(), FORMAT_NAME.into());
        header
            .entry("gkpca_version")
            .or_insert_with(|| env!("CARGO_PKG_VERSION").into());
        check_fields(&header)?;
        let mut f = ModelFile {
            header,
            arrays: Vec::with_capacity(arrays.len()),
            version: FORMAT_VERSION,
        };
        for (name, a) in arrays {
            f.push(&name, a)?;
        }
        check_learned(&f.header, |n| f.array(n).is_some())?;
        Ok(f)
    }

    /// [`ModelFile::from_parts`] with the header as JSON text.
    ///
    /// # Errors
    /// Text that is not a JSON object (or holds non-finite numbers); as
    /// [`ModelFile::from_parts`].
    ///
    /// # Example
    /// ```
    /// use gkpca::model::format::ModelFile;
    /// let f = ModelFile::from_json(r#"{"estimator": "X", "params": {}, "scalars": {}}"#, vec![]);
    /// assert_eq!(f.unwrap().estimator(), "X");
    /// assert!(ModelFile::from_json("[1]", vec![]).is_err());
    /// ```
    pub fn from_json(header_json: &str, arrays: Vec<(String, ArrayData)>) -> Result<ModelFile> {
        ModelFile::from_parts(Value::Object(parse_header(header_json.as_bytes())?), arrays)
    }

    /// The header as JSON text (keys sorted).
    pub fn header_json(&self) -> String {
        Value::Object(self.header.clone()).to_string()
    }

    /// The format version the file was read with ([`FORMAT_VERSION`] for a new file).
    pub fn version(&self) -> u32 {
        self.version
    }
    /// The whole header, as read (with the `arrays` descriptors) or as it will be written.
    pub fn header(&self) -> &Map<String, Value> {
        &self.header
    }
    /// The header's `estimator`.
    pub fn estimator(&self) -> &str {
        self.header["estimator"].as_str().expect("checked")
    }
    /// The header's `params` object.
    pub fn params(&self) -> &Map<String, Value> {
        self.object("params")
    }
    /// The header's `params` object, to change.
    pub fn params_mut(&mut self) -> &mut Map<String, Value> {
        self.object_mut("params")
    }
    /// The header's `scalars` object.
    pub fn scalars(&self) -> &Map<String, Value> {
        self.object("scalars")
    }
    /// The header's `scalars` object, to change.
    pub fn scalars_mut(&mut self) -> &mut Map<String, Value> {
        self.object_mut("scalars")
    }
    /// The header's `motion` entry (the skeleton the model was fitted on), if any.
    pub fn motion(&self) -> Option<&Value> {
        self.header.get("motion")
    }
    /// Sets (or with `None` removes) the header's `motion` entry.
    ///
    /// # Errors
    /// A value that is not an object of `joint_names` (strings), `fps` (finite, > 0) and
    /// `units` (a string), each optional.
    pub fn set_motion(&mut self, motion: Option<Value>) -> Result<()> {
        match motion {
            None => {
                self.header.remove("motion");
            }
            Some(m) => {
                check_motion(&m)?;
                self.header.insert("motion".into(), m);
            }
        }
        Ok(())
    }

    fn object(&self, key: &str) -> &Map<String, Value> {
        self.header[key].as_object().expect("checked")
    }
    fn object_mut(&mut self, key: &str) -> &mut Map<String, Value> {
        self.header
            .get_mut(key)
            .and_then(Value::as_object_mut)
            .expect("checked")
    }

    /// The arrays, in the order they are stored (of their offsets in the data section).
    pub fn arrays(&self) -> &[(String, ArrayData)] {
        &self.arrays
    }
    /// The arrays, taken out of the file.
    pub fn into_arrays(self) -> Vec<(String, ArrayData)> {
        self.arrays
    }
    /// The array `name`, if stored.
    pub fn array(&self, name: &str) -> Option<&ArrayData> {
        self.arrays.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }
    /// Appends an array (stored after the others).
    ///
    /// # Errors
    /// A name already stored, or a float array holding NaN or ±inf.
    pub fn push(&mut self, name: &str, array: impl Into<ArrayData>) -> Result<()> {
        let array = array.into();
        if self.array(name).is_some() {
            return Err(fmt_err(format!("array {name:?} is stored twice")));
        }
        if let Some((i, v)) = array.first_non_finite() {
            return Err(non_finite(name, i, v));
        }
        self.arrays.push((name.to_owned(), array));
        Ok(())
    }

    fn typed(&self, name: &str, dtype: &str, ndim: usize) -> Result<&ArrayData> {
        let a = self
            .array(name)
            .ok_or_else(|| fmt_err(format!("array {name:?} is missing")))?;
        if a.dtype() != dtype {
            return Err(fmt_err(format!(
                "array {name:?} has dtype {:?}; expected {dtype:?}",
                a.dtype()
            )));
        }
        if a.shape().len() != ndim {
            return Err(fmt_err(format!(
                "array {name:?} has shape {:?}; expected {ndim} dimension(s)",
                a.shape()
            )));
        }
        Ok(a)
    }

    /// The 1-D float array `name`.
    ///
    /// # Errors
    /// Missing, or of another dtype or dimension.
    pub fn f64_1(&self, name: &str) -> Result<Array1<f64>> {
        match self.typed(name, "<f8", 1)? {
            ArrayData::F64(a) => Ok(a.clone().into_dimensionality().expect("1-D")),
            ArrayData::I64(_) => unreachable!("dtype checked"),
        }
    }
    /// The 2-D float array `name`.
    ///
    /// # Errors
    /// Missing, or of another dtype or dimension.
    pub fn f64_2(&self, name: &str) -> Result<Array2<f64>> {
        match self.typed(name, "<f8", 2)? {
            ArrayData::F64(a) => Ok(a.clone().into_dimensionality().expect("2-D")),
            ArrayData::I64(_) => unreachable!("dtype checked"),
        }
    }
    /// The 1-D integer array `name`.
    ///
    /// # Errors
    /// Missing, or of another dtype or dimension.
    pub fn i64_1(&self, name: &str) -> Result<Vec<i64>> {
        match self.typed(name, "<i8", 1)? {
            ArrayData::I64(a) => Ok(a.iter().copied().collect()),
            ArrayData::F64(_) => unreachable!("dtype checked"),
        }
    }

    /// Reads and checks the model file at `path`. Errors name the file.
    ///
    /// # Errors
    /// [`GkpcaError::Io`] when the file cannot be read; [`GkpcaError::Format`] (`"<path>: not a
    /// valid gkpca model file: ..."`) for any check of [`ModelFile::from_bytes`].
    ///
    /// # Example
    /// ```
    /// let p = std::env::temp_dir().join(format!("gkpca-doc-mf-{}.gkpca", std::process::id()));
    /// std::fs::write(&p, b"GKPCAMDL\x09\0\0\0").unwrap();
    /// let err = gkpca::model::format::ModelFile::read(&p).unwrap_err().to_string();
    /// assert!(err.contains("truncated") && err.contains(&p.display().to_string()));
    /// # std::fs::remove_file(&p).unwrap();
    /// ```
    pub fn read(path: impl AsRef<Path>) -> Result<ModelFile> {
        let path = path.as_ref();
        let bytes = fs::read(path).map_err(|e| GkpcaError::Io {
            path: path.display().to_string(),
            reason: format!("cannot read model file: {e}"),
        })?;
        ModelFile::from_bytes(&bytes).map_err(|e| name_source(&path.display().to_string(), e))
    }

    /// Writes the file to `path` atomically ([`write_atomic`]).
    ///
    /// # Errors
    /// As [`ModelFile::to_bytes`]; [`GkpcaError::Io`] when the file cannot be written.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        write_atomic(path.as_ref(), &self.to_bytes()?)
    }

    /// The bytes of the file (format [`FORMAT_VERSION`]): the arrays in their order, the
    /// header with their descriptors, `data_nbytes` and `data_crc32`, keys sorted.
    ///
    /// # Errors
    /// A header that cannot be encoded (never for one that passed the checks).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut data = Vec::with_capacity(self.arrays.iter().map(|(_, a)| a.nbytes()).sum());
        let mut meta = Map::new();
        for (name, a) in &self.arrays {
            meta.insert(
                name.clone(),
                serde_json::json!({"dtype": a.dtype(), "shape": a.shape(), "offset": data.len()}),
            );
            a.write_le(&mut data);
        }
        let mut header = self.header.clone();
        header.insert("arrays".into(), Value::Object(meta));
        header.insert("data_nbytes".into(), data.len().into());
        header.insert("data_crc32".into(), crc32(&data).into());
        let hb = serde_json::to_vec(&Value::Object(header))
            .map_err(|e| fmt_err(format!("cannot encode the header: {e}")))?;
        let mut out = Vec::with_capacity(header_offset(FORMAT_VERSION) + hb.len() + data.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(hb.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32(&hb).to_le_bytes());
        out.extend_from_slice(&hb);
        out.extend_from_slice(&data);
        Ok(out)
    }

    /// Parses and checks the bytes of a model file: the magic, the version (a newer one is
    /// refused), the header length (at most [`MAX_HEADER_LEN`]), the header's CRC-32 (version
    /// 2), the JSON, the header's fields and their types, the `motion` entry, the scalars the
    /// format names (`window`, `kernel_params`, ...), the data section's length and CRC-32,
    /// every array's dtype, shape and bounds, that the arrays tile the data section, that
    /// float arrays are finite, and that a learned pre-image's arrays come with
    /// `params.preimage = "learned"` (and only then).
    ///
    /// # Errors
    /// [`GkpcaError::Format`] saying what is wrong and where (the field or array).
    ///
    /// # Example
    /// ```
    /// let mut blob = b"GKPCAMDL".to_vec();
    /// blob.extend_from_slice(&9u32.to_le_bytes());
    /// blob.extend_from_slice(&2u64.to_le_bytes());
    /// let err = gkpca::model::format::ModelFile::from_bytes(&blob).unwrap_err();
    /// assert!(err.to_string().contains("newer"));
    /// ```
    pub fn from_bytes(bytes: &[u8]) -> Result<ModelFile> {
        let (version, header, data) = split(bytes)?;
        let mut header = parse_header(header)?;
        check_fields(&header)?;
        let int = |key: &str| -> Result<u64> {
            header.get(key).and_then(Value::as_u64).ok_or_else(|| {
                fmt_err(format!(
                    "header field {key:?} is missing or not a non-negative integer"
                ))
            })
        };
        let nbytes = int("data_nbytes")?;
        let crc = int("data_crc32")?;
        if data.len() as u64 != nbytes {
            return Err(fmt_err(format!(
                "data section has {} bytes, header says {nbytes} (truncated?)",
                data.len()
            )));
        }
        if u64::from(crc32(data)) != crc {
            return Err(fmt_err(
                "data checksum mismatch (file corrupted or tampered with)",
            ));
        }
        let meta = match header.get("arrays") {
            Some(Value::Object(m)) => m.clone(),
            Some(_) => return Err(fmt_err("header field \"arrays\" is not an object")),
            None => return Err(fmt_err("header misses the field \"arrays\"")),
        };
        let mut descs = Vec::with_capacity(meta.len());
        for (name, m) in &meta {
            descs.push((describe(name, m, data.len())?, name.clone()));
        }
        // by offset, an empty array before a full one at the same offset
        descs.sort_by_key(|(d, _)| (d.offset, d.nbytes));
        let mut arrays = Vec::with_capacity(descs.len());
        let mut end = 0usize;
        let mut last: Option<(String, Vec<usize>)> = None;
        for (d, name) in descs {
            if d.offset != end {
                let what = if d.offset < end {
                    "overlaps the previous array"
                } else {
                    "leaves a gap before it"
                };
                let after = match &last {
                    Some((prev, shape)) => format!(", where array {prev:?} (shape {shape:?}) ends"),
                    None => String::new(),
                };
                return Err(fmt_err(format!(
                    "array {name:?} at offset {} {what} (expected offset {end}{after})",
                    d.offset
                )));
            }
            let size = d.nbytes;
            end = d.offset + size;
            let words = data[d.offset..end]
                .chunks_exact(8)
                .map(|c| <[u8; 8]>::try_from(c).expect("8 bytes"));
            let shape = IxDyn(&d.shape);
            let a = if d.float {
                let v: Vec<f64> = words.map(f64::from_le_bytes).collect();
                if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                    return Err(non_finite(&name, i, v[i]));
                }
                ArrayData::F64(ArrayD::from_shape_vec(shape, v).expect("size checked"))
            } else {
                let v: Vec<i64> = words.map(i64::from_le_bytes).collect();
                ArrayData::I64(ArrayD::from_shape_vec(shape, v).expect("size checked"))
            };
            last = Some((name.clone(), d.shape));
            arrays.push((name, a));
        }
        if end != data.len() {
            let after = match last {
                Some((name, shape)) => format!(" after array {name:?} (shape {shape:?})"),
                None => String::new(),
            };
            return Err(fmt_err(format!(
                "the arrays end at byte {end} of the {}-byte data section: the {} bytes{after} \
                 are unexplained (an array missing, or a shape too small)",
                data.len(),
                data.len() - end
            )));
        }
        check_learned(&header, |n| meta.contains_key(n))?;
        // `arrays` is in the order of the offsets: the writer's
        header.insert("arrays".into(), Value::Object(meta));
        Ok(ModelFile {
            header,
            arrays,
            version,
        })
    }
}

/// `"<source>: not a valid gkpca model file: <what>"` for a format error (an I/O error, which
/// names its path, is returned as it is).
///
/// # Example
/// ```
/// let e = gkpca::GkpcaError::Format("wrong magic bytes".into());
/// let e = gkpca::model::format::name_source("m.gkpca", e);
/// assert!(e.to_string().contains("m.gkpca: not a valid gkpca model file: wrong magic"));
/// ```
pub fn name_source(source: &str, e: GkpcaError) -> GkpcaError {
    match e {
        GkpcaError::Format(msg) => {
            GkpcaError::Format(format!("{source}: not a valid gkpca model file: {msg}"))
        }
        other @ GkpcaError::Io { .. } => other,
        other => GkpcaError::Format(format!("{source}: not a valid gkpca model file: {other}")),
    }
}

fn non_finite(name: &str, i: usize, v: f64) -> GkpcaError {
    fmt_err(format!(
        "array {name:?} holds a non-finite value ({v}) at flat index {i}"
    ))
}

/// The version, header bytes and data section of a file, with the prefix and the header
/// checksum checked.
fn split(bytes: &[u8]) -> Result<(u32, &[u8], &[u8])> {
    if bytes.len() < PREFIX_LEN {
        return Err(fmt_err(format!(
            "truncated ({} bytes; the fixed prefix alone is {PREFIX_LEN})",
            bytes.len()
        )));
    }
    if bytes[..8] != MAGIC {
        return Err(fmt_err("wrong magic bytes (not a gkpca model file)"));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version > FORMAT_VERSION {
        return Err(fmt_err(format!(
            "format version {version} is newer than this gkpca supports ({FORMAT_VERSION}); \
             upgrade gkpca"
        )));
    }
    if version < 1 {
        return Err(fmt_err(format!("unknown format version {version}")));
    }
    let hlen = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let start = header_offset(version);
    if bytes.len() < start {
        return Err(fmt_err(format!(
            "truncated ({} bytes; the fixed prefix alone is {start})",
            bytes.len()
        )));
    }
    if hlen > MAX_HEADER_LEN || hlen > (bytes.len() - start) as u64 {
        return Err(fmt_err(format!(
            "truncated or corrupt header (length {hlen}, file {} bytes)",
            bytes.len()
        )));
    }
    let hend = start + hlen as usize;
    if version >= 2 {
        let stored = u32::from_le_bytes(bytes[20..24].try_into().expect("4 bytes"));
        if crc32(&bytes[start..hend]) != stored {
            return Err(fmt_err(
                "header checksum mismatch (file corrupted or tampered with)",
            ));
        }
    }
    Ok((version, &bytes[start..hend], &bytes[hend..]))
}

fn parse_header(raw: &[u8]) -> Result<Map<String, Value>> {
    match serde_json::from_slice(raw) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) => Err(fmt_err("header is not a JSON object")),
        Err(e) => Err(fmt_err(format!("header is not valid JSON ({e})"))),
    }
}

/// The header's fields every reader relies on: `format`, `estimator`, `params`, `scalars`,
/// `motion`, and the scalars the format names.
fn check_fields(h: &Map<String, Value>) -> Result<()> {
    match h.get("format") {
        Some(Value::String(s)) if s == FORMAT_NAME => {}
        Some(v) => {
            return Err(fmt_err(format!(
                "header field \"format\" is {v}, not \"{FORMAT_NAME}\""
            )));
        }
        None => return Err(fmt_err("header misses the field \"format\"")),
    }
    if !h.get("estimator").is_some_and(Value::is_string) {
        return Err(fmt_err(
            "header field \"estimator\" is missing or not a string",
        ));
    }
    for key in ["params", "scalars"] {
        match h.get(key) {
            Some(Value::Object(_)) => {}
            Some(_) => return Err(fmt_err(format!("header field {key:?} is not an object"))),
            None => return Err(fmt_err(format!("header misses the field {key:?}"))),
        }
    }
    if let Some(m) = h.get("motion") {
        check_motion(m)?;
    }
    check_scalars(h["scalars"].as_object().expect("checked"))
}

/// The scalars whose meaning the format fixes: `window` an integer >= 1; `kernel_params` an
/// object with `kernel` a string, `degree` an integer in [1, 2^31), `sigma`, `gamma` and
/// `coef0` numbers; `k_mean`, `preimage_sigma`, `preimage_alpha` numbers (each optional).
fn check_scalars(s: &Map<String, Value>) -> Result<()> {
    if let Some(w) = s.get("window")
        && w.as_u64().is_none_or(|n| n < 1)
    {
        return Err(fmt_err(format!(
            "header field scalars.window must be an integer >= 1, got {w}"
        )));
    }
    let number = |v: Option<&Value>, what: &str| match v {
        Some(v) if !v.is_number() => {
            Err(fmt_err(format!("header field {what} is not a number: {v}")))
        }
        _ => Ok(()),
    };
    for key in ["k_mean", "preimage_sigma", "preimage_alpha"] {
        number(s.get(key), &format!("scalars.{key}"))?;
    }
    let Some(kp) = s.get("kernel_params") else {
        return Ok(());
    };
    let Value::Object(kp) = kp else {
        return Err(fmt_err(
            "header field scalars.kernel_params is not an object",
        ));
    };
    if !kp.get("kernel").is_some_and(Value::is_string) {
        return Err(fmt_err(
            "header field scalars.kernel_params.kernel is missing or not a string",
        ));
    }
    if let Some(d) = kp.get("degree")
        && !d.as_u64().is_some_and(|d| (1..1 << 31).contains(&d))
    {
        return Err(fmt_err(format!(
            "header field scalars.kernel_params.degree must be an integer in [1, 2^31), got {d}"
        )));
    }
    for key in ["sigma", "gamma", "coef0"] {
        number(kp.get(key), &format!("scalars.kernel_params.{key}"))?;
    }
    Ok(())
}

/// A learned pre-image's arrays are stored exactly when `params.preimage` is `"learned"`.
fn check_learned(h: &Map<String, Value>, has: impl Fn(&str) -> bool) -> Result<()> {
    let n = LEARNED_ARRAYS.iter().filter(|k| has(k)).count();
    let says = h["params"].get("preimage") == Some(&Value::from("learned"));
    if n > 0 && !says {
        return Err(fmt_err(
            "header field params.preimage is missing or not \"learned\", but the file holds a \
             learned pre-image",
        ));
    }
    if says && n < LEARNED_ARRAYS.len() {
        return Err(fmt_err(
            "header field params.preimage is \"learned\", but the learned pre-image's arrays are \
             missing (preimage_beta, preimage_coef, preimage_mean)",
        ));
    }
    Ok(())
}

/// Checks a header `motion` entry: an object whose `joint_names` is a list of strings, `fps` a
/// finite number > 0 and `units` a string (each optional).
pub(crate) fn check_motion(m: &Value) -> Result<()> {
    let Value::Object(o) = m else {
        return Err(fmt_err("header field \"motion\" is not an object"));
    };
    if let Some(n) = o.get("joint_names")
        && !n.as_array().is_some_and(|a| a.iter().all(Value::is_string))
    {
        return Err(fmt_err(
            "header field motion.joint_names is not a list of strings",
        ));
    }
    if let Some(f) = o.get("fps")
        && !f.as_f64().is_some_and(|v| v.is_finite() && v > 0.0)
    {
        return Err(fmt_err(format!(
            "header field motion.fps must be a finite number > 0, got {f}"
        )));
    }
    if let Some(u) = o.get("units")
        && !u.is_string()
    {
        return Err(fmt_err(format!(
            "header field motion.units is not a string: {u}"
        )));
    }
    Ok(())
}

/// One array's description in the header, checked against the data section's length.
struct Desc {
    float: bool,
    shape: Vec<usize>,
    offset: usize,
    nbytes: usize,
}

fn describe(name: &str, m: &Value, data_len: usize) -> Result<Desc> {
    let bad = || fmt_err(format!("array {name:?} has a malformed description {m}"));
    let float = match m.get("dtype").and_then(Value::as_str) {
        Some("<f8") => true,
        Some("<i8") => false,
        Some(other) => {
            return Err(fmt_err(format!(
                "array {name:?} has dtype {other:?}; expected \"<f8\" or \"<i8\""
            )));
        }
        None => return Err(bad()),
    };
    let shape = m
        .get("shape")
        .and_then(Value::as_array)
        .ok_or_else(bad)?
        .iter()
        .map(|s| s.as_u64().and_then(|s| usize::try_from(s).ok()))
        .collect::<Option<Vec<usize>>>()
        .ok_or_else(|| fmt_err(format!("array {name:?}: bad shape in {m}")))?;
    let offset = m
        .get("offset")
        .and_then(Value::as_u64)
        .and_then(|o| usize::try_from(o).ok())
        .ok_or_else(|| fmt_err(format!("array {name:?}: bad offset in {m}")))?;
    if offset % 8 != 0 {
        return Err(fmt_err(format!(
            "array {name:?}: offset {offset} is not a multiple of 8"
        )));
    }
    let nbytes = shape
        .iter()
        .try_fold(8usize, |acc, &s| acc.checked_mul(s))
        .ok_or_else(|| fmt_err(format!("array {name:?}: shape {shape:?} is too large")))?;
    if offset.checked_add(nbytes).is_none_or(|end| end > data_len) {
        return Err(fmt_err(format!(
            "array {name:?} (shape {shape:?}, offset {offset}) runs past the end of the data \
             section ({data_len} bytes)"
        )));
    }
    Ok(Desc {
        float,
        shape,
        offset,
        nbytes,
    })
}

/// Writes `data` to `path` through a new temporary file in the same folder and a rename, so
/// readers never see a partial file; the temporary file is removed on failure.
///
/// # Example
/// ```
/// let dir = std::env::temp_dir().join(format!("gkpca-doc-atomic-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// gkpca::model::write_atomic(&dir.join("x.bin"), b"abc").unwrap();
/// assert_eq!(std::fs::read(dir.join("x.bin")).unwrap(), b"abc");
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let io = |e: std::io::Error, what: &str| GkpcaError::Io {
        path: path.display().to_string(),
        reason: format!("{what}: {e}"),
    };
    let name = path
        .file_name()
        .ok_or_else(|| GkpcaError::Io {
            path: path.display().to_string(),
            reason: "not a file path".into(),
        })?
        .to_string_lossy();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let tmp = dir.join(format!(
        ".{name}.{}.{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| io(e, "cannot create a temporary file"))?;
        f.write_all(data).map_err(|e| io(e, "cannot write"))?;
        f.sync_all().map_err(|e| io(e, "cannot sync"))?;
        drop(f);
        fs::rename(&tmp, path).map_err(|e| io(e, "cannot rename the temporary file"))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// CRC-32 of `data` (the IEEE polynomial, reflected: the checksum of zlib, PNG and Python's
/// `zlib.crc32`), table-driven.
///
/// # Example
/// ```
/// assert_eq!(gkpca::model::crc32(b"123456789"), 0xCBF4_3926);
/// assert_eq!(gkpca::model::crc32(b""), 0);
/// ```
pub fn crc32(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut c = !0u32;
    for &b in data {
        c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_zlib() {
        // zlib.crc32(b"The quick brown fox jumps over the lazy dog") == 0x414FA339
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

    #[test]
    fn arrays_keep_their_order_dtype_and_shape() {
        let mut f = ModelFile::new("X");
        f.push(
            "b",
            ArrayD::from_shape_vec(IxDyn(&[2, 0, 3]), vec![]).unwrap(),
        )
        .unwrap();
        f.push("a", vec![i64::MIN, 0, i64::MAX]).unwrap();
        f.push("c", ndarray::array![[1.5, -0.0], [f64::MAX, 2.0]])
            .unwrap();
        let back = ModelFile::from_bytes(&f.to_bytes().unwrap()).unwrap();
        assert_eq!(back.arrays(), f.arrays());
        assert!(f.push("a", vec![1i64]).is_err());
        assert!(f.push("nan", ndarray::array![f64::NAN]).is_err());
    }
}
