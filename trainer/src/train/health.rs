//! Numerical health: a NaN or infinity stops training with where it first appeared.
//!
//! - Every submission starts by copying the parameters and both Adam moments into a backup
//!   ([`Guard`], three buffer copies on the GPU: 2.1 ms of 340 ms, 0.6 % of the GPU time, small
//!   preset at 40×48 on lavapipe; 3 × the parameter memory).
//! - Every step of a submission counts the non-finite elements of its parameter gradient on
//!   the GPU (`engine::kernels::non_finite`, one read of the gradient, scope `health`), into
//!   one word the host reads back with the intersection total. After every submission the host
//!   checks that word and the loss values and regularizer partials it already reads back (the
//!   last iteration's): no gradient download. Non-finite: [`Trainer::diagnose`] puts the
//!   backup back (the state before the submission), re-runs the submission's first iteration
//!   without the Adam step, downloads every buffer the iteration writes in the order it writes
//!   them ([`Pipeline::stage_buffers`]; a streamed target is still in its slot) and names the first stage and buffer holding a
//!   non-finite value, then the parameter groups (and first layer) whose gradient is
//!   non-finite. Parameters already non-finite before the iteration are reported as such:
//!   the previous update produced them from a finite loss (an overflowing gradient or
//!   moment).
//! - What it does not see: a non-finite loss in an earlier iteration of a multi-iteration
//!   submission whose gradient stays finite (only the last loss is read back; such a loss
//!   shows in the gradient of the same iteration in practice); a fault the re-run does not
//!   reproduce (the rasterizer adjoint's float atomics reorder) is reported as not reproduced.
//!   The dataset loader refuses non-finite meshes, codes, cameras and backgrounds, so a
//!   training input can turn non-finite only through an embedding application's own uploads.
//!
//! [`Pipeline::stage_buffers`]: super::pipeline::Pipeline::stage_buffers

use engine::{Buffer, Context, MemoryKind};

use super::pipeline::LossTarget;
use super::trainer::Trainer;
use crate::model::params::ModelParams;

/// The state before the current submission.
#[derive(Debug)]
pub struct Guard {
    params: Buffer<f32>,
    m: Buffer<f32>,
    v: Buffer<f32>,
}

impl Guard {
    /// Buffers the size of `model`'s parameters.
    pub fn new(ctx: &Context, model: &ModelParams) -> engine::Result<Self> {
        let len = model.stack.params.len();
        let b = |name| Buffer::new(ctx, len, MemoryKind::DeviceLocal, name);
        Ok(Self { params: b("guard params")?, m: b("guard adam m")?, v: b("guard adam v")? })
    }

    /// Records the backup copies.
    pub fn record_backup(&self, rec: &mut engine::Recorder, model: &ModelParams) {
        rec.scope("guard", |rec| {
            rec.copy_buffer(model.stack.params.whole(), self.params.whole());
            rec.copy_buffer(model.m.whole(), self.m.whole());
            rec.copy_buffer(model.v.whole(), self.v.whole());
        });
    }

    fn record_restore(&self, rec: &mut engine::Recorder, model: &ModelParams) {
        rec.copy_buffer(self.params.whole(), model.stack.params.whole());
        rec.copy_buffer(self.m.whole(), model.m.whole());
        rec.copy_buffer(self.v.whole(), model.v.whole());
    }
}

/// The first non-finite element of `v`.
fn first_bad(v: &[f32]) -> Option<(usize, f32)> {
    v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i]))
}

/// The stack groups (and, per group, the first layer) holding a non-finite value of `flat`.
fn bad_groups(model: &ModelParams, flat: &[f32]) -> Vec<String> {
    let spec = model.stack.spec();
    let (offsets, ranges, _) = spec.param_layout();
    let mut out = Vec::new();
    for (g, range) in ranges.iter().enumerate() {
        let Some((i, value)) = first_bad(&flat[range.clone()]) else { continue };
        let at = range.start + i;
        let layer = offsets.iter().rposition(|&o| o <= at).map_or("?", |l| spec.layers[l].name.as_str());
        out.push(format!("{} (first in layer {layer}: {value})", spec.groups[g].name));
    }
    out
}

impl Trainer {
    /// See the module docs: called after a submission whose loss came back non-finite, with
    /// `views` the training views it ran and `first` its first iteration's number. Returns the
    /// message naming the iteration, the stage and the parameter groups; the trainer is left
    /// at the state before the submission.
    pub fn diagnose(&mut self, ctx: &Context, views: &[usize], first: u32) -> crate::Result<String> {
        let last = first + views.len() as u32 - 1;
        let head = if views.len() == 1 {
            format!("iteration {first}")
        } else {
            format!("iterations {first}..={last} (one submission)")
        };
        let mut rec = ctx.recorder()?;
        self.guard.record_restore(&mut rec, &self.model);
        ctx.submit(rec)?.wait()?;
        self.step = first - 1;
        let params = ctx.download(&self.model.stack.params)?;
        let before = bad_groups(&self.model, &params);
        if !before.is_empty() {
            return Ok(format!("{head}: non-finite loss or gradient; the parameters entering iteration {first} are already non-finite in group {}: the update of iteration {} (or whatever wrote them) made them so from a finite loss", before.join(", "), first - 1).replace("the update of iteration 0 (or whatever wrote them)", "initialization or the checkpoint restored"));
        }
        let (f, c) = self.data.train_views[views[0]];
        let mut rec = ctx.recorder()?;
        let perceptual = self.perceptual_at(first);
        // Slot 0 still holds the first iteration's target: nothing wrote the slots since.
        let target = self.data.targets.target_for(views[0], 0);
        let loss = LossTarget { view: views[0], target, perceptual };
        self.pipeline.record_loss_and_gradient(&mut rec, self.step_inputs(), loss);
        ctx.submit(rec)?.wait()?;
        let mut stage = None;
        for (name, buffer, len) in self.pipeline.stage_buffers(&self.model) {
            if let Some((i, value)) = first_bad(&ctx.download(buffer)?[..len]) {
                stage = Some(format!("stage {name} (buffer \"{}\", element {i}: {value})", buffer.name()));
                break;
            }
        }
        let grads = bad_groups(&self.model, &ctx.download(self.model.stack.grads())?);
        let view = format!("frame {f}, camera {c}");
        Ok(match (stage, grads.is_empty()) {
            (Some(s), _) => format!(
                "{head}: non-finite loss or gradient; re-running iteration {first} ({view}) from the state before it, the first non-finite value is in {s}; gradient non-finite in parameter group {}",
                if grads.is_empty() { "none".to_string() } else { grads.join(", ") }
            ),
            (None, false) => format!("{head}: non-finite loss or gradient; re-running iteration {first} ({view}): every stage finite, gradient non-finite in parameter group {}", grads.join(", ")),
            (None, true) if views.len() > 1 => format!("{head}: non-finite loss or gradient; iteration {first} ({view}) re-runs finite: the fault is in a later iteration of the submission (train with iterations_per_submit = 1 to locate it)"),
            (None, true) => format!("{head}: non-finite loss or gradient; the re-run of iteration {first} ({view}) from the same state is finite (not reproduced: the rasterizer adjoint's float atomics reorder sums)"),
        })
    }
}
