//! The float32 tables the GPU skinning kernel (`engine::kernels::flame`) takes, with the
//! identity fixed: one avatar's shape (and static offset) baked in once, in float64.
//!
//! Per frame only the expression, the five joint rotations and the translation change
//! ([`FlameFrame`], packed by [`FlameRig::pack_frame`]). Because the joint regressor is linear,
//! the rest joints are `J·base + (J·expr_dirs)·expr`: the regressed tables
//! ([`FlameRig::joint_base`], [`FlameRig::joint_expr_dirs`]) are precomputed here, so the GPU
//! never reduces over the vertices. The result equals [`FlameModel::lbs`] with the same shape,
//! offset and frame parameters, up to float32 rounding.
//!
//! Layouts (row-major, float32): `base [V,3]`, `expr_dirs [V,3,E]`, `pose_dirs [36, V·3]`,
//! `weights [V,5]`, `joint_base [5,3]`, `joint_expr_dirs [5,3,E]`; a packed frame is
//! `[expr E | rotation 3 | neck 3 | jaw 3 | left eye 3 | right eye 3 | translation 3]`.

use super::{FlameModel, FlameParams, ParamError, JOINTS};

/// Values per packed frame besides the expression: five rotations and a translation.
pub const FRAME_POSE_VALUES: usize = 3 * JOINTS + 3;

/// One frame's driving parameters (axis-angle radians; translation in model units).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FlameFrame {
    pub expr: Vec<f64>,
    pub rotation: [f64; 3],
    pub neck: [f64; 3],
    pub jaw: [f64; 3],
    /// Left eye then right eye.
    pub eyes: [f64; 6],
    pub translation: [f64; 3],
}

/// An avatar's FLAME identity: the shape coefficients and optional per-vertex static offset
/// `[V]` its tracked meshes were made with (no expression, no pose). Driving keeps these and
/// takes everything else from the driver. The offset's rows are in the FLAME model's vertex
/// order (the order of FLAME's own files, which an imported dataset's OBJs keep).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FlameIdentity {
    pub shape: Vec<f64>,
    pub static_offset: Option<Vec<[f64; 3]>>,
}

impl FlameFrame {
    /// The frame of a dataset's codes: `expression` ψ (trailing zeros, the dataset's padding,
    /// dropped), `pose` θ `[rotation, neck, jaw, left eye, right eye]` (15 values, fewer are
    /// zero-padded) and the translation.
    pub fn from_codes(expression: &[f32], pose: &[f32], translation: [f64; 3]) -> Self {
        let used = expression.iter().rposition(|&x| x != 0.0).map_or(0, |k| k + 1);
        let p = |k: usize| f64::from(pose.get(k).copied().unwrap_or(0.0));
        let v3 = |at: usize| [p(at), p(at + 1), p(at + 2)];
        Self {
            expr: expression[..used].iter().map(|&x| f64::from(x)).collect(),
            rotation: v3(0),
            neck: v3(3),
            jaw: v3(6),
            eyes: [p(9), p(10), p(11), p(12), p(13), p(14)],
            translation,
        }
    }

    /// The 15 pose values `[rotation, neck, jaw, left eye, right eye]` (the models' pose code θ).
    pub fn pose_code(&self) -> Vec<f32> {
        [self.rotation, self.neck, self.jaw].iter().flatten().chain(&self.eyes).map(|&x| x as f32).collect()
    }

    /// Full parameters with an identity's `shape` and `static_offset`.
    pub fn with_identity(&self, id: &FlameIdentity) -> FlameParams {
        FlameParams {
            shape: id.shape.clone(),
            expr: self.expr.clone(),
            rotation: self.rotation,
            neck: self.neck,
            jaw: self.jaw,
            eyes: self.eyes,
            translation: self.translation,
            static_offset: id.static_offset.clone(),
            dynamic_offset: None,
        }
    }
}

/// A model with one identity baked in (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct FlameRig {
    pub vertices: usize,
    pub n_expr: usize,
    pub base: Vec<f32>,
    pub expr_dirs: Vec<f32>,
    pub pose_dirs: Vec<f32>,
    pub weights: Vec<f32>,
    pub joint_base: Vec<f32>,
    pub joint_expr_dirs: Vec<f32>,
}

