//! Structure-aware inputs: the fuzz input as `header JSON ‖ 0x00 ‖ payload`, turned into a file
//! whose length prefix (and, for the avatar file and the checkpoint, checksum) is consistent, so
//! mutations of the header and the tensors get past the checks a random byte string fails at
//! once. [`split`] and the builders are the inverse of each other on files this project writes.

/// `(header, payload)`: the bytes before the first NUL and those after it (a JSON header has
/// no NUL; without one the whole input is the header).
pub fn split(input: &[u8]) -> (&[u8], &[u8]) {
    match input.iter().position(|&b| b == 0) {
        Some(k) => (&input[..k], &input[k + 1..]),
        None => (input, &[]),
    }
}

/// `header ‖ 0x00 ‖ payload`, the input [`split`] takes apart.
pub fn join(header: &[u8], payload: &[u8]) -> Vec<u8> {
    [header, &[0], payload].concat()
}

/// A safetensors file: the 8-byte little-endian length of `header`, `header`, `payload`.
pub fn safetensors(header: &[u8], payload: &[u8]) -> Vec<u8> {
    [&(header.len() as u64).to_le_bytes()[..], header, payload].concat()
}

/// `(header, payload)` of a safetensors file, `None` when its length prefix does not fit.
pub fn safetensors_parts(file: &[u8]) -> Option<(&[u8], &[u8])> {
    let n = usize::try_from(u64::from_le_bytes(file.get(..8)?.try_into().ok()?)).ok()?;
    Some((file.get(8..8 + n)?, file.get(8 + n..)?))
}

/// Rewrites the avatar file's `data_crc32` metadata in place to the CRC of its tensors (the
/// avatar format's, name order), when the header parses and holds an 8-digit value: a
/// mutated tensor then reaches the shape and value checks instead of the checksum.
pub fn fix_avatar_crc(file: &mut [u8]) {
    let Ok(st) = safetensors::SafeTensors::deserialize(file) else { return };
    let mut names: Vec<&String> = st.names();
    names.sort();
    let mut crc = crc32fast::Hasher::new();
    for n in names {
        let Ok(t) = st.tensor(n) else { return };
        crc.update(n.as_bytes());
        crc.update(t.data());
    }
    let digits = format!("{:08x}", crc.finalize());
    let key = b"\"data_crc32\":\"";
    let Some(header_len) = file.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize) else {
        return;
    };
    let header = &file[8..8 + header_len];
    let Some(at) = header.windows(key.len()).position(|w| w == key) else { return };
    let start = 8 + at + key.len();
    if file.get(start + 8) == Some(&b'"') {
        file[start..start + 8].copy_from_slice(digits.as_bytes());
    }
}

/// A checkpoint: magic, version 1, the 4-byte length of `header`, `header`, `payload`, and the
/// CRC-32 of all that.
pub fn checkpoint(header: &[u8], payload: &[u8]) -> Vec<u8> {
    let len = u32::try_from(header.len()).unwrap_or(u32::MAX);
    let mut out = [
        &texavatars::checkpoint::CHECKPOINT_MAGIC[..],
        &texavatars::checkpoint::CHECKPOINT_VERSION.to_le_bytes(),
        &len.to_le_bytes(),
        header,
        payload,
    ]
    .concat();
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// `(header, payload)` of a checkpoint, `None` when it is too short for its header length.
pub fn checkpoint_parts(file: &[u8]) -> Option<(&[u8], &[u8])> {
    let n = u32::from_le_bytes(file.get(12..16)?.try_into().ok()?) as usize;
    Some((file.get(16..16 + n)?, file.get(16 + n..file.len().checked_sub(4)?)?))
}
