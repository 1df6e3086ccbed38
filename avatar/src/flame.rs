//! Driving an avatar by FLAME parameters: expression transfer that keeps the avatar's shape.
//!
//! A [`FlameDrive`] joins three things: an [`Avatar`] whose file carries its subject's FLAME
//! identity (`flame.shape`, `flame.static_offset`: the avatar was trained on FLAME fits), a
//! FLAME model file the user supplies (licence-gated, never shipped; `docs/flame.md`) with the
//! avatar's topology, and the engine's GPU skinning kernel (`engine::kernels::flame`). The
//! identity is baked into the model's tables once, in float64 ([`data::flame::FlameRig`]), so
//! a frame is only a [`FlameFrame`] — expression, the five joint rotations (global, neck, jaw,
//! eyes) and the translation — taken from any driver: its head shape never reaches the mesh.
//!
//! The model's vertex order may differ from the template's by the renumbering a dataset's OBJ
//! reader applies (vertices by first use in the faces): the tables are then permuted into the
//! template's order once, so posed meshes always come out in the avatar's order.
//!
//! [`crate::Renderer::record_driven`] skins on the GPU inside the frame's own recording (no
//! mesh crosses the bus); [`FlameDrive::skin`] returns one posed mesh to the host.

use data::flame::{pack_frame, FlameFile, FlameFrame, FlameIdentity, ParamError};
use engine::kernels::flame::{FlameRigBuffers, FlameSkin, FlameTables, SCRATCH_LEN};
use engine::{Buffer, Context, MemoryKind, Recorder};

use crate::error::{AvatarError, Result};
use crate::template::Template;
use crate::Avatar;

/// The most floats a packed frame may have (FLAME's expression count plus 18, with room).
pub const MAX_FLAME_FRAME: usize = 1024;

fn input(e: ParamError) -> AvatarError {
    AvatarError::Input(format!("FLAME parameters: {e}"))
}

/// The model vertex behind each template vertex: the identity when the faces agree, else the
/// numbering by first use in the faces that a dataset's OBJ reader gives (a template read from
/// FLAME-ordered OBJs is FLAME renumbered so); `None` for another topology.
fn template_order(model_faces: &[[u32; 3]], template_faces: &[[u32; 3]], vertices: usize) -> Option<Vec<usize>> {
    if model_faces == template_faces {
        return Some((0..vertices).collect());
    }
    if model_faces.len() != template_faces.len() {
        return None;
    }
    let mut renumbered = vec![u32::MAX; vertices];
    let mut order = Vec::with_capacity(vertices);
    for &v in model_faces.iter().flatten() {
        let slot = renumbered.get_mut(v as usize)?;
        if *slot == u32::MAX {
            *slot = order.len() as u32;
            order.push(v as usize);
        }
    }
    let same = model_faces.iter().map(|f| f.map(|v| renumbered[v as usize])).eq(template_faces.iter().copied());
    (order.len() == vertices && same).then_some(order)
}

/// An avatar's identity baked into a FLAME model on the GPU (module docs).
#[derive(Debug)]
pub struct FlameDrive {
    rig: FlameRigBuffers,
    skin: FlameSkin,
}

impl FlameDrive {
    /// Checks that `flame` fits `avatar` (vertex count, faces) and that the avatar carries a
    /// FLAME identity, bakes it and uploads the tables.
    pub fn new(ctx: &Context, avatar: &Avatar, flame: &FlameFile) -> Result<Self> {
        let id = avatar.file().flame.as_ref().ok_or_else(|| {
            AvatarError::Input(
                "this avatar has no FLAME identity (its dataset had no `flame` block): drive it by tracked meshes"
                    .into(),
            )
        })?;
        Self::for_template(ctx, &avatar.file().template, id, flame)
    }

