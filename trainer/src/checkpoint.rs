//! Training checkpoints: one binary file, versioned, checksummed, written atomically.
//!
//! Layout (little endian):
//!
//! | bytes | what |
//! |---|---|
//! | 8 | magic `TXAVCKPT` |
//! | 4 | format version ([`CHECKPOINT_VERSION`]) |
//! | 4 | header length `h` |
//! | h | header, UTF-8 JSON: `{"iteration", "meta", "arrays": [{"name", "dtype", "len"}]}` |
//! | … | the arrays' elements in header order (`f32` or `u64`, little endian) |
//! | 4 | CRC-32 of every byte before it |
//!
//! `meta` is free-form JSON for the caller (the resolved configuration, the seed, the RNG
//! state). Reading checks the magic, the version, the exact length the header implies (a
//! truncated or padded file is refused) and the CRC before any value is used, and names the
//! file in every error.
//!
//! [`write_rotating`] keeps one generation back: the new file is written completely to a
//! temporary sibling, the current checkpoint becomes `<name>.prev`, then the new one takes its
//! name. A crash at any point leaves at least one complete checkpoint, and a file that fails
//! to read can be set aside for the previous one ([`read_latest`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The first eight bytes of every checkpoint.
pub const CHECKPOINT_MAGIC: &[u8; 8] = b"TXAVCKPT";

/// The format version this build writes and reads.
pub const CHECKPOINT_VERSION: u32 = 1;

/// One named array.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// Float32 values (parameters, Adam moments).
    F32(Vec<f32>),
    /// 64-bit words (counters, RNG state).
    U64(Vec<u64>),
}

/// A checkpoint in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// Iterations completed when it was taken.
    pub iteration: u64,
    /// The caller's JSON (configuration, seeds).
    pub meta: serde_json::Value,
    /// Named arrays, in file order.
    pub arrays: Vec<(String, ArrayData)>,
}

/// Why a checkpoint could not be written or read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    /// The magic bytes are wrong.
    #[error("{path}: not a texavatars checkpoint (its first bytes are not `TXAVCKPT`)")]
    NotACheckpoint { path: String },
    /// Written by a newer (or unknown) format version.
    #[error("{path}: checkpoint format version {found}; this build reads version {supported}")]
    Version { path: String, found: u32, supported: u32 },
    /// Shorter or longer than its header says.
    #[error(
        "{path}: truncated or damaged checkpoint: {expected} bytes expected from its header, the file has {found}"
    )]
    Length { path: String, expected: u64, found: u64 },
    /// The CRC does not match the contents.
    #[error("{path}: corrupt checkpoint (CRC-32 mismatch: stored {stored:08x}, computed {computed:08x})")]
    Checksum { path: String, stored: u32, computed: u32 },
    /// The header is not the JSON this format expects.
    #[error("{path}: malformed checkpoint header: {message}")]
    Header { path: String, message: String },
    /// Both the checkpoint and its previous generation were refused.
    #[error("{current}; and the previous checkpoint: {previous}")]
    BothRefused { current: Box<CheckpointError>, previous: Box<CheckpointError> },
    /// A required array is absent or has the other element type or the wrong length.
    #[error("{path}: array \"{name}\": {message}")]
    Array { path: String, name: String, message: String },
}

#[derive(Serialize, Deserialize)]
struct Header {
    iteration: u64,
    meta: serde_json::Value,
    arrays: Vec<ArrayEntry>,
}

#[derive(Serialize, Deserialize)]
struct ArrayEntry {
    name: String,
    dtype: String,
    len: u64,
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = flate2::Crc::new();
    c.update(bytes);
    c.sum()
}