impl FlameModel {
    /// Bakes an identity (at most [`FlameModel::n_shape`] shape values, zero-padded; a static
    /// offset of `[V]` rows when present) into a rig.
    pub fn rig(&self, id: &FlameIdentity) -> Result<FlameRig, ParamError> {
        let (shape, static_offset) = (&id.shape[..], id.static_offset.as_deref());
        let nv = self.vertex_count();
        if shape.len() > self.n_shape {
            return Err(ParamError(format!(
                "`shape` has {} coefficients, the model has {}",
                shape.len(),
                self.n_shape
            )));
        }
        if let Some(o) = static_offset {
            if o.len() != nv {
                return Err(ParamError(format!(
                    "`static_offset` has {} rows, the model has {nv} vertices (expected shape [{nv}, 3])",
                    o.len()
                )));
            }
        }
        if let Some(k) = shape.iter().position(|x| !x.is_finite()) {
            return Err(ParamError(format!("shape[{k}] is not finite ({})", shape[k])));
        }
        if let Some(k) = static_offset.and_then(|o| o.iter().position(|r| r.iter().any(|x| !x.is_finite()))) {
            return Err(ParamError(format!("static_offset row {k} is not finite")));
        }
        let (ns, ne) = (self.n_shape, self.n_expr);
        let k = ns + ne;
        let mut base = vec![0.0f64; nv * 3];
        let mut expr_dirs = Vec::with_capacity(nv * 3 * ne);
        for v in 0..nv {
            for c in 0..3 {
                let dirs = &self.shapedirs[(v * 3 + c) * k..(v * 3 + c + 1) * k];
                let offset = static_offset.map_or(0.0, |o| o[v][c]);
                base[v * 3 + c] =
                    self.v_template[v][c] + offset + shape.iter().zip(dirs).map(|(a, b)| a * b).sum::<f64>();
                expr_dirs.extend_from_slice(&dirs[ns..]);
            }
        }
        let mut joint_base = vec![0.0f64; JOINTS * 3];
        let mut joint_expr_dirs = vec![0.0f64; JOINTS * 3 * ne];
        for j in 0..JOINTS {
            for (v, w) in self.j_regressor[j * nv..(j + 1) * nv].iter().enumerate() {
                if *w == 0.0 {
                    continue;
                }
                for c in 0..3 {
                    joint_base[j * 3 + c] += w * base[v * 3 + c];
                    let row = &expr_dirs[(v * 3 + c) * ne..(v * 3 + c + 1) * ne];
                    for (acc, d) in joint_expr_dirs[(j * 3 + c) * ne..(j * 3 + c + 1) * ne].iter_mut().zip(row) {
                        *acc += w * d;
                    }
                }
            }
        }
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Ok(FlameRig {
            vertices: nv,
            n_expr: ne,
            base: f32s(&base),
            expr_dirs: f32s(&expr_dirs),
            pose_dirs: f32s(&self.posedirs),
            weights: f32s(&self.weights),
            joint_base: f32s(&joint_base),
            joint_expr_dirs: f32s(&joint_expr_dirs),
        })
    }
}

impl FlameRig {
    /// The rig with its vertices renumbered: vertex `j` of the result is vertex `order[j]` of
    /// this one (`order` a permutation of `0..V`; the joint tables do not depend on the order).
    pub fn reordered(&self, order: &[usize]) -> FlameRig {
        assert_eq!(order.len(), self.vertices, "a permutation of the rig's vertices");
        let (e, v3) = (self.n_expr, 3 * self.vertices);
        let rows = |table: &[f32], width: usize| -> Vec<f32> {
            order.iter().flat_map(|&v| table[v * width..(v + 1) * width].iter().copied()).collect()
        };
        let pose_dirs = self.pose_dirs.chunks_exact(v3.max(1)).flat_map(|feature| rows(feature, 3)).collect();
        FlameRig {
            base: rows(&self.base, 3),
            expr_dirs: rows(&self.expr_dirs, 3 * e),
            pose_dirs,
            weights: rows(&self.weights, JOINTS),
            ..self.clone()
        }
    }

    /// Floats in a packed frame.
    pub fn frame_len(&self) -> usize {
        self.n_expr + FRAME_POSE_VALUES
    }

    /// Packs `f` for this rig ([`pack_frame`]).
    pub fn pack_frame(&self, f: &FlameFrame) -> Result<Vec<f32>, ParamError> {
        pack_frame(self.n_expr, f)
    }
}