    /// [`FlameDrive::new`] for a template and identity held elsewhere (e.g. a trainer's dataset).
    pub fn for_template(ctx: &Context, t: &Template, id: &FlameIdentity, flame: &FlameFile) -> Result<Self> {
        let model = flame.path.display();
        if flame.model.vertex_count() != t.positions.len() {
            return Err(AvatarError::Input(format!(
                "the FLAME model {model} has {} vertices; the avatar's template has {}",
                flame.model.vertex_count(),
                t.positions.len()
            )));
        }
        let order = template_order(&flame.topology.faces, &t.faces, t.positions.len()).ok_or_else(|| {
            AvatarError::Input(format!(
                "the FLAME model {model} has other faces than the avatar's template ({} vs {}): another topology",
                flame.topology.faces.len(),
                t.faces.len()
            ))
        })?;
        let tables =
            flame.model.rig(id).map_err(|e| AvatarError::Input(format!("the avatar's FLAME identity: {e}")))?;
        let tables = if order.iter().enumerate().all(|(j, &v)| j == v) { tables } else { tables.reordered(&order) };
        if tables.frame_len() > MAX_FLAME_FRAME {
            return Err(AvatarError::Input(format!(
                "the FLAME model {model} has {} expression components; at most {} are taken",
                tables.n_expr,
                MAX_FLAME_FRAME - data::flame::FRAME_POSE_VALUES
            )));
        }
        let rig = FlameRigBuffers::new(
            ctx,
            tables.vertices,
            tables.n_expr,
            FlameTables {
                base: &tables.base,
                expr_dirs: &tables.expr_dirs,
                pose_dirs: &tables.pose_dirs,
                weights: &tables.weights,
                joint_base: &tables.joint_base,
                joint_expr_dirs: &tables.joint_expr_dirs,
            },
        )?;
        // The host tables are dropped here: the GPU copy is all a frame needs.
        Ok(Self { rig, skin: FlameSkin::new(ctx)? })
    }

    /// Vertices of the posed mesh.
    pub fn vertices(&self) -> usize {
        self.rig.vertices()
    }

    /// Expression components of the model.
    pub fn expression_components(&self) -> usize {
        self.rig.n_expr()
    }

    /// The packed frame the kernel takes; refuses too many coefficients or non-finite values.
    pub fn pack(&self, frame: &FlameFrame) -> Result<Vec<f32>> {
        pack_frame(self.rig.n_expr(), frame).map_err(input)
    }

    /// Records the skinning of the packed frame in `frame` into `vertices` (`[V·3]`), using
    /// `scratch` ([`FlameDrive::SCRATCH`] floats).
    pub fn record(&self, rec: &mut Recorder, frame: &Buffer<f32>, scratch: &Buffer<f32>, vertices: &Buffer<f32>) {
        self.skin.record(rec, &self.rig, frame, scratch, vertices);
    }

    /// Floats of scratch [`FlameDrive::record`] takes.
    pub const SCRATCH: usize = SCRATCH_LEN;

    /// Skins one frame on the GPU in its own submission and returns the mesh `[V]`.
    pub fn skin(&self, ctx: &Context, frame: &FlameFrame) -> Result<Vec<[f32; 3]>> {
        Ok(self.skin_all(ctx, std::slice::from_ref(frame))?.remove(0))
    }

    /// Skins every frame in one submission (one scratch, the recorder orders its reuse) and
    /// returns the meshes `[V]` in order. Every frame is checked before anything is recorded.
    pub fn skin_all(&self, ctx: &Context, frames: &[FlameFrame]) -> Result<Vec<Vec<[f32; 3]>>> {
        let packed = frames.iter().map(|f| self.pack(f)).collect::<Result<Vec<_>>>()?;
        self.skin_packed(ctx, &packed)
    }

    /// [`FlameDrive::skin_all`] of frames already packed by [`FlameDrive::pack`].
    pub fn skin_packed(&self, ctx: &Context, packed: &[Vec<f32>]) -> Result<Vec<Vec<[f32; 3]>>> {
        let floats = 3 * self.vertices();
        let scratch = Buffer::new(ctx, SCRATCH_LEN, MemoryKind::DeviceLocal, "FLAME scratch")?;
        let mut rec = ctx.recorder()?;
        let mut keep = Vec::with_capacity(packed.len());
        let mut readbacks = Vec::with_capacity(packed.len());
        for p in packed {
            let frame = Buffer::from_slice(ctx, p, MemoryKind::DeviceLocal, "FLAME frame")?;
            let out = Buffer::new(ctx, floats.max(1), MemoryKind::DeviceLocal, "FLAME vertices")?;
            self.record(&mut rec, &frame, &scratch, &out);
            readbacks.push(rec.download(&out)?);
            keep.push((frame, out));
        }
        ctx.submit(rec)?.wait()?;
        Ok(readbacks.iter().map(|r| r.read()[..floats].chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()).collect())
    }
}
