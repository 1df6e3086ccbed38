//! A training session: the dataset's resident data, the model, the pipeline and the step
//! counter, with one host wait per iteration ([`Trainer::step`]).
//!
//! - View order: a seeded SplitMix64 picks a training view uniformly per iteration
//!   ([`draw_view`]); streamed targets are fetched into the submission's slots before it is
//!   recorded ([`crate::model::targets`]).
//! - Per submission (one iteration, or `iterations_per_submit` of them in one command buffer)
//!   the host records, submits, waits once, reads two words — the intersection total (growing
//!   the bins before the next submission if it overflowed) and the count of non-finite
//!   gradient elements over the submission's steps, counted on the GPU — and the loss values
//!   and regularizer partials of the last step ([`StepStats`], returned only when asked).
//! - Timing: host time spent fetching streamed targets, recording and submitting vs waiting on
//!   the fence is accumulated ([`HostTiming`]); GPU time per labelled scope goes to the context's profiler.

use std::time::Instant;

use engine::kernels::loss::{LossValues, LOSS_VALUES};
use engine::kernels::model::regularizer::RegularizerValues;
use engine::kernels::perceptual::weights::VggWeights;
use engine::{Buffer, Context, MemoryKind, SplitMix64};

use super::health::Guard;
use super::pipeline::{LossTarget, Pipeline, StepInputs};
use crate::dataset::Dataset;
use crate::model::config::TrainConfig;
use crate::model::params::ModelParams;
use crate::model::resident::ResidentData;
use crate::model::targets::draw_view;
use crate::model::template::TemplateTables;

/// The loss of one iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Photometric `[loss, l1, ssim, mse]` of the rendered view.
    pub photometric: LossValues<f32>,
    /// The two regularizer terms.
    pub regularizer: RegularizerValues,
    /// The perceptual loss, unweighted, when the iteration had the term.
    pub perceptual: Option<f32>,
    /// Its weight `λ_vgg`.
    pub perceptual_weight: f32,
}

impl StepStats {
    /// Photometric plus regularizers plus `λ_vgg ·` perceptual: the loss the gradient is of.
    pub fn total(&self) -> f64 {
        f64::from(self.photometric.loss)
            + self.regularizer.total()
            + self.perceptual.map_or(0.0, |p| f64::from(self.perceptual_weight) * f64::from(p))
    }

    /// PSNR of the rendered view (images in `[0, 1]`).
    pub fn psnr(&self) -> f64 {
        psnr(f64::from(self.photometric.mse))
    }
}

/// `−10·log10(mse)`.
pub fn psnr(mse: f64) -> f64 {
    -10.0 * mse.max(1e-12).log10()
}

/// Host-side time of the iterations so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HostTiming {
    /// Iterations.
    pub iterations: u64,
    /// Seconds waiting for streamed targets and copying them into their slots (0 resident).
    pub targets_s: f64,
    /// Seconds recording and submitting.
    pub record_s: f64,
    /// Seconds blocked on the fence.
    pub wait_s: f64,
    /// Seconds reading back and growing.
    pub after_s: f64,
}

impl HostTiming {
    /// Wall seconds of the iterations.
    pub fn wall_s(&self) -> f64 {
        self.targets_s + self.record_s + self.wait_s + self.after_s
    }

    /// Wall seconds per iteration.
    pub fn per_iteration_s(&self) -> f64 {
        self.wall_s() / self.iterations.max(1) as f64
    }

    /// Share of the wall time spent waiting on the GPU.
    pub fn wait_share(&self) -> f64 {
        self.wait_s / self.wall_s().max(1e-12)
    }

    /// The time accumulated since `earlier` (a copy of this timing taken before): a window's.
    pub fn since(&self, earlier: &Self) -> Self {
        Self {
            iterations: self.iterations - earlier.iterations,
            targets_s: self.targets_s - earlier.targets_s,
            record_s: self.record_s - earlier.record_s,
            wait_s: self.wait_s - earlier.wait_s,
            after_s: self.after_s - earlier.after_s,
        }
    }
}

/// See the module docs.
#[derive(Debug)]
pub struct Trainer {
    /// The configuration.
    pub cfg: TrainConfig,
    /// The template's texel tables.
    pub tables: TemplateTables,
    /// Resident per-frame data.
    pub data: ResidentData,
    /// Parameters and Adam state.
    pub model: ModelParams,
    /// Kernels and work buffers.
    pub pipeline: Pipeline,
    /// Adam steps taken.
    pub step: u32,
    /// Host timing.
    pub timing: HostTiming,
    /// Times the bins grew.
    pub growths: u32,
    /// The view-picking stream (saved by checkpoints, [`super::snapshot`]).
    pub(super) rng: SplitMix64,
    /// The state before the current submission ([`super::health`]).
    pub(super) guard: Guard,
}

