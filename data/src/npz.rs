//! Reading NumPy `.npz` archives and `.npy` arrays without NumPy.
//!
//! Input: the bytes of an `.npz` file, which is a zip archive whose entries are `.npy`
//! files (`np.savez` stores them, `np.savez_compressed` deflates them). Output: the arrays
//! by key (entry name without `.npy`), every element converted to `f64`, with its shape.
//!
//! Supported: zip entries stored (method 0) or deflated (method 8, via `flate2`), with or
//! without zip64 extra fields (NumPy always writes them, `force_zip64=True`); CRC-32 is
//! checked. `.npy` versions 1–3; little-endian or byte-order-free dtypes `f4 f8 i4 i8` (and
//! `u1 i1` for masks), C order. Fortran-order arrays, big-endian data, object arrays and
//! anything else are refused with a message that says why. Integers beyond 2^53 would lose
//! precision in `f64`; FLAME parameters and indices are far below that.
//!
//! Hostile archives are refused before they cost memory: offsets and sizes are checked
//! against the bytes present (no arithmetic on them can overflow), an entry inflates to at
//! most [`MAX_ENTRY_BYTES`] (and no further than its directory size), and an array has at
//! most [`MAX_ELEMENTS`] elements.
//!
//! Paths only name files in error messages.

use std::collections::BTreeMap;
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// An n-dimensional array in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    /// The on-disk dtype, e.g. `<f8`.
    pub dtype: String,
    pub values: Vec<f64>,
}

/// A problem with an `.npz`/`.npy` file; `entry` is the array's name inside an archive.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{path}{}: {message}", entry_suffix(.entry), path = .path.display())]
pub struct NpzError {
    pub path: PathBuf,
    pub entry: Option<String>,
    pub message: String,
}

fn entry_suffix(entry: &Option<String>) -> String {
    entry.as_ref().map_or(String::new(), |e| format!(" (array `{e}`)"))
}

fn err(path: &Path, entry: Option<&str>, message: impl Into<String>) -> NpzError {
    NpzError { path: path.to_path_buf(), entry: entry.map(str::to_string), message: message.into() }
}

/// The most bytes one entry may hold once inflated, and so the most an `.npy` array's data
/// may take: FLAME sequences and parameter files are a few MiB. Checked against the zip
/// directory's size before inflating, and while inflating (a deflate stream can expand a
/// thousandfold).
pub const MAX_ENTRY_BYTES: u64 = 256 << 20;
/// The most elements one array may have (each becomes an 8-byte `f64`, so a `u1` array's
/// values take 8× its data).
pub const MAX_ELEMENTS: usize = 32 << 20;

/// `b[at..at + len]`, `None` past the end (offsets come from the file: no overflow either).
fn slice(b: &[u8], at: usize, len: usize) -> Option<&[u8]> {
    b.get(at..at.checked_add(len)?)
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    slice(b, at, 2).map(|s| u16::from_le_bytes([s[0], s[1]]))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    slice(b, at, 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    slice(b, at, 8).map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
}

/// Reads and parses an `.npz` file.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, None, format!("cannot read: {e}")))?;
    parse_npz(path, &bytes)
}

