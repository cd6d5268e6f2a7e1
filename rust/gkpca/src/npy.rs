//! Minimal NPY files: reading and writing a 2-D float64 matrix (poses × values), the format
//! NumPy's `np.save` / `np.load` use, so native tools exchange pose matrices with Python.
//!
//! Reading accepts format versions 1.0, 2.0 and 3.0, dtype `<f8` or `>f8`, C or Fortran
//! order, and 2-D shapes only. Writing produces version 1.0 (2.0 for a header too long for
//! 1.0), `<f8`, C order, written atomically. Anything else is a [`GkpcaError::Format`] that
//! says what is wrong.

use std::path::Path;

use ndarray::{Array2, ArrayView2, ShapeBuilder};

use crate::error::{GkpcaError, Result};
use crate::model::write_atomic;

const NPY_MAGIC: &[u8; 6] = b"\x93NUMPY";

fn err(msg: impl Into<String>) -> GkpcaError {
    GkpcaError::Format(format!("npy: {}", msg.into()))
}

/// Parses the bytes of an `.npy` file holding a 2-D float64 matrix.
///
/// # Example
/// ```
/// use ndarray::array;
/// let a = array![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
/// let bytes = gkpca::npy::to_bytes(a.view());
/// assert_eq!(gkpca::npy::from_bytes(&bytes).unwrap(), a);
/// assert!(gkpca::npy::from_bytes(&bytes[..bytes.len() - 1]).is_err());
/// ```
pub fn from_bytes(bytes: &[u8]) -> Result<Array2<f64>> {
    if bytes.len() < 10 || &bytes[..6] != NPY_MAGIC {
        return Err(err("not an NPY file (missing the \\x93NUMPY magic)"));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (hlen, start): (usize, usize) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(err("truncated header"));
            }
            (
                u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize,
                12,
            )
        }
        _ => {
            return Err(err(format!(
                "unsupported NPY format version {major}.{minor} (1.0, 2.0 and 3.0 are read)"
            )));
        }
    };
    let end = start
        .checked_add(hlen)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| err(format!("truncated header ({hlen} bytes announced)")))?;
    let header =
        std::str::from_utf8(&bytes[start..end]).map_err(|_| err("the header is not text"))?;
    let h = parse_header(header)?;
    if h.shape.len() != 2 {
        return Err(err(format!(
            "expected a 2-D matrix (poses × values), got shape {:?}",
            h.shape
        )));
    }
    let (r, c) = (h.shape[0], h.shape[1]);
    let n = r
        .checked_mul(c)
        .filter(|n| n.checked_mul(8).is_some())
        .ok_or_else(|| err(format!("shape {:?} is too large", h.shape)))?;
    let body = &bytes[end..];
    if body.len() != n * 8 {
        return Err(err(format!(
            "data has {} bytes, shape ({r}, {c}) of float64 needs {} (truncated?)",
            body.len(),
            n * 8
        )));
    }
    let conv: fn([u8; 8]) -> f64 = if h.big_endian {
        f64::from_be_bytes
    } else {
        f64::from_le_bytes
    };
    let v: Vec<f64> = body
        .chunks_exact(8)
        .map(|w| conv(w.try_into().expect("8 bytes")))
        .collect();
    let a = if h.fortran {
        Array2::from_shape_vec((r, c).f(), v)
    } else {
        Array2::from_shape_vec((r, c), v)
    }
    .expect("size checked");
    Ok(a.as_standard_layout().into_owned())
}

/// Reads an `.npy` file holding a 2-D float64 matrix. Errors name the file.
///
/// # Example
/// ```
/// let dir = std::env::temp_dir().join(format!("gkpca-doc-npy-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let a = ndarray::array![[1.5, -2.0]];
/// gkpca::npy::write(dir.join("a.npy"), a.view()).unwrap();
/// assert_eq!(gkpca::npy::read(dir.join("a.npy")).unwrap(), a);
/// # std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn read(path: impl AsRef<Path>) -> Result<Array2<f64>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| GkpcaError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    from_bytes(&bytes).map_err(|e| match e {
        GkpcaError::Format(m) => GkpcaError::Format(format!("{}: {m}", path.display())),
        other => other,
    })
}