impl Trainer {
    /// Builds everything for `ds` under `cfg` (checked), uploads it and initializes the model.
    pub fn new(ctx: &Context, ds: &Dataset, cfg: &TrainConfig) -> crate::Result<Self> {
        cfg.check()?;
        if let Some(fr) = ds.frames.iter().find(|f| f.vertices.len() != ds.template.positions.len()) {
            return Err(crate::Error::Input(format!(
                "frame {} has {} vertices; the template has {}",
                fr.timestep,
                fr.vertices.len(),
                ds.template.positions.len()
            )));
        }
        if ds.views(&ds.splits.train).is_empty() {
            return Err(crate::Error::input("the train split has no views"));
        }
        let m = &cfg.model;
        let tables = TemplateTables::new(ctx, &ds.template, m.r, cfg.g, cfg.min_coverage)?;
        if tables.gaussians() == 0 {
            return Err(crate::Error::Input(format!(
                "no sample of the {}² grid has coverage ≥ {} in the template's UV layout",
                cfg.g, cfg.min_coverage
            )));
        }
        let data = ResidentData::new(ctx, ds, cfg)?;
        let vgg = match cfg.perceptual_from() {
            Some(_) => Some(perceptual_weights(data.size)?),
            None => None,
        };
        let log_scale = cfg.init.log_scale.unwrap_or_else(|| (0.5 * tables.spacing).min(cfg.reg_scale_threshold).ln());
        let model = ModelParams::new(ctx, cfg, log_scale)?;
        let mut pipeline = Pipeline::new(ctx, cfg, &tables, data.size, vgg.as_ref())?;
        if cfg.antialias.filter3d() {
            pipeline.enable_filter3d(ctx, &data.train_cameras(), cfg.filter3d_scale)?;
        }
        let guard = Guard::new(ctx, &model)?;
        Ok(Self {
            cfg: cfg.clone(),
            tables,
            data,
            model,
            pipeline,
            step: 0,
            timing: HostTiming::default(),
            growths: 0,
            rng: SplitMix64::new(cfg.seed),
            guard,
        })
    }

    /// One iteration on a random training view; returns its loss when `want_stats`.
    pub fn step(&mut self, ctx: &Context, want_stats: bool) -> crate::Result<Option<StepStats>> {
        self.steps(ctx, 1, want_stats)
    }

    /// `k ≥ 1` iterations recorded into one command buffer, submitted with one fence: one host
    /// wait for all of them. Returns the loss of the last one when `want_stats`; a non-finite
    /// loss is an error naming where it appeared ([`Trainer::diagnose`]). The
    /// intersection total read back is the last iteration's, so an overflow in an earlier one
    /// goes unseen (that iteration lacks its farthest intersections, nothing else).
    pub fn steps(&mut self, ctx: &Context, k: u32, want_stats: bool) -> crate::Result<Option<StepStats>> {
        assert!(k >= 1, "at least one iteration per submission");
        if self.data.train_views.is_empty() {
            return Err(crate::Error::input("the trainer's frames were swapped for driving frames (ResidentData::drive_with): it renders, it cannot train"));
        }
        let t0 = Instant::now();
        let before = self.rng.clone();
        let mut views = Vec::with_capacity(k as usize);
        for slot in 0..k as usize {
            let drawn_from = self.rng.clone();
            views.push(draw_view(&mut self.rng, self.data.train_views.len()));
            if let Err(e) = self.data.targets.fetch(slot, &drawn_from) {
                // Nothing ran: leave the stream where it was.
                self.rng = before;
                return Err(crate::Error::Input(format!("iteration {}: {e}", self.step + 1 + slot as u32)));
            }
        }
        let tf = Instant::now();
        let mut rec = ctx.recorder()?;
        self.guard.record_backup(&mut rec, &self.model);
        self.pipeline.record_health_reset(&mut rec);
        let first = self.step + 1;
        for (slot, &view) in views.iter().enumerate() {
            self.step += 1;
            let target = self.data.targets.target_for(view, slot);
            let loss = LossTarget { view, target, perceptual: self.perceptual_at(self.step) };
            self.pipeline.record_step(&mut rec, self.step_inputs(), loss, self.step);
        }
        self.pipeline.record_health_readback(&mut rec);
        let submission = ctx.submit(rec)?;
        let t1 = Instant::now();
        submission.wait()?;
        let t2 = Instant::now();
        if self.pipeline.grow_if_needed(ctx)? {
            self.growths += 1;
        }
        // The loss values are copied back every iteration anyway: checking them costs a read.
        let stats = self.read_stats(self.perceptual_at(self.step));
        if !stats.total().is_finite() || !stats.photometric.l1.is_finite() || self.pipeline.non_finite_gradients() > 0 {
            return Err(crate::Error::NonFinite(self.diagnose(ctx, &views, first)?));
        }
        let stats = want_stats.then_some(stats);
        let t3 = Instant::now();
        self.timing.iterations += u64::from(k);
        self.timing.targets_s += (tf - t0).as_secs_f64();
        self.timing.record_s += (t1 - tf).as_secs_f64();
        self.timing.wait_s += (t2 - t1).as_secs_f64();
        self.timing.after_s += (t3 - t2).as_secs_f64();
        Ok(stats)
    }