/// Parses `.npz` bytes: every entry must be an `.npy` array.
pub fn parse_npz(path: &Path, bytes: &[u8]) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let not_zip = |why: &str| err(path, None, format!("not a valid .npz (zip) archive: {why}"));
    // The end-of-central-directory record sits in the last 22 + 65535 (comment) bytes.
    let min_start = bytes.len().saturating_sub(22 + 65_535);
    let eocd = (min_start..bytes.len().saturating_sub(21))
        .rev()
        .find(|&i| u32_at(bytes, i) == Some(0x0605_4b50))
        .ok_or_else(|| not_zip("no end-of-central-directory record"))?;
    let count = u16_at(bytes, eocd + 10).ok_or_else(|| not_zip("truncated"))? as usize;
    let mut cd = u32_at(bytes, eocd + 16).ok_or_else(|| not_zip("truncated"))? as usize;
    if cd == 0xFFFF_FFFF {
        // Zip64: the locator just before the EOCD points at the zip64 EOCD record.
        let loc = eocd
            .checked_sub(20)
            .filter(|&l| u32_at(bytes, l) == Some(0x0706_4b50))
            .ok_or_else(|| not_zip("zip64 locator missing"))?;
        let rec = usize::try_from(u64_at(bytes, loc + 8).ok_or_else(|| not_zip("truncated"))?)
            .map_err(|_| not_zip("zip64 record offset out of range"))?;
        cd = rec
            .checked_add(48)
            .and_then(|at| u64_at(bytes, at))
            .filter(|_| u32_at(bytes, rec) == Some(0x0606_4b50))
            .and_then(|cd| usize::try_from(cd).ok())
            .ok_or_else(|| not_zip("bad zip64 record"))?;
    }
    let mut out = BTreeMap::new();
    for _ in 0..count {
        if u32_at(bytes, cd) != Some(0x0201_4b50) {
            return Err(not_zip("bad central directory entry"));
        }
        // `cd` points at a record whose signature is there (`cd` < the file's length): `cd + off` fits.
        let field = |off: usize| u32_at(bytes, cd + off).ok_or_else(|| not_zip("truncated"));
        let method = u16_at(bytes, cd + 10).ok_or_else(|| not_zip("truncated"))?;
        let crc = field(16)?;
        let mut comp = field(20)? as u64;
        let mut size = field(24)? as u64;
        let name_len = u16_at(bytes, cd + 28).ok_or_else(|| not_zip("truncated"))? as usize;
        let extra_len = u16_at(bytes, cd + 30).ok_or_else(|| not_zip("truncated"))? as usize;
        let comment_len = u16_at(bytes, cd + 32).ok_or_else(|| not_zip("truncated"))? as usize;
        let mut local = field(42)? as u64;
        let name_bytes = slice(bytes, cd + 46, name_len).ok_or_else(|| not_zip("truncated"))?;
        let name = String::from_utf8_lossy(name_bytes).into_owned();
        let extra = slice(bytes, cd + 46 + name_len, extra_len).ok_or_else(|| not_zip("truncated"))?;
        zip64_sizes(extra, &mut size, &mut comp, &mut local);
        cd += 46 + name_len + extra_len + comment_len;

        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let local = usize::try_from(local).unwrap_or(usize::MAX);
        // Found: `local` is within the file, so the header's offsets below fit.
        if u32_at(bytes, local) != Some(0x0403_4b50) {
            return Err(err(path, Some(&key), "zip local header missing"));
        }
        let lname = u16_at(bytes, local + 26).ok_or_else(|| not_zip("truncated"))? as usize;
        let lextra = u16_at(bytes, local + 28).ok_or_else(|| not_zip("truncated"))? as usize;
        let start = local + 30 + lname + lextra;
        let raw = usize::try_from(comp)
            .ok()
            .and_then(|comp| slice(bytes, start, comp))
            .ok_or_else(|| err(path, Some(&key), "entry data truncated"))?;
        if size > MAX_ENTRY_BYTES {
            return Err(err(
                path,
                Some(&key),
                format!("the directory says the entry is {size} bytes; entries of at most {MAX_ENTRY_BYTES} are read"),
            ));
        }
        let data = match method {
            0 => raw.to_vec(),
            8 => {
                // Inflated only up to one byte past the size the directory gives (a longer
                // stream is refused below without being held), never sized by that field.
                let mut v = Vec::new();
                flate2::read::DeflateDecoder::new(raw)
                    .take(size + 1)
                    .read_to_end(&mut v)
                    .map_err(|e| err(path, Some(&key), format!("cannot inflate: {e}")))?;
                v
            }
            m => {
                return Err(err(
                    path,
                    Some(&key),
                    format!("unsupported zip compression method {m} (only stored and deflate)"),
                ))
            }
        };
        if data.len() as u64 != size {
            return Err(err(path, Some(&key), format!("entry is {} bytes, the directory says {size}", data.len())));
        }
        let mut c = flate2::Crc::new();
        c.update(&data);
        if c.sum() != crc {
            return Err(err(path, Some(&key), "CRC-32 mismatch (corrupt archive)"));
        }
        let array = parse_npy(&data).map_err(|m| err(path, Some(&key), m))?;
        out.insert(key, array);
    }
    Ok(out)
}

/// Replaces 0xFFFFFFFF sizes/offset by the values of a zip64 extra field (id 1), which
/// lists only the saturated ones, in the order size, compressed size, offset.
fn zip64_sizes(extra: &[u8], size: &mut u64, comp: &mut u64, local: &mut u64) {
    let mut i = 0;
    while i + 4 <= extra.len() {
        let id = u16_at(extra, i).unwrap_or(0);
        let len = u16_at(extra, i + 2).unwrap_or(0) as usize;
        if id == 1 {
            let mut at = i + 4;
            for v in [&mut *size, &mut *comp, &mut *local] {
                if *v == 0xFFFF_FFFF {
                    if let Some(x) = u64_at(extra, at).filter(|_| at + 8 <= i + 4 + len) {
                        *v = x;
                        at += 8;
                    }
                }
            }
        }
        i += 4 + len;
    }
}

/// `.npy` version 1.0 bytes: the magic, the header dict `header` (e.g.
/// `{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }`) padded with spaces and a
/// newline to a multiple of 64 bytes as NumPy pads it, then `data` as given. For writers of
/// sequences and for tests of the reader.
pub fn npy_v1_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let header_len = u16::try_from(h.len()).expect("an .npy v1.0 header is under 64 KiB");
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend(header_len.to_le_bytes());
    out.extend(h.as_bytes());
    out.extend(data);
    out
}

