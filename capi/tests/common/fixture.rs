//! The avatar the live-host tests render: a synthetic dataset given a FLAME identity, an
//! untrained (initialized) small model exported as an avatar file at downscale 2, and FLAME
//! model files written by hand: one on the avatar's template (a random FLAME-structured model:
//! FLAME itself is licence-gated) and one of another topology (a face fewer).

#![allow(dead_code)]

#[path = "../../../cli/tests/common/flame_skinning.rs"]
mod flame_skinning;
#[path = "../../../trainer/tests/common/mod.rs"]
mod trainer_common;

use std::path::{Path, PathBuf};

use avatar::file::AvatarFile;
use data::flame::{FlameFrame, FlameIdentity};
use texavatars::dataset::Dataset;
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;

use flame_skinning::skinning;

/// Shape components of the written FLAME models.
pub const N_SHAPE: usize = 10;
/// Expression components of the written FLAME models.
pub const N_EXPR: usize = 40;

/// What the tests load.
pub struct Fixture {
    pub ds: Dataset,
    pub file: AvatarFile,
    pub avatar: PathBuf,
    /// A FLAME model on the avatar's template.
    pub flame: PathBuf,
    /// A FLAME model with one face fewer.
    pub foreign: PathBuf,
}

/// Deterministic numbers in [-1, 1).
pub struct Lcg(u64);

impl Lcg {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03)
    }

    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    pub fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

/// Builds the fixture in `dir`.
pub fn fixture(dir: &Path) -> Fixture {
    let data = dir.join("head");
    // The trainer suites' tiny dataset, larger and with fewer frames.
    let synth = SynthConfig { width: 80, height: 96, train_frames: 2, free_frames: 1, ..trainer_common::tiny_config() };
    texavatars::synth::generate(&synth, &data).unwrap();
    let mut ds = texavatars::dataset::load(&data).unwrap();
    ds.flame = Some(FlameIdentity { shape: Lcg::new(3).vec(N_SHAPE, 1.0), static_offset: None });
    let gpu = texavatars_tests::gpu();
    let cfg = TrainConfig { downscale: 2, ..TrainConfig::small() };
    let trainer = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let params = gpu.download(&trainer.model.stack.params).unwrap();
    let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    drop(trainer);
    let avatar = dir.join("avatar.safetensors");
    file.write(&avatar).unwrap();
    let (flame, foreign) = (dir.join("flame.safetensors"), dir.join("foreign.safetensors"));
    write_flame_model(&ds.template.positions, &ds.template.faces, &flame);
    write_flame_model(&ds.template.positions, &ds.template.faces[1..], &foreign);
    Fixture { ds, file, avatar, flame, foreign }
}

/// A FLAME-structured model (5 joints) on `positions` and `faces`, as `scripts/convert_flame.py`
/// lays it out: small random blendshapes, each vertex regressing one joint, random weights.
pub fn write_flame_model(positions: &[[f32; 3]], faces: &[[u32; 3]], path: &Path) {
    let nv = positions.len();
    let mut rng = Lcg::new(5);
    let v_template: Vec<f64> = positions.iter().flatten().map(|&x| f64::from(x)).collect();
    let (j_regressor, weights) = skinning(nv, || rng.next());
    let faces: Vec<f64> = faces.iter().flatten().map(|&i| f64::from(i)).collect();
    let arrays: Vec<(&str, Vec<usize>, Vec<f64>, bool)> = vec![
        ("v_template", vec![nv, 3], v_template, false),
        ("shapedirs", vec![nv, 3, N_SHAPE + N_EXPR], rng.vec(nv * 3 * (N_SHAPE + N_EXPR), 2e-4), false),
        ("posedirs", vec![36, nv * 3], rng.vec(36 * nv * 3, 1e-3), false),
        ("J_regressor", vec![5, nv], j_regressor, false),
        ("weights", vec![nv, 5], weights, false),
        ("faces", vec![faces.len() / 3, 3], faces, true),
    ];
    std::fs::write(path, safetensors(&arrays, N_SHAPE)).unwrap();
}

/// Safetensors bytes (u64 header length, JSON header padded with spaces to 8 bytes, data) of
/// float64 arrays, or int32 ones where the flag is set.
fn safetensors(arrays: &[(&str, Vec<usize>, Vec<f64>, bool)], n_shape: usize) -> Vec<u8> {
    let (mut entries, mut data) = (Vec::new(), Vec::new());
    for (name, shape, values, int) in arrays {
        let start = data.len();
        for &v in values {
            if *int {
                data.extend_from_slice(&(v as i32).to_le_bytes());
            } else {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let dims: Vec<String> = shape.iter().map(ToString::to_string).collect();
        let dtype = if *int { "I32" } else { "F64" };
        entries.push(format!(
            "\"{name}\":{{\"dtype\":\"{dtype}\",\"shape\":[{}],\"data_offsets\":[{start},{}]}}",
            dims.join(","),
            data.len()
        ));
    }
    entries.push(format!("\"__metadata__\":{{\"n_shape\":\"{n_shape}\"}}"));
    let mut header = format!("{{{}}}", entries.join(",")).into_bytes();
    while header.len() % 8 != 0 {
        header.push(b' ');
    }
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend(header);
    out.extend(data);
    out
}

/// The FLAME parameters the tests drive with, all exactly float32 values (the C ABI takes
/// float32): `seed` varies them.
pub fn flame_frame(seed: u64) -> FlameFrame {
    let mut rng = Lcg::new(seed);
    let mut small =
        |n: usize, scale: f64| -> Vec<f64> { rng.vec(n, scale).into_iter().map(|x| f64::from(x as f32)).collect() };
    let three = |v: Vec<f64>| [v[0], v[1], v[2]];
    FlameFrame {
        expr: small(20, 1.0),
        rotation: three(small(3, 0.1)),
        neck: three(small(3, 0.1)),
        jaw: three(small(3, 0.2)),
        eyes: {
            let e = small(6, 0.1);
            [e[0], e[1], e[2], e[3], e[4], e[5]]
        },
        translation: three(small(3, 0.002)),
    }
}

/// Little-endian float32 bytes.
pub fn f32s(out: &mut Vec<u8>, values: impl IntoIterator<Item = f32>) {
    values.into_iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
}

/// A file of little-endian float32s.
pub fn read_f32s(path: &Path) -> Vec<f32> {
    std::fs::read(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Whether `a` and `b` are the same floats, bit for bit.
pub fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}