/// The bytes of an `.npy` file (version 1.0, `<f8`, C order) holding `a`.
///
/// # Example
/// ```
/// let bytes = gkpca::npy::to_bytes(ndarray::array![[1.0]].view());
/// assert_eq!(&bytes[..6], b"\x93NUMPY");
/// assert_eq!(bytes.len() % 64, 8); // header padded to 64 bytes, then one float64
/// ```
pub fn to_bytes(a: ArrayView2<'_, f64>) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}",
        a.nrows(),
        a.ncols()
    );
    // magic + version + length field + dict + padding + '\n' is a multiple of 64.
    let mut out = Vec::with_capacity(128 + a.len() * 8);
    let (version, len_field) = if dict.len() + 1 + 10 <= 65535 {
        (1u8, 2usize)
    } else {
        (2u8, 4usize)
    };
    let pre = 6 + 2 + len_field;
    let total = (pre + dict.len() + 1).div_ceil(64) * 64;
    let hlen = total - pre;
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[version, 0]);
    if version == 1 {
        out.extend_from_slice(&(hlen as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(hlen as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    out.resize(total - 1, b' ');
    out.push(b'\n');
    for v in a.iter() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes `a` to an `.npy` file atomically (temporary file and rename).
///
/// # Errors
/// [`GkpcaError::Io`] when the file cannot be written.
pub fn write(path: impl AsRef<Path>, a: ArrayView2<'_, f64>) -> Result<()> {
    write_atomic(path.as_ref(), &to_bytes(a))
}

#[derive(Debug)]
struct Header {
    big_endian: bool,
    fortran: bool,
    shape: Vec<usize>,
}

/// Parses the Python dict literal NumPy writes: `{'descr': '<f8', 'fortran_order': False,
/// 'shape': (3, 4), }`.
fn parse_header(h: &str) -> Result<Header> {
    let body = h
        .trim()
        .strip_prefix('{')
        .and_then(|s| s.strip_suffix('}'))
        .ok_or_else(|| err(format!("malformed header {h:?}")))?;
    let mut descr = None;
    let mut fortran = None;
    let mut shape = None;
    let mut rest = body.trim();
    while !rest.is_empty() {
        let (key, after) = quoted(rest).ok_or_else(|| err(format!("malformed header {h:?}")))?;
        let after = after
            .trim_start()
            .strip_prefix(':')
            .ok_or_else(|| err(format!("malformed header {h:?}")))?
            .trim_start();
        let (value, after) = if let Some(inner) = after.strip_prefix('(') {
            let close = inner
                .find(')')
                .ok_or_else(|| err(format!("malformed shape in {h:?}")))?;
            (&after[..close + 2], &inner[close + 1..])
        } else {
            let stop = after.find(',').unwrap_or(after.len());
            (&after[..stop], &after[stop..])
        };
        match key {
            "descr" => {
                descr = Some(
                    quoted(value.trim())
                        .map(|(d, _)| d.to_owned())
                        .ok_or_else(|| err(format!("malformed descr in {h:?}")))?,
                )
            }
            "fortran_order" => {
                fortran = Some(match value.trim() {
                    "True" => true,
                    "False" => false,
                    v => return Err(err(format!("fortran_order must be True or False, got {v}"))),
                })
            }
            "shape" => {
                let inner = value.trim().trim_start_matches('(').trim_end_matches(')');
                let dims = inner
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(|s| s.parse::<usize>())
                    .collect::<std::result::Result<Vec<_>, _>>()
                    .map_err(|_| err(format!("malformed shape {value:?}")))?;
                shape = Some(dims);
            }
            other => return Err(err(format!("unexpected header key {other:?}"))),
        }
        rest = after.trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    let descr = descr.ok_or_else(|| err("header misses 'descr'"))?;
    let big_endian = match descr.as_str() {
        "<f8" => false,
        ">f8" => true,
        other => {
            return Err(err(format!(
                "dtype {other:?} is not float64 ('<f8'); convert with X.astype(np.float64)"
            )));
        }
    };
    Ok(Header {
        big_endian,
        fortran: fortran.ok_or_else(|| err("header misses 'fortran_order'"))?,
        shape: shape.ok_or_else(|| err("header misses 'shape'"))?,
    })
}

/// `'text'rest` or `"text"rest` → (`text`, `rest`).
fn quoted(s: &str) -> Option<(&str, &str)> {
    let q = s.chars().next().filter(|c| *c == '\'' || *c == '"')?;
    let inner = &s[1..];
    let close = inner.find(q)?;
    Some((&inner[..close], &inner[close + 1..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_numpy_headers() {
        let h =
            parse_header("{'descr': '<f8', 'fortran_order': True, 'shape': (3, 4), }   ").unwrap();
        assert!(h.fortran && !h.big_endian);
        assert_eq!(h.shape, vec![3, 4]);
        let h = parse_header("{'descr': '>f8', 'fortran_order': False, 'shape': (5,), }").unwrap();
        assert_eq!(h.shape, vec![5]);
        assert!(
            parse_header("{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1), }")
                .unwrap_err()
                .to_string()
                .contains("float64")
        );
    }

    #[test]
    fn fortran_order_is_transposed_back() {
        // A 2 × 3 matrix stored column by column.
        let mut bytes = to_bytes(ndarray::array![[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]].view());
        let s = String::from_utf8_lossy(&bytes[10..]).to_string();
        let pos = s.find("False").unwrap();
        bytes.splice(10 + pos..10 + pos + 5, b"True ".iter().copied());
        let n = bytes.len();
        for (i, v) in [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0].iter().enumerate() {
            bytes[n - 48 + 8 * i..n - 40 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        let a = from_bytes(&bytes).unwrap();
        assert_eq!(a, ndarray::array![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }
}
