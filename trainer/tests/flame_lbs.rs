//! FLAME linear blend skinning against the float64 reference vectors
//! (`tests/reference/flame_lbs.safetensors` at the workspace root, a random 60-vertex FLAME-structured model and
//! four cases), plus the model reader's error messages.

use safetensors::SafeTensors;
use std::path::{Path, PathBuf};
use texavatars::flame::{FlameModel, FlameParams};

fn reference_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference/flame_lbs.safetensors")
}

fn f64s(st: &SafeTensors, name: &str) -> Vec<f64> {
    let t = st.tensor(name).unwrap_or_else(|_| panic!("reference has no {name}"));
    assert_eq!(t.dtype(), safetensors::Dtype::F64, "{name}");
    t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
}

fn arr<const N: usize>(v: Vec<f64>) -> [f64; N] {
    v.try_into().expect("length")
}

fn rows(v: Vec<f64>) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Largest |a − b| / max(|b|, 1e-3 · max|ref|) over all coordinates: relative error that
/// does not blow up on coordinates that happen to be near zero.
fn max_rel(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs() / y.abs().max(1e-3 * scale))
        .fold(0.0, f64::max)
}

fn case(st: &SafeTensors, c: usize, static_offset: &[[f64; 3]]) -> FlameParams {
    FlameParams {
        shape: f64s(st, &format!("shape_{c}")),
        expr: f64s(st, &format!("expr_{c}")),
        rotation: arr(f64s(st, &format!("rotation_{c}"))),
        neck: arr(f64s(st, &format!("neck_pose_{c}"))),
        jaw: arr(f64s(st, &format!("jaw_pose_{c}"))),
        eyes: arr(f64s(st, &format!("eyes_pose_{c}"))),
        translation: arr(f64s(st, &format!("translation_{c}"))),
        static_offset: Some(static_offset.to_vec()),
        dynamic_offset: None,
    }
}

#[test]
fn lbs_matches_reference_vectors_to_1e9_relative() {
    let bytes = std::fs::read(reference_path()).expect("tests/reference/flame_lbs.safetensors");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let model = FlameModel::from_safetensors(&reference_path(), &bytes).unwrap();
    assert_eq!((model.vertex_count(), model.n_shape, model.n_expr), (60, 300, 100));
    let static_offset = rows(f64s(&st, "static_offset"));
    let mut worst = (0.0f64, 0.0f64);
    let mut cases = 0;
    while st.tensor(&format!("verts_{cases}")).is_ok() {
        let c = cases;
        let out = model.lbs(&case(&st, c, &static_offset)).unwrap();
        let verts = rows(f64s(&st, &format!("verts_{c}")));
        let joints = rows(f64s(&st, &format!("joints_{c}")));
        // The reference's `joints` are the rest joints J_regressor · v_shaped.
        let (ev, ej) = (max_rel(&out.vertices, &verts), max_rel(&out.rest_joints, &joints));
        eprintln!("case {c}: max relative error vertices {ev:.3e}, joints {ej:.3e}");
        assert!(ev <= 1e-9, "case {c}: vertices off by {ev:e} relative");
        assert!(ej <= 1e-9, "case {c}: rest joints off by {ej:e} relative");
        // The root rotates about itself, so the posed root is the rest root moved by the translation.
        let t = case(&st, c, &static_offset).translation;
        let moved = [[joints[0][0] + t[0], joints[0][1] + t[1], joints[0][2] + t[2]]];
        assert!(max_rel(&out.joints[..1], &moved) <= 1e-12, "case {c}: posed root {:?} vs {moved:?}", out.joints[0]);
        // The case must actually be posed, or the comparison would not test skinning.
        let rest =
            model.lbs(&FlameParams { static_offset: Some(static_offset.clone()), ..Default::default() }).unwrap();
        assert!(max_rel(&rest.vertices, &verts) > 1e-2, "case {c} is indistinguishable from the rest pose");
        worst = (worst.0.max(ev), worst.1.max(ej));
        cases += 1;
    }
    assert_eq!(cases, 4, "the reference holds four cases");
    eprintln!("worst over {cases} cases: vertices {:.3e}, joints {:.3e}", worst.0, worst.1);
}

#[test]
fn each_term_of_the_model_matters() {
    // Dropping any one ingredient must break the match, so the 1e-9 test above covers
    // static_offset, pose correctives, expression and the translation.
    let bytes = std::fs::read(reference_path()).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let model = FlameModel::from_safetensors(&reference_path(), &bytes).unwrap();
    let so = rows(f64s(&st, "static_offset"));
    let verts = rows(f64s(&st, "verts_1"));
    let good = case(&st, 1, &so);
    let mut no_posedirs = model.clone();
    no_posedirs.posedirs.iter_mut().for_each(|v| *v = 0.0);
    let variants: Vec<(&str, FlameModel, FlameParams)> = vec![
        ("static_offset", model.clone(), FlameParams { static_offset: None, ..good.clone() }),
        ("expression", model.clone(), FlameParams { expr: vec![], ..good.clone() }),
        ("translation", model.clone(), FlameParams { translation: [0.0; 3], ..good.clone() }),
        ("jaw", model.clone(), FlameParams { jaw: [0.0; 3], ..good.clone() }),
        ("pose correctives", no_posedirs, good.clone()),
    ];
    for (what, m, p) in variants {
        let e = max_rel(&m.lbs(&p).unwrap().vertices, &verts);
        assert!(e > 1e-6, "without {what} the vertices still match ({e:e})");
    }
}

#[test]
fn too_many_coefficients_and_wrong_offsets_are_errors() {
    let bytes = std::fs::read(reference_path()).unwrap();
    let model = FlameModel::from_safetensors(&reference_path(), &bytes).unwrap();
    let e = model.lbs(&FlameParams { expr: vec![0.0; 101], ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("`expr` has 101 coefficients, the model has 100"), "{e}");
    let e = model.lbs(&FlameParams { shape: vec![0.0; 301], ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("`shape` has 301"), "{e}");
    let e = model
        .lbs(&FlameParams { static_offset: Some(vec![[0.0; 3]; 59]), ..Default::default() })
        .unwrap_err()
        .to_string();
    assert!(e.contains("`static_offset` has 59 rows") && e.contains("[60, 3]"), "{e}");
}