/// Packs `f` for a model of `n_expr` expression components (module docs), zero-padding the expression; refuses more coefficients than the
/// model has and non-finite values, naming the parameter.
pub fn pack_frame(n_expr: usize, f: &FlameFrame) -> Result<Vec<f32>, ParamError> {
    if f.expr.len() > n_expr {
        return Err(ParamError(format!("`expr` has {} coefficients, the model has {}", f.expr.len(), n_expr)));
    }
    let mut out = vec![0.0f32; n_expr + FRAME_POSE_VALUES];
    let named: [(&str, &[f64]); 6] = [
        ("expr", &f.expr),
        ("rotation", &f.rotation),
        ("neck", &f.neck),
        ("jaw", &f.jaw),
        ("eyes", &f.eyes),
        ("translation", &f.translation),
    ];
    let mut at = 0;
    for (i, (name, values)) in named.into_iter().enumerate() {
        if let Some(k) = values.iter().position(|x| !x.is_finite()) {
            return Err(ParamError(format!("{name}[{k}] is not finite ({})", values[k])));
        }
        for (o, &x) in out[at..].iter_mut().zip(values) {
            *o = x as f32;
        }
        at += if i == 0 { n_expr } else { values.len() };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(nv: usize, n_shape: usize, n_expr: usize) -> FlameModel {
        let value = |i: usize| ((i * 7919) % 113) as f64 / 113.0 - 0.5;
        FlameModel {
            v_template: (0..nv).map(|v| [value(v), value(v + 1), value(v + 2)]).collect(),
            shapedirs: (0..nv * 3 * (n_shape + n_expr)).map(value).collect(),
            n_shape,
            n_expr,
            posedirs: (0..36 * nv * 3).map(|i| 0.1 * value(i + 5)).collect(),
            j_regressor: (0..JOINTS * nv).map(|i| value(i + 3).abs()).collect(),
            weights: (0..nv * JOINTS).map(|i| value(i + 9).abs()).collect(),
        }
    }

    #[test]
    fn codes_become_a_frame_and_pack_in_the_kernels_layout() {
        let pose: Vec<f32> = (0..15).map(|i| i as f32).collect();
        let f = FlameFrame::from_codes(&[0.5, 0.0, -1.0, 0.0, 0.0], &pose, [7.0, 8.0, 9.0]);
        assert_eq!(f.expr, vec![0.5, 0.0, -1.0], "the dataset's zero padding is dropped");
        assert_eq!((f.rotation, f.neck, f.jaw), ([0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]));
        assert_eq!(f.pose_code(), pose);
        let rig = model(4, 2, 3).rig(&FlameIdentity::default()).unwrap();
        let packed = rig.pack_frame(&f).unwrap();
        assert_eq!(packed.len(), 3 + FRAME_POSE_VALUES);
        assert_eq!(&packed[..3], &[0.5, 0.0, -1.0]);
        assert_eq!(&packed[3..18], &pose[..]);
        assert_eq!(&packed[18..], &[7.0, 8.0, 9.0]);
        let e = rig.pack_frame(&FlameFrame { expr: vec![0.0; 4], ..f.clone() }).unwrap_err();
        assert!(e.0.contains("`expr` has 4 coefficients, the model has 3"), "{e}");
        let e = rig.pack_frame(&FlameFrame { jaw: [0.0, f64::NAN, 0.0], ..f }).unwrap_err();
        assert!(e.0.contains("jaw[1] is not finite"), "{e}");
    }

    #[test]
    fn identities_are_checked_and_reordering_permutes_every_vertex_table() {
        let m = model(5, 2, 3);
        let e = m.rig(&FlameIdentity { shape: vec![0.0; 3], static_offset: None }).unwrap_err();
        assert!(e.0.contains("`shape` has 3 coefficients, the model has 2"), "{e}");
        let e = m.rig(&FlameIdentity { shape: vec![], static_offset: Some(vec![[0.0; 3]; 4]) }).unwrap_err();
        assert!(e.0.contains("`static_offset` has 4 rows") && e.0.contains("[5, 3]"), "{e}");
        let e = m.rig(&FlameIdentity { shape: vec![f64::INFINITY], static_offset: None }).unwrap_err();
        assert!(e.0.contains("shape[0] is not finite"), "{e}");

        let rig = m.rig(&FlameIdentity { shape: vec![0.3, -0.2], static_offset: Some(vec![[0.01; 3]; 5]) }).unwrap();
        let order = [3, 0, 4, 1, 2];
        let r = rig.reordered(&order);
        for (j, &v) in order.iter().enumerate() {
            assert_eq!(r.base[3 * j..3 * j + 3], rig.base[3 * v..3 * v + 3]);
            assert_eq!(r.expr_dirs[9 * j..9 * j + 9], rig.expr_dirs[9 * v..9 * v + 9]);
            assert_eq!(r.weights[5 * j..5 * j + 5], rig.weights[5 * v..5 * v + 5]);
            for f in 0..36 {
                assert_eq!(
                    r.pose_dirs[f * 15 + 3 * j..f * 15 + 3 * j + 3],
                    rig.pose_dirs[f * 15 + 3 * v..f * 15 + 3 * v + 3]
                );
            }
        }
        assert_eq!((&r.joint_base, &r.joint_expr_dirs), (&rig.joint_base, &rig.joint_expr_dirs));
    }
}
