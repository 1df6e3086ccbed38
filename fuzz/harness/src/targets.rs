//! The fuzz targets: each feeds its input to one reader through the entry the program uses and
//! drops the result. An `Err` is the reader doing its job; a panic, a hang or a huge allocation
//! is a finding.

use std::path::Path;

use crate::{parts, scratch};

/// The avatar file (`AvatarFile::from_bytes`, what `AvatarFile::read`, `play` and the C ABI's
/// `txav_avatar_load` decode): safetensors header, metadata JSON, tables, CRC, UV tables.
pub fn avatar_file(bytes: &[u8]) {
    let _ = avatar::file::AvatarFile::from_bytes(bytes, Path::new("fuzz.avatar"));
}

/// [`avatar_file`] of `header ‖ 0 ‖ tensors` with a consistent length prefix and `data_crc32`.
pub fn avatar_parts(input: &[u8]) {
    let (header, payload) = parts::split(input);
    let mut file = parts::safetensors(header, payload);
    parts::fix_avatar_crc(&mut file);
    avatar_file(&file);
}

/// A training checkpoint (`Checkpoint::decode`, what resuming reads).
pub fn checkpoint(bytes: &[u8]) {
    let _ = texavatars::checkpoint::Checkpoint::decode(bytes, Path::new("fuzz.ckpt"));
}

/// [`checkpoint`] of `header ‖ 0 ‖ arrays` with a consistent length and CRC.
pub fn checkpoint_parts(input: &[u8]) {
    let (header, payload) = parts::split(input);
    checkpoint(&parts::checkpoint(header, payload));
}

/// A dataset's `dataset.json` (`data::dataset::load_with`, one thread), in a folder whose other
/// files are those [`dataset_files`] left there.
pub fn dataset_manifest(bytes: &[u8]) {
    let dir = dataset_files();
    std::fs::write(dir.join(data::dataset::MANIFEST), bytes).expect("scratch manifest written");
    let options = data::dataset::LoadOptions { keep_images: false, threads: 1 };
    let _ = data::dataset::load_with(dir, &options);
}

/// The scratch dataset folder, with a one-triangle `template.obj` (the file a manifest names
/// most often) so that a mutated manifest gets to the checks after the template.
fn dataset_files() -> &'static Path {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";
        scratch::file("dataset/template.obj", obj.as_bytes()).parent().expect("in a folder").to_path_buf()
    })
}

/// A dataset OBJ mesh (`data::dataset::obj::parse_obj`, through tobj).
pub fn obj(bytes: &[u8]) {
    let _ = data::dataset::obj::parse_obj(Path::new("fuzz.obj"), bytes);
}

/// A dataset image (`data::dataset::decode_png`).
pub fn png(bytes: &[u8]) {
    let _ = data::dataset::decode_png(bytes, [1.0, 1.0, 1.0]);
}

/// An `.npz` archive (`data::npz::parse_npz`), then read as a FLAME sequence (`play --drive`,
/// `parse_flame_sequence` at FLAME 2023's 100 expression components) and as one NeRSemble
/// `flame_param/*.npz` file (`read_flame_params`, for a 4-vertex model).
pub fn npz(bytes: &[u8]) {
    let path = Path::new("fuzz.npz");
    if let Ok(arrays) = data::npz::parse_npz(path, bytes) {
        let _ = data::import::parse_flame_sequence(path, &arrays, 100);
        let file = scratch::file("flame_param.npz", bytes);
        let _ = data::import::read_flame_params(&file, tiny_flame());
    }
}

/// A FLAME model of 4 vertices, 3 shape and 2 expression components (the arrays' values do
/// not matter to a parameter file's checks, only the counts).
fn tiny_flame() -> &'static data::flame::FlameModel {
    static MODEL: std::sync::OnceLock<data::flame::FlameModel> = std::sync::OnceLock::new();
    MODEL.get_or_init(|| {
        let (nv, comps, joints) = (4, 5, data::flame::JOINTS);
        data::flame::FlameModel {
            v_template: vec![[0.0; 3]; nv],
            shapedirs: vec![0.0; nv * 3 * comps],
            n_shape: 3,
            n_expr: comps - 3,
            posedirs: vec![0.0; data::flame::POSE_FEATURES * nv * 3],
            j_regressor: vec![0.25; joints * nv],
            weights: vec![0.2; nv * joints],
        }
    })
}

/// A FLAME model file (`FlameFile::load`: `FlameModel::from_safetensors`, then its faces and
/// UVs); the reader takes a path only.
pub fn flame_model(bytes: &[u8]) {
    let _ = data::flame::FlameFile::load(&scratch::file("flame.safetensors", bytes));
}

/// [`flame_model`] of `header ‖ 0 ‖ tensors` with a consistent length prefix.
pub fn flame_model_parts(input: &[u8]) {
    let (header, payload) = parts::split(input);
    flame_model(&parts::safetensors(header, payload));
}

/// A Slurm batch manifest (`Manifest::parse`, then `expand`: the TOML, `[slurm]`, each job's
/// settings and the sweep's product); relative paths resolve in an empty scratch folder.
pub fn batch_manifest(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else { return };
    let path = Path::new("fuzz.toml");
    if let Ok(m) = texavatars_cli::batch::Manifest::parse(text, path) {
        let _ = m.expand(path, &scratch::dir().join("batch"));
    }
}

/// The kernel runner's input safetensors (`TensorFile::parse`).
pub fn kernel_tensors(bytes: &[u8]) {
    let _ = texavatars_cli::kernel_runner::tensors::TensorFile::parse(bytes);
}

/// A training configuration JSON laid over the `small` preset (`TrainConfig::from_json_over`,
/// what `train --config` reads), checked.
pub fn train_config(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else { return };
    let _ = texavatars::model::TrainConfig::from_json_over(&texavatars::model::TrainConfig::small(), text);
}

/// A UV template OBJ as the NeRSemble importer reads it (`parse_template_obj`, file order).
pub fn template_obj(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else { return };
    let _ = data::import::parse_template_obj(text);
}

/// A NeRSemble export's `transforms_*.json` (`read_transforms`, then each frame's camera).
pub fn transforms(bytes: &[u8]) {
    if let Ok(frames) = data::import::read_transforms(&scratch::file("transforms.json", bytes)) {
        for f in &frames {
            let _ = f.camera();
        }
    }
}
