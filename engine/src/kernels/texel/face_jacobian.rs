//! Face frames `J_f = [v1 − v0, v2 − v0, n/√max(‖n‖, 1e-20)]` (columns), `n = (v1 − v0) ×
//! (v2 − v0)`, from deformed vertices `[V][3]` and faces `[F][3]` (u32), written row-major
//! `[F][3][3]`. Zero-area faces give a finite frame with a zero third column.

use crate::buffer::Buffer;
use crate::kernel::{Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{include_spirv, push_constants, Context, Result};

push_constants! {
    /// Push constants of `face_jacobian.comp`.
    pub struct FaceJacobianParams { pub faces: u32, pub vertices: u32 }
}

/// The kernel.
pub static FACE_JACOBIAN: KernelDecl = KernelDecl {
    name: "face_jacobian",
    spirv: include_spirv!("face_jacobian"),
    bindings: &[
        BindingDecl { name: "Vertices", access: Access::Read },
        BindingDecl { name: "Faces", access: Access::Read },
        BindingDecl { name: "Jacobians", access: Access::Write },
    ],
};

/// CPU reference (float64): row-major `[F][9]`.
pub fn face_jacobians_cpu(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 9]> {
    faces
        .iter()
        .map(|f| {
            let v = |k: usize| vertices[f[k] as usize];
            let (v0, v1, v2) = (v(0), v(1), v(2));
            let e1 = [v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]];
            let e2 = [v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]];
            let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
            let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let root = norm.max(1e-20).sqrt();
            let mut j = [0.0; 9];
            for r in 0..3 {
                j[3 * r] = e1[r];
                j[3 * r + 1] = e2[r];
                j[3 * r + 2] = n[r] / root;
            }
            j
        })
        .collect()
}

/// The face-Jacobian kernel.
#[derive(Debug, Clone)]
pub struct FaceJacobians {
    kernel: Kernel<FaceJacobianParams>,
}

impl FaceJacobians {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &FACE_JACOBIAN)? })
    }

    /// Records the frames of all `faces.len() / 3` faces into `jacobians` (`[F][9]`).
    pub fn record(&self, rec: &mut Recorder, vertices: &Buffer<f32>, faces: &Buffer<u32>, jacobians: &Buffer<f32>) {
        assert!(vertices.len() % 3 == 0 && faces.len() % 3 == 0, "vertices and faces are triples");
        let face_count = faces.len() / 3;
        assert!(
            jacobians.len() >= 9 * face_count,
            "\"{}\" holds {} floats; {face_count} faces need {}",
            jacobians.name(),
            jacobians.len(),
            9 * face_count
        );
        if face_count == 0 {
            return;
        }
        let params =
            FaceJacobianParams { faces: as_u32(face_count, "faces"), vertices: as_u32(vertices.len() / 3, "vertices") };
        let binds = [bind("Vertices", vertices), bind("Faces", faces), bind("Jacobians", jacobians)];
        rec.dispatch(&self.kernel, &binds, &params, groups_for(face_count, ELEMENTWISE_WORKGROUP as usize));
    }
}
