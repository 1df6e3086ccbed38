//! FLAME linear blend skinning on the GPU: one identity's rig tables in, one frame's posed
//! vertices out. Two dispatches: `flame_transforms` (one workgroup) turns the packed frame
//! into five joint transforms and the pose features in `scratch`; `flame_skin` (one vertex per
//! invocation) blends them. The float64 CPU reference is `data::flame::FlameModel::lbs`, and
//! `data::flame::FlameRig` bakes these tables from a model file; this crate takes plain floats.
//!
//! - Tables (float32, row-major), `V` vertices, `E` expression components: `base [V,3]`
//!   (template + shape + static offset), `expr_dirs [V,3,E]`, `pose_dirs [36, V·3]` (index
//!   `f·(V·3) + v·3 + c`), `weights [V,5]`, `joint_base [5,3]`, `joint_expr_dirs [5,3,E]`.
//!   On GPUs `expr_dirs` is transposed to `[E, V·3]` on upload so a subgroup's loads coalesce as
//!   `pose_dirs`' do; CPU drivers keep it as given ([`ExprLayout`]; same sums, same bits).
//! - Frame (`E + 18` floats): `[expr E | rotation 3 | neck 3 | jaw 3 | left eye 3 | right eye 3
//!   | translation 3]`, rotations axis-angle in radians.
//! - Output `vertices_out [V·3]`, tight `[V][3]` (the renderer's vertex layout):
//!   `Σ_k w[v,k] (R_k x_v + t_k) + translation`, `x_v = base[v] + expr_dirs[v]·expr +
//!   pose_dirsᵀ[v]·feature`.
//! - Convention (as the CPU LBS): joints global, neck, jaw, left eye, right eye with parents
//!   `[-1, 0, 1, 1, 1]`; rest joints `J = joint_base + joint_expr_dirs·expr`; `R_j =
//!   rodrigues(pose_j)` with no epsilon (a zero rotation is the identity exactly); features
//!   `flatten(R_1..4 − I)` row-major per joint; world transforms along the chain with
//!   joint-relative translations; `(R_k, t_k)` maps rest-pose points, `x ↦ R_world (x − J_k) +
//!   t_world`; the translation is added after the weighted sum.
//! - Scratch (`SCRATCH_LEN` floats, caller-owned): per joint `k`, `R_k` row-major then `t_k`
//!   at `TRANSFORM_FLOATS·k`; the 36 features at `FEATURES_AT`.
//! - `V = 0` records nothing. Every table must fit one binding (`maxStorageBufferRange`):
//!   `pose_dirs` takes 432 bytes a vertex, about 310,000 vertices on lavapipe's 128 MiB.

use crate::buffer::{Buffer, MemoryKind};
use crate::error::Error;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for};
use crate::recorder::{bind, Recorder};
use crate::{Context, DeviceProfile, Result};

/// Joints of FLAME.
pub const JOINTS: usize = 5;
/// Pose-corrective features: `R − I` of the four non-root joints.
pub const POSE_FEATURES: usize = 36;
/// Floats of a packed frame after the expression: five rotations and the translation.
pub const FRAME_POSE_VALUES: usize = 3 * JOINTS + 3;
/// Floats per joint transform in the scratch: `R` row-major, then `t`.
pub const TRANSFORM_FLOATS: usize = 12;
/// Where the pose features start in the scratch.
pub const FEATURES_AT: usize = JOINTS * TRANSFORM_FLOATS;
/// Floats of the scratch `FlameSkin::record` needs.
pub const SCRATCH_LEN: usize = FEATURES_AT + POSE_FEATURES;

/// Workgroup size of `flame_skin.comp`.
const SKIN_WORKGROUP: usize = 64;

pub use crate::kernels::generated::{FlameSkinParams, FlameTransformsParams};

/// How the expression blendshapes sit in device memory (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExprLayout {
    /// `[V, 3, E]` as given: each invocation reads one contiguous row (CPU drivers, which run
    /// loads lane by lane).
    VertexMajor,
    /// `[E, V·3]`, transposed on upload: a subgroup's lanes read neighbouring floats, coalesced
    /// like `pose_dirs` (GPUs).
    ComponentMajor,
}

