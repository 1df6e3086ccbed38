//! FLAME linear blend skinning (float64), exactly the convention in `flame/mod.rs`.
//!
//! Input: a [`FlameModel`] and one frame's [`FlameParams`]. Output: [`LbsOutput`] with
//! the posed vertices `[V]` and the posed joints `[5]` (world space, translation applied).
//! Fewer shape/expression coefficients than the model has are zero-padded; more are an
//! error (naming the parameter and both counts).

use super::{rodrigues, FlameModel, ParamError, JOINTS, PARENTS, POSE_FEATURES};

/// One frame's FLAME parameters (axis-angle poses in radians).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FlameParams {
    pub shape: Vec<f64>,
    pub expr: Vec<f64>,
    pub rotation: [f64; 3],
    pub neck: [f64; 3],
    pub jaw: [f64; 3],
    /// Left eye then right eye.
    pub eyes: [f64; 6],
    pub translation: [f64; 3],
    /// Per-vertex offsets `[V]` added to the shaped template (before joint regression).
    pub static_offset: Option<Vec<[f64; 3]>>,
    /// Per-frame offsets `[V]`, added right after `static_offset` as VHAP's FLAME does
    /// (GaussianAvatars' own FLAME accepts but ignores them; VHAP tracks with them).
    pub dynamic_offset: Option<Vec<[f64; 3]>>,
}

impl FlameParams {
    /// The five joint rotations in chain order.
    pub fn poses(&self) -> [[f64; 3]; JOINTS] {
        let e = &self.eyes;
        [self.rotation, self.neck, self.jaw, [e[0], e[1], e[2]], [e[3], e[4], e[5]]]
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct LbsOutput {
    pub vertices: Vec<[f64; 3]>,
    /// Posed joints, world space (translation applied).
    pub joints: [[f64; 3]; JOINTS],
    /// Rest joints `J_regressor · v_shaped`.
    pub rest_joints: [[f64; 3]; JOINTS],
}

type Affine = ([[f64; 3]; 3], [f64; 3]);

fn compose(a: &Affine, b: &Affine) -> Affine {
    let r = std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a.0[i][k] * b.0[k][j]).sum()));
    let t = std::array::from_fn(|i| a.1[i] + (0..3).map(|k| a.0[i][k] * b.1[k]).sum::<f64>());
    (r, t)
}

impl FlameModel {
    /// Posed vertices and joints for `p`; an error message names the offending parameter.
    pub fn lbs(&self, p: &FlameParams) -> Result<LbsOutput, ParamError> {
        let nv = self.vertex_count();
        if p.shape.len() > self.n_shape {
            return Err(ParamError(format!(
                "`shape` has {} coefficients, the model has {}",
                p.shape.len(),
                self.n_shape
            )));
        }
        if p.expr.len() > self.n_expr {
            return Err(ParamError(format!("`expr` has {} coefficients, the model has {}", p.expr.len(), self.n_expr)));
        }
        for (name, off) in [("static_offset", &p.static_offset), ("dynamic_offset", &p.dynamic_offset)] {
            if let Some(o) = off {
                if o.len() != nv {
                    return Err(ParamError(format!(
                        "`{name}` has {} rows, the model has {nv} vertices (expected shape [{nv}, 3])",
                        o.len()
                    )));
                }
            }
        }
        let k = self.n_shape + self.n_expr;
        let mut v_shaped = self.v_template.clone();
        for (v, vs) in v_shaped.iter_mut().enumerate() {
            for (c, x) in vs.iter_mut().enumerate() {
                let dirs = &self.shapedirs[(v * 3 + c) * k..(v * 3 + c + 1) * k];
                *x += p.shape.iter().zip(dirs).map(|(a, b)| a * b).sum::<f64>();
                *x += p.expr.iter().zip(&dirs[self.n_shape..]).map(|(a, b)| a * b).sum::<f64>();
                for off in [&p.static_offset, &p.dynamic_offset].into_iter().flatten() {
                    *x += off[v][c];
                }
            }
        }
        let mut rest = [[0.0; 3]; JOINTS];
        for (j, joint) in rest.iter_mut().enumerate() {
            let row = &self.j_regressor[j * nv..(j + 1) * nv];
            for (w, vs) in row.iter().zip(&v_shaped) {
                for c in 0..3 {
                    joint[c] += w * vs[c];
                }
            }
        }
        let rots = p.poses().map(rodrigues);
        let mut feature = [0.0; POSE_FEATURES];
        for j in 1..JOINTS {
            for r in 0..3 {
                for c in 0..3 {
                    feature[(j - 1) * 9 + r * 3 + c] = rots[j][r][c] - f64::from(u8::from(r == c));
                }
            }
        }
        let mut v_posed: Vec<f64> = v_shaped.iter().flatten().copied().collect();
        for (f, row) in feature.iter().zip(self.posedirs.chunks_exact((nv * 3).max(1))) {
            if *f != 0.0 {
                for (x, d) in v_posed.iter_mut().zip(row) {
                    *x += f * d;
                }
            }
        }
        // Chain: each joint rotates about its rest position relative to its parent.
        let mut world: [Affine; JOINTS] = [([[0.0; 3]; 3], [0.0; 3]); JOINTS];
        for j in 0..JOINTS {
            let local = match PARENTS[j] {
                -1 => (rots[j], rest[j]),
                parent => {
                    let pj = rest[parent as usize];
                    (rots[j], [rest[j][0] - pj[0], rest[j][1] - pj[1], rest[j][2] - pj[2]])
                }
            };
            world[j] = if PARENTS[j] < 0 { local } else { compose(&world[PARENTS[j] as usize], &local) };
        }
        let joints = world.map(|(_, t)| [t[0] + p.translation[0], t[1] + p.translation[1], t[2] + p.translation[2]]);
        // Relative transforms map rest-pose points: x ↦ R (x − J_rest) + t.
        let rel: [Affine; JOINTS] = std::array::from_fn(|j| {
            let (r, t) = world[j];
            let rj: [f64; 3] = std::array::from_fn(|i| (0..3).map(|l| r[i][l] * rest[j][l]).sum());
            (r, [t[0] - rj[0], t[1] - rj[1], t[2] - rj[2]])
        });
        let mut vertices = Vec::with_capacity(nv);
        for v in 0..nv {
            let w = &self.weights[v * JOINTS..(v + 1) * JOINTS];
            let mut m = [[0.0; 3]; 3];
            let mut t = [0.0; 3];
            for (wk, (r, tk)) in w.iter().zip(&rel) {
                for i in 0..3 {
                    for l in 0..3 {
                        m[i][l] += wk * r[i][l];
                    }
                    t[i] += wk * tk[i];
                }
            }
            let x = &v_posed[v * 3..v * 3 + 3];
            vertices
                .push(std::array::from_fn(|i| (0..3).map(|l| m[i][l] * x[l]).sum::<f64>() + t[i] + p.translation[i]));
        }
        Ok(LbsOutput { vertices, joints, rest_joints: rest })
    }
}
