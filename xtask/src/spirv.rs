//! Minimal SPIR-V reading: just enough to list debug names.

const MAGIC: u32 = 0x0723_0203;
const OP_NAME: u32 = 5;
const OP_MEMBER_NAME: u32 = 6;

/// Every `OpName` and `OpMemberName` string in the module, in order.
/// Returns an empty list for anything that is not a little-endian module.
pub fn names(bytes: &[u8]) -> Vec<String> {
    let words: Vec<u32> = bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let mut out = Vec::new();
    if words.len() < 5 || words[0] != MAGIC {
        return out;
    }
    let mut i = 5;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        let opcode = words[i] & 0xffff;
        if count == 0 || i + count > words.len() {
            break;
        }
        let string_at = match opcode {
            OP_NAME => Some(2),
            OP_MEMBER_NAME => Some(3),
            _ => None,
        };
        if let Some(k) = string_at.filter(|&k| k < count) {
            let raw: Vec<u8> =
                words[i + k..i + count].iter().flat_map(|w| w.to_le_bytes()).take_while(|&b| b != 0).collect();
            out.push(String::from_utf8_lossy(&raw).into_owned());
        }
        i += count;
    }
    out
}
