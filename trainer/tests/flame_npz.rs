//! The `.npz` reader on archives laid out as NumPy writes them (stored and deflated
//! entries, zip64 extra fields) and on broken ones.

mod flame_support;

use flame_support::{npy_bytes, npz_bytes, npz_bytes_with, scratch, Arr};
use std::path::Path;
use texavatars::npz::{parse_npz, read_npz};

fn entries() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("expr", npy_bytes(&Arr::F32(vec![1, 4], vec![0.5, -1.25, 3.0, 1e-3]))),
        ("shape", npy_bytes(&Arr::F64(vec![3], vec![1.0, 2.0, -3.5]))),
        ("static_offset", npy_bytes(&Arr::F64(vec![1, 2, 3], (0..6).map(|i| i as f64 * 0.1).collect()))),
        ("faces", npy_bytes(&Arr::I32(vec![1, 3], vec![0, 7, 2]))),
    ]
}

#[test]
fn stored_deflated_and_zip64_archives_read_the_same() {
    for (deflate, zip64) in [(false, false), (true, false), (false, true), (true, true)] {
        let a = parse_npz(Path::new("p.npz"), &npz_bytes_with(&entries(), deflate, zip64)).unwrap();
        assert_eq!(a.keys().collect::<Vec<_>>(), ["expr", "faces", "shape", "static_offset"]);
        assert_eq!((a["expr"].shape.clone(), a["expr"].dtype.as_str()), (vec![1, 4], "<f4"));
        assert_eq!(a["expr"].values, vec![0.5, -1.25, 3.0, 1e-3f32 as f64]);
        assert_eq!(a["shape"].values, vec![1.0, 2.0, -3.5]);
        assert_eq!(a["static_offset"].shape, vec![1, 2, 3]);
        assert_eq!(a["static_offset"].values[5], 0.5);
        assert_eq!(a["faces"].values, vec![0.0, 7.0, 2.0]);
    }
    let dir = scratch("npz-file");
    std::fs::write(dir.join("00000.npz"), npz_bytes(&entries(), true)).unwrap();
    assert_eq!(read_npz(&dir.join("00000.npz")).unwrap().len(), 4);
}

#[test]
fn broken_archives_are_refused_with_the_file_and_entry_named() {
    let path = Path::new("flame_param/00003.npz");
    let good = npz_bytes(&entries(), false);
    // Flip a byte inside the first entry's data: the CRC catches it.
    let mut bad = good.clone();
    let at = bad.windows(6).position(|w| w == b"\x93NUMPY").unwrap() + 100;
    bad[at] ^= 0x40;
    let e = parse_npz(path, &bad).unwrap_err().to_string();
    assert!(e.contains("flame_param/00003.npz (array `expr`)") && e.contains("CRC-32 mismatch"), "{e}");
    let e = parse_npz(path, &good[..good.len() - 30]).unwrap_err().to_string();
    assert!(e.contains("flame_param/00003.npz") && e.contains("not a valid .npz (zip) archive"), "{e}");
    let e = parse_npz(path, b"PK\x03\x04 definitely not").unwrap_err().to_string();
    assert!(e.contains("no end-of-central-directory record"), "{e}");
    let e = parse_npz(path, &npz_bytes(&[("notes", b"hello".to_vec())], true)).unwrap_err().to_string();
    assert!(e.contains("(array `notes`)") && e.contains("not an .npy array"), "{e}");
    let e = read_npz(Path::new("/nonexistent/flame_param/00009.npz")).unwrap_err().to_string();
    assert!(e.contains("00009.npz") && e.contains("cannot read"), "{e}");
}
