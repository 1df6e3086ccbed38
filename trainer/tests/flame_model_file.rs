//! The FLAME model file (`scripts/convert_flame.py`'s output, written here byte for byte
//! the way the script writes it): loading, and a clear error for every malformed case.

mod flame_support;

use flame_support::{safetensors_bytes, scratch, Arr, TestModel};
use texavatars::flame::{FlameFile, FlameParams};

/// `m` written by [`TestModel::write`] into a fresh scratch directory `name`, and loaded.
fn written_and_loaded(name: &str, m: &TestModel) -> FlameFile {
    let path = scratch(name).join("flame.safetensors");
    m.write(&path);
    FlameFile::load(&path).unwrap()
}

#[test]
fn loads_what_the_conversion_script_writes() {
    let m = TestModel::new(3, 4, 5, 300, 100);
    let f = written_and_loaded("model-ok", &m);
    assert_eq!((f.model.vertex_count(), f.model.n_shape, f.model.n_expr), (20, 300, 100));
    assert_eq!(f.model, m.flame);
    assert_eq!(f.topology.faces.len(), 24);
    assert_eq!(f.topology.faces[1], [1, 5, 5 + 1]);
    let uvs = f.topology.uvs.as_ref().expect("uvs");
    assert_eq!((uvs.uvs.len(), uvs.face_uvs.len()), (20, 24));
    // Weights sum to one, so the zero pose returns the template itself.
    let rest = f.model.lbs(&FlameParams::default()).unwrap();
    for (a, b) in rest.vertices.iter().flatten().zip(&m.v_template) {
        assert!((a - b).abs() < 1e-15);
    }
    // A shape coefficient moves vertices along its blendshape column.
    let mut shape = vec![0.0; 300];
    shape[7] = 2.0;
    let moved = f.model.lbs(&FlameParams { shape, ..Default::default() }).unwrap();
    let k = 400;
    let expected = m.v_template[4] + 2.0 * m.flame.shapedirs[4 * k + 7];
    assert!((moved.vertices[1][1] - expected).abs() < 1e-15);
}

#[test]
fn n_shape_metadata_splits_shape_from_expression() {
    let f = written_and_loaded("model-nshape", &TestModel::new(4, 3, 3, 10, 5));
    assert_eq!((f.model.n_shape, f.model.n_expr), (10, 5));
}

fn load_err(name: &str, arrays: Vec<(&str, Arr)>) -> String {
    let dir = scratch(name);
    let path = dir.join("bad.safetensors");
    std::fs::write(&path, safetensors_bytes(&arrays, &[])).unwrap();
    let e = FlameFile::load(&path).unwrap_err().to_string();
    assert!(e.contains(&path.display().to_string()), "error does not name the file: {e}");
    e
}

fn without(m: &TestModel, name: &str) -> Vec<(&'static str, Arr)> {
    m.arrays().into_iter().filter(|(n, _)| *n != name).collect()
}

fn replaced(m: &TestModel, name: &'static str, a: Arr) -> Vec<(&'static str, Arr)> {
    let mut arrays = without(m, name);
    arrays.push((name, a));
    arrays
}

