//! The hand-made hostile inputs in `fuzz/regressions/` are refused with an error that names the
//! field or size at fault (not merely without a crash, which `corpus.rs` checks).

use std::path::{Path, PathBuf};

fn regression(target: &str, name: &str) -> (PathBuf, Vec<u8>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../regressions").join(target).join(name);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (path, bytes)
}

/// The error of reading `fuzz/regressions/avatar_file/<name>.safetensors`.
fn avatar(name: &str) -> String {
    let (path, bytes) = regression("avatar_file", &format!("{name}.safetensors"));
    match avatar::file::AvatarFile::from_bytes(&bytes, &path) {
        Ok(_) => panic!("{name}: read without an error"),
        Err(e) => e.to_string(),
    }
}

fn has(e: &str, words: &[&str]) {
    assert!(words.iter().all(|w| e.contains(w)), "expected {words:?} in: {e}");
}

#[test]
fn hostile_avatar_metadata_is_refused_naming_the_field() {
    // The `play` panic (an assert on g² in sample_grid) and the silent multi-minute UV tables.
    has(&avatar("meta_g_huge"), &["metadata field `forward_config`", "g = 1048576", "at most 2048"]);
    has(&avatar("meta_g_usize_max"), &["forward_config", "at most 2048"]);
    has(&avatar("meta_width_huge"), &["forward_config", "channel width of 1099511627776"]);
    has(&avatar("meta_feature_channels_huge"), &["forward_config", "1073741824"]);
    has(&avatar("meta_many_layers"), &["model.appearance_convs has 1000 layers"]);
    // 1 GiB of tile bins on the device before: now refused from the metadata.
    has(&avatar("meta_intersections_huge"), &["intersections_per_gaussian", "(0, 1024]"]);
    has(&avatar("meta_camera_width_zero"), &["metadata field `cameras`", "camera 0 (\"cam00\")", "0×32"]);
    has(&avatar("meta_camera_width_max"), &["cameras", "4294967295×4294967295", "1..=8192"]);
    has(&avatar("meta_camera_fx_zero"), &["cameras", "focal lengths 0"]);
    has(&avatar("meta_downscale_huge"), &["cameras", "smaller than the downscale 4294967295"]);
    has(&avatar("meta_downscale_negative"), &["metadata field `downscale`", "not a whole number"]);
    has(&avatar("meta_iteration_nan"), &["metadata field `iteration`"]);
    has(&avatar("meta_forward_config_deep"), &["metadata field `forward_config`"]);
    has(&avatar("lie_billion_vertices_in_8_bytes"), &["not a readable avatar file"]);
    has(&avatar("tensor_face_index_out_of_range"), &["tensor `template.faces`", "1000000000"]);
    has(&avatar("tensor_empty_template"), &["uv.sample_points"]);
}

#[test]
fn hostile_npz_archives_are_refused_before_they_cost_memory() {
    let npz = |name: &str| {
        let (path, bytes) = regression("npz", name);
        data::npz::parse_npz(&path, &bytes).expect_err(name).to_string()
    };
    has(&npz("npy_shape_product_times_width_overflows.npz"), &["elements; arrays of at most 33554432"]);
    has(&npz("npy_billion_elements_no_data.npz"), &["1000000000 elements"]);
    has(&npz("directory_size_claims_4gib.npz"), &["4294967294 bytes; entries of at most 268435456"]);
    has(&npz("directory_size_smaller_than_stream.npz"), &["the directory says 100"]);
    has(&npz("zip64_record_offset_near_usize_max.npz"), &["bad zip64 record"]);
    has(&npz("zip64_local_offset_near_u64_max.npz"), &["zip local header missing"]);
    has(&npz("zip64_sizes_u64_max.npz"), &["entries of at most"]);
}

#[test]
fn other_hostile_inputs_are_refused_naming_the_size() {
    let (_, png) = regression("png", "header_65535x65535_rgba16.png");
    has(&data::dataset::decode_png(&png, [0.0; 3]).unwrap_err().to_string(), &["65535×65535", "16777216 pixels"]);
    let (path, toml) = regression("batch_manifest", "sweep_product_1e20.toml");
    let m = texavatars_cli::batch::Manifest::parse(std::str::from_utf8(&toml).unwrap(), &path).unwrap();
    has(&m.expand(&path, Path::new("/nonexistent")).unwrap_err().to_string(), &["over 10000 jobs"]);
    for name in ["tobj_relative_index_past_start_overflows.obj", "tobj_texcoord_index_near_usize_max.obj"] {
        let (path, obj) = regression("obj", name);
        has(&data::dataset::obj::parse_obj(&path, &obj).unwrap_err().to_string(), &["face index", "1-based"]);
    }
    let (_, manifest) = regression("dataset_manifest", "template_dev_zero.json");
    let dir = std::env::temp_dir().join(format!("texavatars-refusals-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("dataset.json"), manifest).unwrap();
    let e = data::dataset::load_with(&dir, &data::dataset::LoadOptions { keep_images: false, threads: 1 });
    std::fs::remove_dir_all(&dir).unwrap();
    has(&e.unwrap_err().to_string(), &["/dev/zero", "not a regular file"]);
}