/// Parses one `.npy` file; the error is a message without the file name.
pub(crate) fn parse_npy(b: &[u8]) -> Result<NpyArray, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not an .npy array (bad magic)".into());
    }
    let (header_len, start) = match b[6] {
        1 => (u16_at(b, 8).unwrap_or(0) as usize, 10),
        2 | 3 => (u32_at(b, 8).ok_or("truncated .npy header")? as usize, 12),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = slice(b, start, header_len).ok_or("truncated .npy header")?;
    let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
    let descr = dict_value(header, "descr").ok_or("the .npy header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"').to_string();
    match dict_value(header, "fortran_order").as_deref() {
        Some("False") => {}
        Some("True") => {
            return Err("Fortran-order array; save it in C order (np.ascontiguousarray) and export again".into())
        }
        _ => return Err("the .npy header has no valid 'fortran_order'".into()),
    }
    let shape_text = dict_value(header, "shape").ok_or("the .npy header has no 'shape'")?;
    let shape = shape_text
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape {shape_text}")))
        .collect::<Result<Vec<_>, _>>()?;
    let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("shape overflows")?;
    if n > MAX_ELEMENTS {
        return Err(format!("shape {shape:?} has {n} elements; arrays of at most {MAX_ELEMENTS} are read"));
    }
    let data = &b[start + header_len..];
    let (width, convert): (usize, fn(&[u8]) -> f64) = match descr.as_str() {
        "<f8" => (8, |s| f64::from_le_bytes(s.try_into().expect("8 bytes"))),
        "<f4" => (4, |s| f32::from_le_bytes(s.try_into().expect("4 bytes")) as f64),
        "<i8" => (8, |s| i64::from_le_bytes(s.try_into().expect("8 bytes")) as f64),
        "<i4" => (4, |s| i32::from_le_bytes(s.try_into().expect("4 bytes")) as f64),
        "|u1" => (1, |s| s[0] as f64),
        "|i1" => (1, |s| s[0] as i8 as f64),
        d if d.starts_with('>') => {
            return Err(format!("big-endian dtype {d} is not supported (convert with .astype('<f8'))"))
        }
        d => return Err(format!("unsupported dtype {d} (expected little-endian f4, f8, i4 or i8)")),
    };
    if data.len() < n * width {
        return Err(format!("data has {} bytes, shape {shape:?} of {descr} needs {}", data.len(), n * width));
    }
    let values = data[..n * width].chunks_exact(width).map(convert).collect();
    Ok(NpyArray { shape, dtype: descr, values })
}

/// The raw text of `'key': value` in the header's Python dict literal (a tuple value
/// keeps its parentheses).
fn dict_value(header: &str, key: &str) -> Option<String> {
    let at = header.find(&format!("'{key}'")).or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[at + key.len() + 2..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') { rest.find(')')? + 1 } else { rest.find([',', '}'])? };
    Some(rest[..end].trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
        let fortran = if fortran { "True" } else { "False" };
        npy_v1_bytes(&format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}"), data)
    }

    #[test]
    fn npy_dtypes_shapes_and_refusals() {
        let f8: Vec<u8> = [1.5f64, -2.0, 3.25, 4.0, 5.0, 6.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = parse_npy(&npy("<f8", false, "(2, 3)", &f8)).unwrap();
        assert_eq!((a.shape, a.values), (vec![2, 3], vec![1.5, -2.0, 3.25, 4.0, 5.0, 6.0]));
        let i4: Vec<u8> = [7i32, -9].iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = parse_npy(&npy("<i4", false, "(2,)", &i4)).unwrap();
        assert_eq!((a.shape, a.values), (vec![2], vec![7.0, -9.0]));
        let scalar = parse_npy(&npy("<f4", false, "()", &0.5f32.to_le_bytes())).unwrap();
        assert_eq!((scalar.shape, scalar.values), (vec![], vec![0.5]));
        let e = parse_npy(&npy("<f8", true, "(2, 3)", &f8)).unwrap_err();
        assert!(e.contains("Fortran"), "{e}");
        let e = parse_npy(&npy(">f8", false, "(2, 3)", &f8)).unwrap_err();
        assert!(e.contains("big-endian"), "{e}");
        let e = parse_npy(&npy("<c16", false, "(1,)", &f8)).unwrap_err();
        assert!(e.contains("unsupported dtype <c16"), "{e}");
        let e = parse_npy(&npy("<f8", false, "(4, 3)", &f8)).unwrap_err();
        assert!(e.contains("needs 96"), "{e}");
    }
}