#[test]
fn malformed_model_files_name_the_array_and_expected_shape() {
    let m = TestModel::new(5, 4, 5, 300, 100);
    let e = load_err("missing-posedirs", without(&m, "posedirs"));
    assert!(e.contains("missing array `posedirs`") && e.contains("[36, 60]") && e.contains("convert_flame.py"), "{e}");
    let e = load_err("missing-faces", without(&m, "faces"));
    assert!(e.contains("missing array `faces`") && e.contains("[_, 3]"), "{e}");
    let e = load_err("bad-shapedirs", replaced(&m, "shapedirs", Arr::F64(vec![20, 400], vec![0.0; 8000])));
    assert!(e.contains("array `shapedirs` has shape [20, 400], expected [20, 3, _]"), "{e}");
    let e = load_err("bad-weights", replaced(&m, "weights", Arr::F64(vec![20, 4], vec![0.25; 80])));
    assert!(e.contains("array `weights` has shape [20, 4], expected [20, 5]"), "{e}");
    let e = load_err("bad-regressor", replaced(&m, "J_regressor", Arr::F64(vec![5, 19], vec![0.0; 95])));
    assert!(e.contains("array `J_regressor` has shape [5, 19], expected [5, 20]"), "{e}");
    let e = load_err("only-shape", replaced(&m, "shapedirs", Arr::F64(vec![20, 3, 300], vec![0.0; 18000])));
    assert!(e.contains("`shapedirs` has 300 components"), "{e}");
    let mut faces = m.faces.clone();
    faces[4] = 20;
    let e = load_err("bad-face", replaced(&m, "faces", Arr::I32(vec![24, 3], faces)));
    assert!(e.contains("array `faces` holds index 20, outside 0..20"), "{e}");
    let e = load_err("half-uvs", without(&m, "face_uvs"));
    assert!(e.contains("only one of `uvs`"), "{e}");
    let mut nan = m.v_template.clone();
    nan[3] = f64::NAN;
    let e = load_err("nan", replaced(&m, "v_template", Arr::F64(vec![20, 3], nan)));
    assert!(e.contains("`v_template` has non-finite values"), "{e}");

    let dir = scratch("model-garbage");
    let path = dir.join("generic_model.pkl");
    std::fs::write(&path, b"\x80\x02}q\x00(X\x0b\x00\x00\x00not safetensors").unwrap();
    let e = FlameFile::load(&path).unwrap_err().to_string();
    assert!(e.contains("not a valid safetensors file") && e.contains("convert_flame.py"), "{e}");
    let e = FlameFile::load(&dir.join("absent.safetensors")).unwrap_err().to_string();
    assert!(e.contains("absent.safetensors") && e.contains("cannot read the FLAME model file"), "{e}");
}

/// `sin(seed + 0.37 i) · 0.01` at flat index `i`: the values `scripts/test_convert_flame.py`
/// puts into its fake FLAME pickle.
fn formula(seed: f64, i: usize) -> f64 {
    (seed + 0.37 * i as f64).sin() * 0.01
}

#[test]
fn reads_the_conversion_scripts_real_output() {
    // Written by `python3 scripts/test_convert_flame.py --fixture …` (numpy needed there,
    // not here) from a pickle with chumpy `shapedirs`/`weights` and a csc J_regressor.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/convert_flame_fixture.safetensors");
    let f = FlameFile::load(&path).unwrap();
    let m = &f.model;
    let nv = 12;
    assert_eq!((m.vertex_count(), m.n_shape, m.n_expr), (nv, 300, 100));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-15;
    assert!(m.v_template.iter().flatten().enumerate().all(|(i, &v)| close(v, formula(1.0, i))));
    assert!(m.shapedirs.iter().enumerate().all(|(i, &v)| close(v, formula(2.0, i))));
    // The pickle's posedirs [V, 3, 36] arrive transposed to [36, V·3].
    for p in 0..36 {
        for vc in 0..nv * 3 {
            assert!(close(m.posedirs[p * nv * 3 + vc], formula(4.0, vc * 36 + p)), "posedirs[{p}, {vc}]");
        }
    }
    // The sparse regressor arrives dense, with its zeros where the script dropped entries.
    let mut zeros = 0;
    for (i, &v) in m.j_regressor.iter().enumerate() {
        let want = formula(3.0, i).abs();
        let want = if want < 0.004 { 0.0 } else { want };
        zeros += usize::from(want == 0.0);
        assert!(close(v, want), "J_regressor flat {i}: {v} vs {want}");
    }
    assert!(zeros > 0, "the fixture's regressor should be sparse");
    assert!(m.weights.iter().enumerate().all(|(i, &v)| close(v, formula(5.0, i).abs())));
    assert_eq!(f.topology.faces.len(), 12);
    assert_eq!(f.topology.faces[1], [1, 4, 5]);
    let uvs = f.topology.uvs.as_ref().unwrap();
    assert_eq!(uvs.face_uvs, f.topology.faces);
    assert!((uvs.uvs[3][0] - 0.25).abs() < 1e-7 && (uvs.uvs[3][1] - 0.75).abs() < 1e-7);
}
