//! Checkpoint files: exact round trip; every truncation, padding and single-byte corruption is
//! refused with a message naming the file (never a panic, never a wrong value); foreign files
//! and other versions are refused; rotation keeps the previous generation and reading falls
//! back to it.

use std::path::{Path, PathBuf};

use texavatars::checkpoint::{
    previous_path, read_latest, write_rotating, ArrayData, Checkpoint, CheckpointError, CHECKPOINT_VERSION,
};

fn sample(iteration: u64) -> Checkpoint {
    Checkpoint {
        iteration,
        meta: serde_json::json!({ "seed": 7, "config": { "r": 64, "name": "small" } }),
        arrays: vec![
            ("params".into(), ArrayData::F32((0..1000).map(|i| (i as f32 * 0.37).sin() + iteration as f32).collect())),
            ("adam.m".into(), ArrayData::F32(vec![-0.0, f32::MIN_POSITIVE, 1e-38, 3.5])),
            ("empty".into(), ArrayData::F32(Vec::new())),
            ("rng".into(), ArrayData::U64(vec![u64::MAX, 0, 0x0123_4567_89ab_cdef])),
        ],
    }
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("texavatars-ckpt-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn round_trip_is_bit_exact() {
    let c = sample(42);
    let bytes = c.encode();
    let back = Checkpoint::decode(&bytes, Path::new("mem")).unwrap();
    assert_eq!(back.iteration, 42);
    assert_eq!(back.meta, c.meta);
    assert_eq!(back.arrays.len(), c.arrays.len());
    for ((na, a), (nb, b)) in c.arrays.iter().zip(&back.arrays) {
        assert_eq!(na, nb);
        match (a, b) {
            (ArrayData::F32(x), ArrayData::F32(y)) => {
                assert!(x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()) && x.len() == y.len(), "{na}")
            }
            (ArrayData::U64(x), ArrayData::U64(y)) => assert_eq!(x, y),
            _ => panic!("{na}: element type changed"),
        }
    }
    assert_eq!(back.f32s("params", 1000, Path::new("mem")).unwrap().len(), 1000);
    assert_eq!(back.u64s("rng", 3, Path::new("mem")).unwrap()[0], u64::MAX);
}

#[test]
fn every_truncation_and_padding_is_refused() {
    let bytes = sample(3).encode();
    for len in 0..bytes.len() {
        let e = Checkpoint::decode(&bytes[..len], Path::new("run/checkpoint.bin")).unwrap_err();
        assert!(e.to_string().starts_with("run/checkpoint.bin: "), "length {len}: {e}");
    }
    let mut padded = bytes.clone();
    padded.push(0);
    assert!(matches!(Checkpoint::decode(&padded, Path::new("p")).unwrap_err(), CheckpointError::Length { .. }));
}

#[test]
fn every_single_byte_corruption_is_refused() {
    let bytes = sample(5).encode();
    for at in 0..bytes.len() {
        let mut damaged = bytes.clone();
        damaged[at] ^= 0x10;
        let e = Checkpoint::decode(&damaged, Path::new("c.bin")).expect_err(&format!("byte {at} flipped was accepted"));
        assert!(e.to_string().starts_with("c.bin: "), "byte {at}: {e}");
    }
}

#[test]
fn foreign_files_and_other_versions_are_named_as_such() {
    let e = Checkpoint::decode(b"PK\x03\x04 not ours at all", Path::new("x.zip")).unwrap_err();
    assert!(matches!(e, CheckpointError::NotACheckpoint { .. }), "{e}");
    let mut bytes = sample(1).encode();
    bytes[8..12].copy_from_slice(&(CHECKPOINT_VERSION + 1).to_le_bytes());
    let e = Checkpoint::decode(&bytes, Path::new("new.bin")).unwrap_err();
    assert!(matches!(e, CheckpointError::Version { found, .. } if found == CHECKPOINT_VERSION + 1), "{e}");
    assert!(e.to_string().contains("this build reads version 1"), "{e}");
}

#[test]
fn array_accessors_name_what_is_wrong() {
    let c = sample(1);
    let p = Path::new("ck");
    assert!(c.f32s("params", 999, p).unwrap_err().to_string().contains("1000 values, the model needs 999"));
    assert!(c.f32s("nope", 1, p).unwrap_err().to_string().contains("\"nope\": missing"));
    assert!(c.f32s("rng", 3, p).unwrap_err().to_string().contains("expected f32"));
    assert!(c.u64s("params", 1000, p).unwrap_err().to_string().contains("expected u64"));
}

#[test]
fn rotation_keeps_the_previous_generation_and_reading_falls_back_to_it() {
    let dir = temp_dir("rotate");
    let path = dir.join("checkpoint.bin");
    write_rotating(&path, &sample(100)).unwrap();
    assert!(!previous_path(&path).exists());
    write_rotating(&path, &sample(200)).unwrap();
    assert_eq!(Checkpoint::read(&path).unwrap().iteration, 200);
    assert_eq!(Checkpoint::read(&previous_path(&path)).unwrap().iteration, 100);
    let (c, from, note) = read_latest(&path).unwrap();
    assert_eq!((c.iteration, from, note), (200, path.clone(), None));

    // A damaged current file: refused, and the previous generation is used, with the reason.
    let mut bytes = std::fs::read(&path).unwrap();
    let len = bytes.len();
    bytes.truncate(len / 2);
    std::fs::write(&path, &bytes).unwrap();
    let (c, from, note) = read_latest(&path).unwrap();
    assert_eq!(c.iteration, 100);
    assert_eq!(from, previous_path(&path));
    let note = note.unwrap();
    assert!(note.contains("truncated") && note.contains("checkpoint.bin.prev"), "{note}");

    // Both damaged: one error naming both files.
    std::fs::write(previous_path(&path), b"TXAVCKPT").unwrap();
    let e = read_latest(&path).unwrap_err().to_string();
    assert!(e.contains("checkpoint.bin:") && e.contains("checkpoint.bin.prev:"), "{e}");

    // No temporary files left behind by the writes.
    let names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
