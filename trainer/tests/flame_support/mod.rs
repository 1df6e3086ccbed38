//! Test support for the FLAME and importer tests: a random FLAME-structured model on a
//! grid mesh, and hand-written `.safetensors`, `.npy` and `.npz` files (in the byte
//! layouts `scripts/convert_flame.py` and NumPy write), so the readers are tested against
//! the formats rather than against themselves.

#![allow(dead_code)]

use std::io::Write as _;
use std::path::{Path, PathBuf};

use texavatars::flame::FlameModel;

/// A fresh empty scratch directory under the target dir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("flame-tests").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Deterministic uniform numbers in [-1, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03)
    }
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    pub fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

/// A typed array for the writers.
pub enum Arr {
    F64(Vec<usize>, Vec<f64>),
    F32(Vec<usize>, Vec<f32>),
    I32(Vec<usize>, Vec<i32>),
}

impl Arr {
    fn parts(&self) -> (&'static str, &'static str, &[usize], Vec<u8>) {
        match self {
            Arr::F64(s, v) => ("F64", "<f8", s, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Arr::F32(s, v) => ("F32", "<f4", s, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Arr::I32(s, v) => ("I32", "<i4", s, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        }
    }
}

/// Safetensors bytes: u64 LE header length, JSON header (padded with spaces to 8 bytes),
/// raw little-endian data — what `scripts/convert_flame.py` writes.
pub fn safetensors_bytes(arrays: &[(&str, Arr)], metadata: &[(&str, &str)]) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, a) in arrays {
        let (dtype, _, shape, bytes) = a.parts();
        let start = data.len();
        data.extend(bytes);
        header.insert(
            name.to_string(),
            serde_json::json!({"dtype": dtype, "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    if !metadata.is_empty() {
        let m: serde_json::Map<String, serde_json::Value> =
            metadata.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect();
        header.insert("__metadata__".into(), m.into());
    }
    let mut h = serde_json::to_string(&header).unwrap().into_bytes();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(data);
    out
}

/// `.npy` version 1.0 bytes, C order.
pub fn npy_bytes(a: &Arr) -> Vec<u8> {
    let (_, descr, shape, bytes) = a.parts();
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_text = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    texavatars::npz::npy_v1_bytes(
        &format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}"),
        &bytes,
    )
}

/// A zip archive of `.npy` entries like `np.savez` (stored) or `np.savez_compressed`
/// (deflated); local headers carry zip64 extra fields with 0xFFFFFFFF sizes, as NumPy's
/// `force_zip64=True` writes them, while the central directory has the real sizes.
pub fn npz_bytes(entries: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
    npz_bytes_with(entries, deflate, false)
}

/// As [`npz_bytes`]; with `zip64_central` the central directory, too, saturates sizes and
/// offsets to 0xFFFFFFFF and carries them in zip64 extra fields (as for files over 4 GiB).
pub fn npz_bytes_with(entries: &[(&str, Vec<u8>)], deflate: bool, zip64_central: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in entries {
        let name = format!("{name}.npy");
        let mut crc = flate2::Crc::new();
        crc.update(data);
        let payload = if deflate {
            let mut e = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
            e.write_all(data).unwrap();
            e.finish().unwrap()
        } else {
            data.clone()
        };
        let offset = out.len() as u32;
        let method: u16 = if deflate { 8 } else { 0 };
        let mut extra = 1u16.to_le_bytes().to_vec();
        extra.extend(16u16.to_le_bytes());
        extra.extend((data.len() as u64).to_le_bytes());
        extra.extend((payload.len() as u64).to_le_bytes());
        out.extend(0x0403_4b50u32.to_le_bytes());
        out.extend([45u16, 0, method, 0, 0x21].iter().flat_map(|v| v.to_le_bytes()));
        out.extend(crc.sum().to_le_bytes());
        out.extend(0xFFFF_FFFFu32.to_le_bytes());
        out.extend(0xFFFF_FFFFu32.to_le_bytes());
        out.extend((name.len() as u16).to_le_bytes());
        out.extend((extra.len() as u16).to_le_bytes());
        out.extend(name.as_bytes());
        out.extend(&extra);
        out.extend(&payload);
        central.extend(0x0201_4b50u32.to_le_bytes());
        central.extend([45u16, 45, 0, method, 0, 0x21].iter().flat_map(|v| v.to_le_bytes()));
        central.extend(crc.sum().to_le_bytes());
        let mut cextra = Vec::new();
        if zip64_central {
            central.extend([0xFFFF_FFFFu32; 2].iter().flat_map(|v| v.to_le_bytes()));
            cextra.extend(1u16.to_le_bytes());
            cextra.extend(24u16.to_le_bytes());
            for v in [data.len() as u64, payload.len() as u64, offset as u64] {
                cextra.extend(v.to_le_bytes());
            }
        } else {
            central.extend((payload.len() as u32).to_le_bytes());
            central.extend((data.len() as u32).to_le_bytes());
        }
        central.extend([name.len() as u16, cextra.len() as u16, 0, 0, 0].iter().flat_map(|v| v.to_le_bytes()));
        central.extend(0u32.to_le_bytes());
        central.extend(if zip64_central { 0xFFFF_FFFF } else { offset }.to_le_bytes());
        central.extend(name.as_bytes());
        central.extend(&cextra);
    }
    let cd_offset = out.len() as u32;
    out.extend(&central);
    out.extend(0x0605_4b50u32.to_le_bytes());
    out.extend([0u16, 0, entries.len() as u16, entries.len() as u16].iter().flat_map(|v| v.to_le_bytes()));
    out.extend((central.len() as u32).to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out
}

/// A random FLAME-structured model on a `rows × cols` grid (every vertex used by a face),
/// with per-corner UVs from the grid coordinates; `flame` is what the model file's reader
/// should return.
pub struct TestModel {
    pub flame: FlameModel,
    /// `flame.v_template` flattened, as the file's `v_template` array holds it.
    pub v_template: Vec<f64>,
    pub faces: Vec<i32>,
    pub uvs: Vec<f64>,
}

impl TestModel {
    pub fn new(seed: u64, rows: usize, cols: usize, n_shape: usize, n_expr: usize) -> TestModel {
        let mut rng = Rng::new(seed);
        let nv = rows * cols;
        let mut v_template = Vec::new();
        let mut uvs = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                let (u, v) = (c as f64 / (cols - 1) as f64, r as f64 / (rows - 1) as f64);
                // A curved patch 0.2 across around the origin, like a face.
                v_template.push([
                    (u - 0.5) * 0.2,
                    (0.5 - v) * 0.2,
                    0.05 * (1.0 - (u - 0.5).powi(2) * 4.0) + rng.next() * 0.002,
                ]);
                uvs.extend([u, 1.0 - v]);
            }
        }
        let mut faces = Vec::new();
        for r in 0..rows - 1 {
            for c in 0..cols - 1 {
                let i = (r * cols + c) as i32;
                let (right, down) = (i + 1, i + cols as i32);
                faces.extend([i, down, right, right, down, down + 1]);
            }
        }
        let k = n_shape + n_expr;
        let shapedirs = rng.vec(nv * 3 * k, 1e-3);
        let posedirs = rng.vec(36 * nv * 3, 1e-2);
        let mut j_regressor = Vec::new();
        for _ in 0..5 {
            let row: Vec<f64> = (0..nv).map(|_| rng.next().abs()).collect();
            let s: f64 = row.iter().sum();
            j_regressor.extend(row.iter().map(|x| x / s));
        }
        let mut weights = Vec::new();
        for _ in 0..nv {
            let row: Vec<f64> = (0..5).map(|_| rng.next().abs() + 0.05).collect();
            let s: f64 = row.iter().sum();
            weights.extend(row.iter().map(|x| x / s));
        }
        let flame = FlameModel { v_template, shapedirs, n_shape, n_expr, posedirs, j_regressor, weights };
        let v_template = flame.v_template.iter().flatten().copied().collect();
        TestModel { flame, v_template, faces, uvs }
    }

    pub fn nv(&self) -> usize {
        self.flame.vertex_count()
    }

    /// The arrays of the model file, `faces` and UVs included.
    pub fn arrays(&self) -> Vec<(&'static str, Arr)> {
        let nv = self.nv();
        let nf = self.faces.len() / 3;
        let f = &self.flame;
        vec![
            ("v_template", Arr::F64(vec![nv, 3], self.v_template.clone())),
            ("shapedirs", Arr::F64(vec![nv, 3, f.n_shape + f.n_expr], f.shapedirs.clone())),
            ("posedirs", Arr::F64(vec![36, nv * 3], f.posedirs.clone())),
            ("J_regressor", Arr::F64(vec![5, nv], f.j_regressor.clone())),
            ("weights", Arr::F64(vec![nv, 5], f.weights.clone())),
            ("faces", Arr::I32(vec![nf, 3], self.faces.clone())),
            ("uvs", Arr::F32(vec![nv, 2], self.uvs.iter().map(|&x| x as f32).collect())),
            ("face_uvs", Arr::I32(vec![nf, 3], self.faces.clone())),
        ]
    }

    pub fn write(&self, path: &Path) {
        let n_shape = self.flame.n_shape.to_string();
        std::fs::write(path, safetensors_bytes(&self.arrays(), &[("n_shape", &n_shape)])).unwrap();
    }
}