impl Checkpoint {
    /// The file's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let arrays = self
            .arrays
            .iter()
            .map(|(name, data)| {
                let (dtype, len) = match data {
                    ArrayData::F32(v) => ("f32", v.len()),
                    ArrayData::U64(v) => ("u64", v.len()),
                };
                ArrayEntry { name: name.clone(), dtype: dtype.into(), len: len as u64 }
            })
            .collect();
        let header = serde_json::to_vec(&Header { iteration: self.iteration, meta: self.meta.clone(), arrays })
            .expect("JSON values serialize");
        let mut out = Vec::new();
        out.extend_from_slice(CHECKPOINT_MAGIC);
        out.extend_from_slice(&CHECKPOINT_VERSION.to_le_bytes());
        out.extend_from_slice(&u32::try_from(header.len()).expect("checkpoint header under 4 GiB").to_le_bytes());
        out.extend_from_slice(&header);
        for (_, data) in &self.arrays {
            match data {
                ArrayData::F32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
                ArrayData::U64(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            }
        }
        let crc = crc32(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Parses and verifies a checkpoint; `path` only names the file in errors.
    pub fn decode(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let p = || path.display().to_string();
        if bytes.len() < 8 || &bytes[..8] != CHECKPOINT_MAGIC {
            return Err(CheckpointError::NotACheckpoint { path: p() });
        }
        let word = |at: usize| bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        let too_short = |expected: u64| CheckpointError::Length { path: p(), expected, found: bytes.len() as u64 };
        let version = word(8).ok_or_else(|| too_short(16))?;
        if version != CHECKPOINT_VERSION {
            return Err(CheckpointError::Version { path: p(), found: version, supported: CHECKPOINT_VERSION });
        }
        let header_len = word(12).ok_or_else(|| too_short(16))? as usize;
        let header_bytes = bytes.get(16..16 + header_len).ok_or_else(|| too_short(16 + header_len as u64 + 4))?;
        // The CRC first: a damaged header is reported as damage, not as a JSON error.
        let check = |expected_total: u64| -> Result<(), CheckpointError> {
            if bytes.len() as u64 != expected_total {
                return Err(too_short(expected_total));
            }
            let body = &bytes[..bytes.len() - 4];
            let stored = word(bytes.len() - 4).expect("length checked");
            let computed = crc32(body);
            if stored != computed {
                return Err(CheckpointError::Checksum { path: p(), stored, computed });
            }
            Ok(())
        };
        let header: Header = match serde_json::from_slice(header_bytes) {
            Ok(h) => h,
            Err(e) => {
                // Without a readable header the length is unknown; the CRC over what is there
                // still tells damage from a foreign writer.
                let stored = word(bytes.len() - 4).unwrap_or(0);
                if bytes.len() >= 20 && stored != crc32(&bytes[..bytes.len() - 4]) {
                    return Err(CheckpointError::Checksum {
                        path: p(),
                        stored,
                        computed: crc32(&bytes[..bytes.len() - 4]),
                    });
                }
                return Err(CheckpointError::Header { path: p(), message: e.to_string() });
            }
        };
        let mut total = 16 + header_len as u64 + 4;
        for a in &header.arrays {
            let size = match a.dtype.as_str() {
                "f32" => 4,
                "u64" => 8,
                other => {
                    return Err(CheckpointError::Header {
                        path: p(),
                        message: format!("array \"{}\" has unknown dtype \"{other}\"", a.name),
                    })
                }
            };
            total = a.len.checked_mul(size).and_then(|b| total.checked_add(b)).ok_or_else(|| {
                CheckpointError::Header { path: p(), message: format!("array \"{}\" is impossibly long", a.name) }
            })?;
        }
        check(total)?;
        let mut at = 16 + header_len;
        let mut arrays = Vec::with_capacity(header.arrays.len());
        for a in header.arrays {
            let len = a.len as usize;
            let data = if a.dtype == "f32" {
                let v = bytes[at..at + 4 * len]
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                at += 4 * len;
                ArrayData::F32(v)
            } else {
                let v = bytes[at..at + 8 * len]
                    .chunks_exact(8)
                    .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
                    .collect();
                at += 8 * len;
                ArrayData::U64(v)
            };
            arrays.push((a.name, data));
        }
        Ok(Self { iteration: header.iteration, meta: header.meta, arrays })
    }

    /// Reads and verifies `path`.
    pub fn read(path: &Path) -> Result<Self, CheckpointError> {
        let bytes =
            std::fs::read(path).map_err(|source| CheckpointError::Io { path: path.display().to_string(), source })?;
        Self::decode(&bytes, path)
    }

    /// The float32 array `name` of length `len` (`path` names the file in the error).
    pub fn f32s(&self, name: &str, len: usize, path: &Path) -> Result<&[f32], CheckpointError> {
        match self.find(name, path)? {
            ArrayData::F32(v) if v.len() == len => Ok(v),
            ArrayData::F32(v) => {
                Err(self.array_error(name, path, format!("{} values, the model needs {len}", v.len())))
            }
            ArrayData::U64(_) => Err(self.array_error(name, path, "holds u64 words, expected f32".into())),
        }
    }

    /// The u64 array `name` of length `len`.
    pub fn u64s(&self, name: &str, len: usize, path: &Path) -> Result<&[u64], CheckpointError> {
        match self.find(name, path)? {
            ArrayData::U64(v) if v.len() == len => Ok(v),
            ArrayData::U64(v) => Err(self.array_error(name, path, format!("{} words, expected {len}", v.len()))),
            ArrayData::F32(_) => Err(self.array_error(name, path, "holds f32 values, expected u64".into())),
        }
    }

    fn find(&self, name: &str, path: &Path) -> Result<&ArrayData, CheckpointError> {
        self.arrays
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| d)
            .ok_or_else(|| self.array_error(name, path, "missing".into()))
    }

    fn array_error(&self, name: &str, path: &Path, message: String) -> CheckpointError {
        CheckpointError::Array { path: path.display().to_string(), name: name.into(), message }
    }
}

/// The previous generation's path: `<path>.prev`.
pub fn previous_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".prev");
    path.with_file_name(name)
}

/// Writes `checkpoint` to `path`, keeping the file it replaces as `<path>.prev`. The new file is
/// complete on disk (temporary sibling) before either rename, so a failure leaves the current
/// checkpoint (or, between the renames, the previous one) intact.
pub fn write_rotating(path: &Path, checkpoint: &Checkpoint) -> Result<(), CheckpointError> {
    let io = |source| CheckpointError::Io { path: path.display().to_string(), source };
    let staged = path.with_file_name(format!(
        ".{}.staged-{}",
        path.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    crate::write_atomic(&staged, &checkpoint.encode()).map_err(io)?;
    if path.exists() {
        if let Err(e) = std::fs::rename(path, previous_path(path)) {
            let _ = std::fs::remove_file(&staged);
            return Err(io(e));
        }
    }
    std::fs::rename(&staged, path).map_err(io)
}

/// Reads `path`; when it is missing or refused, falls back to `<path>.prev` and says why in the
/// returned note. Both refused: the error for `path`, with the previous one's reason appended.
pub fn read_latest(path: &Path) -> Result<(Checkpoint, PathBuf, Option<String>), CheckpointError> {
    let first = match Checkpoint::read(path) {
        Ok(c) => return Ok((c, path.to_path_buf(), None)),
        Err(e) => e,
    };
    let prev = previous_path(path);
    match Checkpoint::read(&prev) {
        Ok(c) => {
            Ok((c, prev.clone(), Some(format!("{first}; resuming from the previous checkpoint {}", prev.display()))))
        }
        Err(second) if prev.exists() => {
            Err(CheckpointError::BothRefused { current: Box::new(first), previous: Box::new(second) })
        }
        Err(_) => Err(first),
    }
}
