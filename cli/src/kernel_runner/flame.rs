//! Runner adapter for FLAME linear blend skinning (CPU, float64: the `flame_lbs` reference
//! file). The model arrays and one or more parameter sets — unsuffixed, or `_0`, `_1`, … as in
//! the reference — come from the input file; each set gives `verts[_k]` and `joints[_k]` (the
//! rest joints `J_regressor · v_shaped`, as the reference stores them).

use std::path::Path;

use texavatars::flame::FlameModel;
use texavatars::flame::FlameParams;

use super::dims::{D3, E, S, V};
use super::tensors::{Dim, Outputs};
use super::{KernelInfo, RunnerError, Session, TensorInfo};

const fn f64_tensor(name: &'static str, dims: &'static [Dim]) -> TensorInfo {
    TensorInfo { name, dtype: "float64", dims }
}

/// FLAME skinning.
pub static FLAME_LBS: KernelInfo = KernelInfo {
    name: "flame_lbs",
    about: "FLAME linear blend skinning on the CPU in float64 (5 joints, shape + expression + pose-corrective blendshapes, static_offset, translation); parameter sets unsuffixed or _0, _1, ...",
    params: &[("n_shape", "shape components in shapedirs (default 300)")],
    inputs: &[
        f64_tensor("v_template", &[V, D3]),
        f64_tensor("shapedirs", &[V, D3, Dim::Named("S+E")]),
        f64_tensor("posedirs", &[Dim::Fixed(36), Dim::Named("V*3")]),
        f64_tensor("J_regressor", &[Dim::Fixed(5), V]),
        f64_tensor("weights", &[V, Dim::Fixed(5)]),
        f64_tensor("static_offset", &[V, D3]),
        f64_tensor("shape[_k]", &[S]),
        f64_tensor("expr[_k]", &[E]),
        f64_tensor("rotation[_k]", &[D3]),
        f64_tensor("neck_pose[_k]", &[D3]),
        f64_tensor("jaw_pose[_k]", &[D3]),
        f64_tensor("eyes_pose[_k]", &[Dim::Fixed(6)]),
        f64_tensor("translation[_k]", &[D3]),
    ],
    outputs: &[f64_tensor("verts[_k]", &[V, D3]), f64_tensor("joints[_k]", &[Dim::Fixed(5), D3])],
    upstream: &[],
    grads: &[],
    unit: "vertices",
    run: run_flame_lbs,
};

fn vector<const K: usize>(s: &Session<'_>, name: &str) -> Result<[f64; K], RunnerError> {
    let v = s.input.f64(name, &[Dim::Fixed(K)], &mut Default::default())?;
    Ok(std::array::from_fn(|i| v[i]))
}

fn run_flame_lbs(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let model = FlameModel::from_safetensors(Path::new("the input file"), s.input.bytes())
        .map_err(|e| RunnerError::BadParam { name: "model arrays".into(), reason: e.message })?;
    let nv = model.vertex_count();
    let static_offset = s.input.f64("static_offset", &[Dim::Fixed(nv), D3], &mut Default::default())?;
    let suffixes = s.input.suffixes("shape", "[S]")?;
    let mut cases = Vec::new();
    for sfx in &suffixes {
        let one = |name: &str| format!("{name}{sfx}");
        let shape = s.input.f64(&one("shape"), &[S], &mut Default::default())?;
        let expr = s.input.f64(&one("expr"), &[E], &mut Default::default())?;
        let params = FlameParams {
            shape,
            expr,
            rotation: vector(s, &one("rotation"))?,
            neck: vector(s, &one("neck_pose"))?,
            jaw: vector(s, &one("jaw_pose"))?,
            eyes: vector(s, &one("eyes_pose"))?,
            translation: vector(s, &one("translation"))?,
            static_offset: Some(static_offset.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()),
            dynamic_offset: None,
        };
        // Validate once (and fail naming the parameter) before timing.
        model.lbs(&params).map_err(|e| RunnerError::BadParam { name: format!("parameters{sfx}"), reason: e.0 })?;
        cases.push((sfx.clone(), params));
    }
    let mut results = Vec::new();
    s.time_host(nv * cases.len(), &mut || {
        results = cases.iter().map(|(_, p)| model.lbs(p).expect("validated above")).collect();
    });
    let mut out = Outputs::default();
    for ((sfx, _), r) in cases.iter().zip(&results) {
        out.f64(&format!("verts{sfx}"), vec![nv, 3], r.vertices.iter().flatten().copied().collect());
        out.f64(&format!("joints{sfx}"), vec![5, 3], r.rest_joints.iter().flatten().copied().collect());
    }
    Ok(out)
}