impl ExprLayout {
    /// The layout for `ctx`'s device (its [`crate::Capabilities::profile`]).
    pub fn for_device(ctx: &Context) -> Self {
        match ctx.caps().profile() {
            DeviceProfile::Cpu => ExprLayout::VertexMajor,
            DeviceProfile::Gpu => ExprLayout::ComponentMajor,
        }
    }
}

pub use crate::kernels::generated::{FLAME_SKIN, FLAME_TRANSFORMS};

/// One identity's rig tables as host slices (layouts in the module docs).
#[derive(Debug, Clone, Copy)]
pub struct FlameTables<'a> {
    /// `[V, 3]`.
    pub base: &'a [f32],
    /// `[V, 3, E]`.
    pub expr_dirs: &'a [f32],
    /// `[36, V·3]`.
    pub pose_dirs: &'a [f32],
    /// `[V, 5]`.
    pub weights: &'a [f32],
    /// `[5, 3]`.
    pub joint_base: &'a [f32],
    /// `[5, 3, E]`.
    pub joint_expr_dirs: &'a [f32],
}

/// The rig tables in device-local buffers.
#[derive(Debug)]
pub struct FlameRigBuffers {
    vertices: usize,
    n_expr: usize,
    layout: ExprLayout,
    base: Buffer<f32>,
    expr_dirs: Buffer<f32>,
    pose_dirs: Buffer<f32>,
    weights: Buffer<f32>,
    joint_base: Buffer<f32>,
    joint_expr_dirs: Buffer<f32>,
}

impl FlameRigBuffers {
    /// Uploads `tables` for `vertices` vertices and `n_expr` expression components (waits for
    /// the upload). A table of the wrong length is an [`Error::Input`] naming it and both
    /// lengths; one past this device's binding limit is an [`Error::Limit`].
    pub fn new(ctx: &Context, vertices: usize, n_expr: usize, tables: FlameTables<'_>) -> Result<Self> {
        Self::with_layout(ctx, vertices, n_expr, tables, ExprLayout::for_device(ctx))
    }

    /// [`FlameRigBuffers::new`] with the expression table in `layout` on any device (the tests
    /// run both on one; the sums run in the same order, so both give the same bits).
    pub fn with_layout(
        ctx: &Context,
        vertices: usize,
        n_expr: usize,
        tables: FlameTables<'_>,
        layout: ExprLayout,
    ) -> Result<Self> {
        let count = |dims: &[usize]| {
            dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).ok_or_else(|| {
                Error::Limit(format!("a FLAME rig of {vertices} vertices and {n_expr} expression components"))
            })
        };
        let named = [
            ("base", tables.base, count(&[vertices, 3])?, "[V, 3]"),
            ("expr_dirs", tables.expr_dirs, count(&[vertices, 3, n_expr])?, "[V, 3, E]"),
            ("pose_dirs", tables.pose_dirs, count(&[POSE_FEATURES, vertices, 3])?, "[36, V·3]"),
            ("weights", tables.weights, count(&[vertices, JOINTS])?, "[V, 5]"),
            ("joint_base", tables.joint_base, 3 * JOINTS, "[5, 3]"),
            ("joint_expr_dirs", tables.joint_expr_dirs, count(&[JOINTS, 3, n_expr])?, "[5, 3, E]"),
        ];
        let max_bytes = ctx.caps().max_storage_buffer_range;
        for (name, data, want, shape) in named {
            if data.len() != want {
                return Err(Error::Input {
                    what: format!("FLAME rig table `{name}`"),
                    problem: format!(
                        "holds {} floats, but V = {vertices} vertices and E = {n_expr} expression components \
                         need {want} ({shape})",
                        data.len()
                    ),
                });
            }
            let bytes = 4 * want as u64;
            if bytes > max_bytes {
                return Err(Error::Limit(format!(
                    "FLAME rig table `{name}` of {vertices} vertices is {bytes} bytes, over this device's \
                     maxStorageBufferRange of {max_bytes} bytes"
                )));
            }
        }
        let transposed: Vec<f32>;
        let expr_dirs = match layout {
            ExprLayout::VertexMajor => tables.expr_dirs,
            ExprLayout::ComponentMajor => {
                let rows = 3 * vertices;
                transposed = (0..n_expr * rows).map(|i| tables.expr_dirs[(i % rows) * n_expr + i / rows]).collect();
                &transposed
            }
        };
        let buffer = |name: &str, data: &[f32]| {
            Buffer::<f32>::new(ctx, data.len(), MemoryKind::DeviceLocal, &format!("FLAME rig {name}"))
        };
        let rig = Self {
            vertices,
            n_expr,
            layout,
            base: buffer("base", tables.base)?,
            expr_dirs: buffer("expr_dirs", tables.expr_dirs)?,
            pose_dirs: buffer("pose_dirs", tables.pose_dirs)?,
            weights: buffer("weights", tables.weights)?,
            joint_base: buffer("joint_base", tables.joint_base)?,
            joint_expr_dirs: buffer("joint_expr_dirs", tables.joint_expr_dirs)?,
        };
        // One submission for all six uploads.
        let mut rec = ctx.recorder()?;
        rec.upload(&rig.base, 0, tables.base)?;
        rec.upload(&rig.expr_dirs, 0, expr_dirs)?;
        rec.upload(&rig.pose_dirs, 0, tables.pose_dirs)?;
        rec.upload(&rig.weights, 0, tables.weights)?;
        rec.upload(&rig.joint_base, 0, tables.joint_base)?;
        rec.upload(&rig.joint_expr_dirs, 0, tables.joint_expr_dirs)?;
        ctx.submit(rec)?.wait()?;
        Ok(rig)
    }

    /// Vertices `V`.
    pub fn vertices(&self) -> usize {
        self.vertices
    }

    /// Expression components `E`.
    pub fn n_expr(&self) -> usize {
        self.n_expr
    }

    /// Where the expression table sits.
    pub fn layout(&self) -> ExprLayout {
        self.layout
    }

    /// Floats of a packed frame, `E + 18`.
    pub fn frame_len(&self) -> usize {
        self.n_expr + FRAME_POSE_VALUES
    }
}