    /// What the pipeline's step recordings read of this trainer.
    pub(crate) fn step_inputs(&self) -> StepInputs<'_> {
        StepInputs { cfg: &self.cfg, model: &self.model, tables: &self.tables, data: &self.data }
    }

    /// Whether iteration `step` (1-based) has the perceptual term.
    pub fn perceptual_at(&self, step: u32) -> bool {
        self.cfg.perceptual_from().is_some_and(|from| step >= from)
    }

    /// Loss and gradient on training view `view` at the current parameters, without a step
    /// (the gradient is left in the stack's gradient buffer), with the perceptual term when
    /// `perceptual` (which needs a configuration that has it).
    pub fn loss_and_gradient(&mut self, ctx: &Context, view: usize, perceptual: bool) -> crate::Result<StepStats> {
        if perceptual && !self.pipeline.has_perceptual() {
            return Err(crate::Error::input(
                "the perceptual term was asked of a configuration without it (vgg_weight = 0)",
            ));
        }
        self.data.targets.load(0, view)?;
        for _ in 0..2 {
            let mut rec = ctx.recorder()?;
            let target = self.data.targets.target_for(view, 0);
            self.pipeline.record_loss_and_gradient(
                &mut rec,
                self.step_inputs(),
                LossTarget { view, target, perceptual },
            );
            ctx.submit(rec)?.wait()?;
            if !self.pipeline.grow_if_needed(ctx)? {
                return Ok(self.read_stats(perceptual));
            }
            self.growths += 1;
        }
        Err(crate::Error::input("the tile intersections overflowed twice"))
    }

    fn read_stats(&self, perceptual: bool) -> StepStats {
        let s = self.pipeline.readbacks.stats.read();
        let slot = self.pipeline.perceptual_slot();
        StepStats {
            photometric: LossValues::from_slice(&s[..LOSS_VALUES]),
            regularizer: RegularizerValues::from_partials(&s[LOSS_VALUES..slot]),
            perceptual: perceptual.then(|| s[slot]),
            perceptual_weight: self.cfg.vgg_weight,
        }
    }

    /// Renders frame `f` from camera `c` with the current parameters: planar `[3][H][W]`.
    pub fn render(&mut self, ctx: &Context, f: usize, c: usize) -> crate::Result<Vec<f32>> {
        for _ in 0..2 {
            let mut rec = ctx.recorder()?;
            self.pipeline.record_forward(&mut rec, self.step_inputs(), f, c);
            let image = rec.download(&self.pipeline.frame().outputs.image)?;
            ctx.submit(rec)?.wait()?;
            // An overflowed render lacks its farthest intersections: grow and render again.
            if !self.pipeline.grow_if_needed(ctx)? {
                return Ok(image.read()[..self.pipeline.image_shape().len()].to_vec());
            }
            self.growths += 1;
        }
        Err(crate::Error::input("the tile intersections overflowed twice"))
    }

    /// Photometric loss values of frame `f` from camera `c` against the dataset's image.
    pub fn evaluate_view(&mut self, ctx: &Context, ds: &Dataset, f: usize, c: usize) -> crate::Result<LossValues<f32>> {
        let target = ResidentData::target_image(ds, f, c, self.cfg.downscale)?;
        self.evaluate_against(ctx, f, c, &target)
    }

    /// Photometric loss values of frame `f` from camera `c` against `target` (planar
    /// `[3][H][W]`, that view's ground truth); the render stays in the frame's image.
    pub fn evaluate_against(
        &mut self,
        ctx: &Context,
        f: usize,
        c: usize,
        target: &[f32],
    ) -> crate::Result<LossValues<f32>> {
        let target = Buffer::from_slice(ctx, target, MemoryKind::DeviceLocal, "eval target")?;
        self.render(ctx, f, c)?;
        let mut rec = ctx.recorder()?;
        self.pipeline.record_eval_loss(&mut rec, &self.cfg, &target);
        ctx.submit(rec)?.wait()?;
        Ok(LossValues::from_slice(&self.pipeline.readbacks.stats.read()[..LOSS_VALUES]))
    }
}

/// The VGG16 weights a configuration with the perceptual term needs, for images of `size`.
fn perceptual_weights(size: (u32, u32)) -> crate::Result<VggWeights> {
    if size.0 < 128 || size.1 < 128 {
        return Err(crate::Error::Input(format!(
            "the perceptual term (vgg_weight > 0) needs training images of at least 128×128 (relu5_1 at 1/8 scale); these are {}×{}: set vgg_weight to 0 or lower downscale",
            size.0, size.1
        )));
    }
    let path = VggWeights::default_path();
    VggWeights::load(&path).map_err(|e| {
        crate::Error::from(e)
            .context("the perceptual term (vgg_weight > 0) needs the VGG16 weights: ", "; or set vgg_weight to 0")
    })
}