/// The two FLAME skinning pipelines.
#[derive(Debug, Clone)]
pub struct FlameSkin {
    transforms: Kernel<FlameTransformsParams>,
    skin: Kernel<FlameSkinParams>,
}

impl FlameSkin {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { transforms: Kernel::new(ctx, &FLAME_TRANSFORMS)?, skin: Kernel::new(ctx, &FLAME_SKIN)? })
    }

    /// Records the posed vertices of the packed `frame` into `vertices_out` (`[V·3]`), using
    /// `scratch` (at least [`SCRATCH_LEN`] floats) between the two dispatches; the recorder
    /// puts the barrier between them, and before any later reuse of `scratch`.
    pub fn record(
        &self,
        rec: &mut Recorder,
        rig: &FlameRigBuffers,
        frame: &Buffer<f32>,
        scratch: &Buffer<f32>,
        vertices_out: &Buffer<f32>,
    ) {
        let check = |buffer: &Buffer<f32>, need: usize, what: &str| {
            assert!(buffer.len() >= need, "\"{}\" holds {} floats; {what} needs {need}", buffer.name(), buffer.len());
        };
        check(frame, rig.frame_len(), &format!("a frame of {} expression components", rig.n_expr));
        check(scratch, SCRATCH_LEN, "the FLAME scratch");
        check(vertices_out, 3 * rig.vertices, &format!("the output of {} vertices", rig.vertices));
        if rig.vertices == 0 {
            return;
        }
        let n_expr = as_u32(rig.n_expr, "n_expr");
        let binds = [
            bind("Frame", frame),
            bind("JointBase", &rig.joint_base),
            bind("JointExprDirs", &rig.joint_expr_dirs),
            bind("Scratch", scratch),
        ];
        rec.dispatch(&self.transforms, &binds, &FlameTransformsParams { n_expr }, 1);
        let binds = [
            bind("Base", &rig.base),
            bind("ExprDirs", &rig.expr_dirs),
            bind("PoseDirs", &rig.pose_dirs),
            bind("Weights", &rig.weights),
            bind("Frame", frame),
            bind("Scratch", scratch),
            bind("Vertices", vertices_out),
        ];
        let (expr_stride_e, expr_stride_vc) = match rig.layout {
            ExprLayout::VertexMajor => (1, n_expr),
            ExprLayout::ComponentMajor => (3 * as_u32(rig.vertices, "vertices"), 1),
        };
        let params =
            FlameSkinParams { vertices: as_u32(rig.vertices, "vertices"), n_expr, expr_stride_e, expr_stride_vc };
        rec.dispatch(&self.skin, &binds, &params, groups_for(rig.vertices, SKIN_WORKGROUP));
    }
}
