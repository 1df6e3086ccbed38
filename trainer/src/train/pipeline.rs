//! The kernels and work buffers of one iteration, allocated once per run ([`Pipeline::new`]),
//! and the recording of the forward render ([`Pipeline::record_forward`]), of loss and
//! gradient ([`Pipeline::record_loss_and_gradient`]) and of the whole training step
//! ([`Pipeline::record_step`], the same plus Adam) into a caller's recorder:
//!
//! 1. inputs: copy frame `f`'s code into the stack's `code` tensor and camera `c`'s Plücker map
//!    into `view`;
//! 2. `decoders`: Exp2Code, `D_g`, `D_a` (→ `geometry [11][R²]`, `appearance [3][R²]`);
//! 3. `texel`: face Jacobians and texel frames of frame `f`'s mesh, lift of geometry channels
//!    0..10 into payload channels 0..9, copies of the RGB and opacity-logit maps into payload
//!    channels 9..13 (payload `[13][R²]`: Σ 6, μ 3, rgb 3, opacity logit 1);
//! 4. `sample`: grid sample of the payload at the kept points (`samples [13][N]`), then the
//!    splatting inputs (means, colours, sigmoid opacities; covariances in place);
//! 5. `splat.*`: project, bin (depth sort + tile sort), rasterize over the background;
//! 6. `loss`: unpack the view's RGB8 target (the buffer the caller passes: resident or a
//!    streamed slot, `model::targets`), photometric loss and its gradient to the image (overwritten), `[loss, l1, ssim,
//!    mse]` on the GPU; then, on iterations from the configuration's kick-in
//!    ([`TrainConfig::perceptual_from`]), `loss.perceptual`: the VGG16 pyramid perceptual loss
//!    of the render against the target, its gradient times `vgg_weight` added into the same
//!    image gradient (its value, unweighted, to the stats readback);
//! 7. `backward.*`: splatting adjoint (d_alpha = 0), splatting-input adjoint, grid-sample
//!    adjoint to the payload, lift adjoint to geometry channels 0..10, copies back to geometry
//!    channel 10 and `d_appearance`, regularizers (value partials + gradient added), decoder
//!    adjoint (with `sampling = "local_uv"`, as its forward swaps lift and sample: the lift
//!    adjoint per sample into `d_local_samples [14][N]`, then the grid-sample adjoint to the local
//!    payload's gradient `[14][R²]`, copied to geometry and appearance);
//! 8. `adam`: one step over the three groups.
//!
//! Nothing is allocated while recording; the host reads back only the loss values,
//! regularizer partials and intersection total, copied into persistent host-visible buffers.

use avatar::forward::{device, Forward, ForwardSpec, LOCAL_PAYLOAD_CHANNELS, LOCAL_PAYLOAD_RGB};
use engine::kernels::fill::Fill;
use engine::kernels::loss::photometric::{GradOutput, LossImages, PhotometricLoss};
use engine::kernels::loss::{ImageShape, LOSS_VALUES};
use engine::kernels::model::gaussians::GaussianInputs;
use engine::kernels::model::regularizer::Regularizer;
use engine::kernels::model::rgb8::UnpackRgb8;
use engine::kernels::model::{GEOMETRY_CHANNELS, GEOMETRY_OPACITY, PAYLOAD_CHANNELS, PAYLOAD_OPACITY, PAYLOAD_RGB};
use engine::kernels::nn::layer::at;
use engine::kernels::non_finite::NonFinite;
use engine::kernels::optim::adam::{Adam, AdamBuffers, AdamConfig};
use engine::kernels::perceptual::pyramid::{PerceptualLoss, PerceptualScratch};
use engine::kernels::perceptual::weights::VggWeights;
use engine::kernels::perceptual::{ImageGrad, ImagePair, LossOut};
use engine::kernels::splat::filter3d::FilterGaussians;
use engine::kernels::splat::rasterize::RasterUpstream;
use engine::kernels::splat::render::{SplatFrame, SplatGrads};
use engine::kernels::splat::ProjectCamera;
use engine::kernels::texel::grid_sample::{GridSampleInverse, SampleInputs};
use engine::kernels::texel::lift::LiftInputs;
use engine::{Buffer, Context, MemoryKind, Recorder};

use crate::model::config::{TrainConfig, CODE_LEN};
use crate::model::params::ModelParams;
use crate::model::resident::ResidentData;
use crate::model::template::TemplateTables;

/// Every pipeline an iteration uses besides the forward pass's.
#[derive(Debug)]
struct Kernels {
    loss: PhotometricLoss,
    regularizer: Regularizer,
    unpack: UnpackRgb8,
    adam: Adam,
    fill: Fill,
    non_finite: NonFinite,
}

/// The perceptual term's kernels, scratch and value (only when the configuration has it).
#[derive(Debug)]
struct Perceptual {
    loss: PerceptualLoss,
    scratch: PerceptualScratch,
    value: Buffer<f32>,
}

/// Host-visible copies the host reads after a wait.
#[derive(Debug)]
pub struct Readbacks {
    /// `[loss, l1, ssim, mse]`, the regularizer partials `[2][groups]`, then the perceptual
    /// loss (unweighted; written by iterations that have the term).
    pub stats: Buffer<f32>,
    /// `[intersection total of the last render, non-finite gradient elements of the
    /// submission]` ([`Pipeline::record_health_reset`]).
    pub words: Buffer<u32>,
}

/// What a training step reads besides the pipeline's own buffers: the run's configuration,
/// parameters, template tables and resident dataset, which the trainer owns and lends
/// together to every step it records.
#[derive(Debug, Clone, Copy)]
pub struct StepInputs<'a> {
    /// The run's configuration (loss weights, perceptual term).
    pub cfg: &'a TrainConfig,
    /// The decoders and their Adam state.
    pub model: &'a ModelParams,
    /// The template's tables.
    pub tables: &'a TemplateTables,
    /// The dataset's frames and cameras on the GPU.
    pub data: &'a ResidentData,
}

/// What one iteration's loss is taken against: the training view it renders, that view's packed
/// target (what [`crate::model::targets::Targets::target_for`] gives for it) and whether the
/// perceptual term is on ([`crate::train::Trainer::perceptual_at`] for a training step).
#[derive(Debug, Clone, Copy)]
pub struct LossTarget<'a> {
    /// Index into the dataset's training views.
    pub view: usize,
    /// Its packed target image.
    pub target: &'a Buffer<u32>,
    /// With the perceptual term.
    pub perceptual: bool,
}

/// [`Readbacks::words`] slot of the non-finite gradient count.
const NON_FINITE_SLOT: usize = 1;

/// See the module docs.
#[derive(Debug)]
pub struct Pipeline {
    k: Kernels,
    /// Steps 3–5: texel, sample, splat (the runtime renderer's forward pass too).
    fwd: Forward,
    /// Which (sample, corner) pairs read each payload texel: the sample grid is fixed, so the
    /// grid-sample adjoint's inverse map is built once, here.
    sample_inverse: GridSampleInverse,
    /// `[13][R²]`, or the local payload's `[14][R²]` with `sampling = "local_uv"`.
    d_payload: Buffer<f32>,
    d_samples: Buffer<f32>,
    /// `sampling = "local_uv"` only (one float otherwise): `[14][N]`.
    d_local_samples: Buffer<f32>,
    d_means: Buffer<f32>,
    d_colors: Buffer<f32>,
    d_opacities: Buffer<f32>,
    /// `antialias = "mip"` only: the gradients of the 3D filter's outputs, `[6][N]` and `[N]`.
    d_filtered: Option<(Buffer<f32>, Buffer<f32>)>,
    d_points: Buffer<f32>,
    target: Buffer<f32>,
    d_image: Buffer<f32>,
    d_alpha: Buffer<f32>,
    loss_scratch: Buffer<f32>,
    loss_values: Buffer<f32>,
    reg_partials: Buffer<f32>,
    perceptual: Option<Perceptual>,
    /// The non-finite gradient count, counted on the GPU, copied to [`Readbacks::words`].
    health: Buffer<u32>,
    /// See [`Readbacks`].
    pub readbacks: Readbacks,
    image: ImageShape,
}

impl Pipeline {
    /// Creates every pipeline and work buffer for `tables` and images of `size`; `vgg` (the
    /// weights, when the configuration has the perceptual term) adds its kernels and scratch.
    pub fn new(
        ctx: &Context,
        cfg: &TrainConfig,
        tables: &TemplateTables,
        size: (u32, u32),
        vgg: Option<&VggWeights>,
    ) -> engine::Result<Self> {
        let variant = cfg.forward_config().variant();
        let spec = ForwardSpec { size, intersections_per_gaussian: cfg.intersections_per_gaussian, variant };
        let fwd = Forward::new(ctx, tables, spec)?;
        let k = Kernels {
            loss: PhotometricLoss::new(ctx)?,
            regularizer: Regularizer::new(ctx)?,
            unpack: UnpackRgb8::new(ctx)?,
            adam: Adam::new(ctx, AdamConfig::default())?,
            fill: Fill::new(ctx)?,
            non_finite: NonFinite::new(ctx)?,
        };
        let (n, g) = (tables.texels(), tables.gaussians());
        let payload_channels = if fwd.samples_locally() { LOCAL_PAYLOAD_CHANNELS } else { PAYLOAD_CHANNELS };
        let image = ImageShape::rgb(size.1 as usize, size.0 as usize);
        let pixels = image.height * image.width;
        let d_alpha = device(ctx, pixels, "d_alpha (zero)")?;
        // Nothing writes it: the loss does not depend on alpha.
        ctx.upload(&d_alpha, 0, &vec![0.0; d_alpha.len()])?;
        let stats_len = LOSS_VALUES + Regularizer::partials_len(n) + 1;
        let sample_inverse =
            GridSampleInverse::new(ctx, &fwd.k.sample, tables.raster.resolution, tables.raster.resolution, g)?;
        let mut rec = ctx.recorder()?;
        fwd.k.sample.record_inverse(&mut rec, &tables.points, &sample_inverse);
        ctx.submit(rec)?.wait()?;
        let perceptual = match vgg {
            Some(weights) => {
                let loss = PerceptualLoss::new(ctx, weights)?;
                let scratch = loss.scratch(ctx, image.height, image.width, true)?;
                Some(Perceptual { loss, scratch, value: device(ctx, 1, "perceptual value")? })
            }
            None => None,
        };
        Ok(Self {
            sample_inverse,
            d_payload: device(ctx, payload_channels * n, "d_payload")?,
            d_samples: device(ctx, PAYLOAD_CHANNELS * g, "d_samples")?,
            d_local_samples: device(
                ctx,
                if fwd.samples_locally() { LOCAL_PAYLOAD_CHANNELS * g } else { 1 },
                "d_local_samples",
            )?,
            d_means: device(ctx, 3 * g, "d_means")?,
            d_colors: device(ctx, 3 * g, "d_colors")?,
            d_opacities: device(ctx, g, "d_opacities")?,
            d_filtered: None,
            d_points: device(ctx, 2 * g, "d_points")?,
            target: device(ctx, image.len(), "target")?,
            d_image: device(ctx, image.len(), "d_image")?,
            d_alpha,
            loss_scratch: device(ctx, k.loss.scratch_requirements(image), "loss scratch")?,
            loss_values: device(ctx, LOSS_VALUES, "loss values")?,
            reg_partials: device(ctx, Regularizer::partials_len(n), "regularizer partials")?,
            perceptual,
            health: Buffer::new(ctx, 1, MemoryKind::DeviceLocal, "non-finite gradient count")?,
            readbacks: Readbacks {
                stats: Buffer::new(ctx, stats_len, MemoryKind::Readback, "stats readback")?,
                words: Buffer::new(ctx, 2, MemoryKind::Readback, "intersections and health readback")?,
            },
            k,
            fwd,
            image,
        })
    }

    /// Adds the 3D smoothing filter (`antialias = "mip"`) over the training cameras `cameras`
    /// (training resolution), forward and adjoint.
    pub fn enable_filter3d(&mut self, ctx: &Context, cameras: &[ProjectCamera], scale: f32) -> engine::Result<()> {
        self.fwd.enable_filter3d(ctx, cameras, scale)?;
        let g = self.fwd.n_gaussians;
        self.d_filtered =
            Some((device(ctx, 6 * g, "d_filtered covariances")?, device(ctx, g, "d_filtered opacities")?));
        Ok(())
    }

    /// The image shape.
    pub fn image_shape(&self) -> ImageShape {
        self.image
    }

    /// Texels `R²`.
    pub fn n_texels(&self) -> usize {
        self.fwd.n_texels
    }

    /// Kept Gaussians `N`.
    pub fn n_gaussians(&self) -> usize {
        self.fwd.n_gaussians
    }

    /// The render's buffers (grown between iterations on intersection overflow).
    pub fn frame(&self) -> &SplatFrame {
        &self.fwd.b.frame
    }

    /// Records steps 1–5 for frame `f` seen by camera `c`: the rendered image lands in
    /// `self.frame().outputs.image`.
    pub fn record_forward(&self, rec: &mut Recorder, inputs: StepInputs<'_>, f: usize, c: usize) {
        self.record_gaussians(rec, inputs, f, c);
        let data = inputs.data;
        self.fwd.record_splat(rec, &data.background, &data.cameras[c]);
        rec.copy_buffer(self.frame().bins.intersections.range(0, 1), self.readbacks.words.range(0, 1));
    }

    /// Records steps 1–4 for frame `f` (camera `c` only feeds the appearance decoder's view
    /// input): the kept Gaussians land in [`Self::gaussian_buffers`]; nothing is rendered.
    pub fn record_gaussians(&self, rec: &mut Recorder, inputs: StepInputs<'_>, f: usize, c: usize) {
        let StepInputs { model, tables, data, .. } = inputs;
        let stack = &model.stack;
        rec.scope("inputs", |rec| {
            // Without the emotion code the stack's code is the `[ψ, θ]` prefix of the frame's.
            let code = stack.tensor("code");
            rec.copy_buffer(data.codes.range(f * CODE_LEN, code.len()), code.whole());
            rec.copy_buffer(data.plucker[c].whole(), stack.tensor("view").whole());
        });
        rec.scope("decoders", |rec| stack.record_forward(rec));
        self.fwd.record_gaussians(rec, stack, tables, &data.vertices[f]);
    }

    /// The splatting inputs [`Self::record_gaussians`] writes: means `[3][N]`, samples
    /// `[13][N]` (covariances `(xx, xy, xz, yy, yz, zz)` in its first 6 channels), colours
    /// `[3][N]`, sigmoid opacities `[N]`.
    pub fn gaussian_buffers(&self) -> [&Buffer<f32>; 4] {
        let b = &self.fwd.b;
        [&b.means, &b.samples, &b.colors, &b.opacities]
    }

    /// Every buffer one iteration writes, in the order it writes them, as `(stage, buffer,
    /// elements written)`: where [`super::health`] looks for the first non-finite value.
    pub fn stage_buffers<'a>(&'a self, model: &'a ModelParams) -> Vec<(&'static str, &'a Buffer<f32>, usize)> {
        let (n, g, stack) = (self.n_texels(), self.n_gaussians(), &model.stack);
        let (faces, b) = (self.fwd.b.jacobians.len(), &self.fwd.b);
        let local = self.fwd.samples_locally();
        let mut stages = vec![
            ("decoders", stack.tensor("geometry"), stack.tensor("geometry").len()),
            ("decoders", stack.tensor("appearance"), stack.tensor("appearance").len()),
            ("texel", &b.jacobians, faces),
        ];
        if local {
            stages.extend([
                ("texel", &b.sample_frames, 12 * g),
                ("texel", &b.local_payload, LOCAL_PAYLOAD_CHANNELS * n),
                ("sample", &b.local_samples, LOCAL_PAYLOAD_CHANNELS * g),
            ]);
        } else {
            stages.extend([("texel", &b.frames, 12 * n), ("texel", &b.payload, PAYLOAD_CHANNELS * n)]);
        }
        stages.extend([
            ("sample", &b.samples, PAYLOAD_CHANNELS * g),
            ("sample", &b.means, 3 * g),
            ("sample", &b.colors, 3 * g),
            ("sample", &b.opacities, g),
            ("splat", &b.frame.outputs.image, self.image.len()),
            ("loss", &self.loss_values, LOSS_VALUES),
        ]);
        if let Some(p) = &self.perceptual {
            stages.push(("loss.perceptual", &p.value, 1));
        }
        stages.extend([
            ("loss", &self.d_image, self.image.len()),
            ("backward.splat", &self.d_means, 3 * g),
            ("backward.splat", &self.d_colors, 3 * g),
            ("backward.splat", &self.d_opacities, g),
            ("backward.sample", &self.d_samples, PAYLOAD_CHANNELS * g),
        ]);
        if local {
            stages.push(("backward.sample", &self.d_local_samples, LOCAL_PAYLOAD_CHANNELS * g));
        }
        stages.extend([
            ("backward.sample", &self.d_payload, if local { LOCAL_PAYLOAD_CHANNELS } else { PAYLOAD_CHANNELS } * n),
            ("backward.texel", stack.tensor_grad("geometry"), stack.tensor_grad("geometry").len()),
            ("backward.texel", stack.tensor_grad("appearance"), 3 * n),
            ("backward.texel", &self.reg_partials, self.reg_partials.len()),
        ]);
        stages
    }

    /// The gradient of the whole loss to the rendered image, `[3][H][W]`, as the last
    /// loss-and-gradient recording left it (photometric, plus the perceptual term when it was on).
    pub fn image_gradient(&self) -> &Buffer<f32> {
        &self.d_image
    }

    /// Whether the perceptual term's kernels were created (the configuration has it).
    pub fn has_perceptual(&self) -> bool {
        self.perceptual.is_some()
    }

    /// The stats-readback index of the perceptual value.
    pub fn perceptual_slot(&self) -> usize {
        LOSS_VALUES + self.reg_partials.len()
    }

    /// The tile-intersection capacity of the bins.
    pub fn bin_capacity(&self) -> usize {
        self.frame().bins.capacity()
    }

    /// Replaces the bins with ones of exactly `capacity` intersections (a resumed run restores
    /// the capacity the checkpointed one had grown to, so both overflow, or not, alike).
    pub fn set_bin_capacity(&mut self, ctx: &Context, capacity: usize) -> crate::Result<()> {
        if capacity == self.bin_capacity() {
            return Ok(());
        }
        let limit = self.fwd.k.splatter.binning.max_capacity();
        if capacity == 0 || capacity > limit {
            return Err(crate::Error::Input(format!("bin capacity {capacity} is outside 1..={limit} on this device")));
        }
        Ok(self.fwd.b.frame.set_capacity(ctx, &self.fwd.k.splatter, capacity)?)
    }

    /// Records one whole training step (module docs, steps 1–8) against `loss`, with Adam step
    /// `step` (≥ 1).
    pub fn record_step(&self, rec: &mut Recorder, inputs: StepInputs<'_>, loss: LossTarget<'_>, step: u32) {
        let model = inputs.model;
        self.record_loss_and_gradient(rec, inputs, loss);
        rec.scope("health", |rec| {
            self.k.non_finite.record(rec, at(model.stack.grads(), 0), model.len(), &self.health, 0)
        });
        rec.scope("adam", |rec| {
            let stack = &model.stack;
            let state = AdamBuffers { params: &stack.params, grads: stack.grads(), m: &model.m, v: &model.v };
            self.k.adam.record_step(rec, &state, &model.groups, step);
        });
    }

    /// Records steps 1–7 against `loss` (its view, packed target and perceptual term): the loss
    /// values (photometric, regularizer partials and perceptual, copied to the stats
    /// readback) and every parameter gradient in the stack's gradient buffer; the parameters
    /// are not changed.
    ///
    /// # Panics
    /// When `loss.perceptual` is asked of a pipeline built without the VGG weights.
    pub fn record_loss_and_gradient(&self, rec: &mut Recorder, inputs: StepInputs<'_>, loss: LossTarget<'_>) {
        let StepInputs { cfg, model, tables, data } = inputs;
        let LossTarget { view, target, perceptual } = loss;
        let (f, c) = data.train_views[view];
        let (n, g, stack) = (self.n_texels(), self.n_gaussians(), &model.stack);
        self.record_forward(rec, inputs, f, c);
        let images = LossImages { image: &self.frame().outputs.image, target: &self.target, shape: self.image };
        rec.scope("loss", |rec| {
            self.k.unpack.record(rec, target, &self.target, self.image.height * self.image.width);
            self.k.loss.record_loss_and_grad(
                rec,
                images.pass(cfg.loss_weights(), &self.loss_scratch),
                &self.loss_values,
                GradOutput::overwrite(&self.d_image),
            );
        });
        if perceptual {
            let p = self.perceptual.as_ref().expect("the perceptual term needs a pipeline built with the VGG weights");
            let (h, w) = (self.image.height, self.image.width);
            let grad = ImageGrad { d_image: at(&self.d_image, 0), scale: cfg.vgg_weight, accumulate: true };
            rec.scope("loss.perceptual", |rec| {
                let images = ImagePair::new(at(&self.frame().outputs.image, 0), at(&self.target, 0), h, w);
                p.loss.record(rec, images, &p.scratch, LossOut::new(at(&p.value, 0), Some(grad)))
            });
            rec.copy_buffer(p.value.whole(), self.readbacks.stats.range(self.perceptual_slot(), 1));
        }
        let (b, scene) = (&self.fwd.b, self.fwd.scene(&data.background));
        let upstream = RasterUpstream { image: &self.d_image, alpha: &self.d_alpha, depth: None };
        // Through the 3D filter, the splatting's covariance and opacity gradients are its outputs'.
        let (d_cov, d_op) = self.d_filtered.as_ref().map_or((&self.d_samples, &self.d_opacities), |(c, o)| (c, o));
        let grads = SplatGrads { means: &self.d_means, covariances: d_cov, colors: &self.d_colors, opacities: d_op };
        rec.scope("backward.splat", |rec| {
            self.fwd.k.splatter.record_backward(rec, &scene, &data.cameras[c], &b.frame, &upstream, &grads)
        });
        if let (Some(f), Some((d_cov, d_op))) = (&self.fwd.filter3d, &self.d_filtered) {
            rec.scope("backward.filter3d", |rec| {
                let input = FilterGaussians { covariances: &b.samples, opacities: &b.opacities };
                let d_out = FilterGaussians { covariances: d_cov, opacities: d_op };
                let d_input = FilterGaussians { covariances: &self.d_samples, opacities: &self.d_opacities };
                f.kernels.record_backward(rec, input, &f.rates, d_out, d_input, g);
            });
        }
        let geometry = stack.tensor("geometry");
        let d_geometry = stack.tensor_grad("geometry");
        let d_appearance = stack.tensor_grad("appearance");
        let d_inputs = GaussianInputs { means: &self.d_means, colors: &self.d_colors, opacities: &self.d_opacities };
        if self.fwd.samples_locally() {
            let (d_local, d_samples) = (&self.d_local_samples, &self.d_samples);
            rec.scope("backward.sample", |rec| {
                self.fwd.k.gaussians.record_backward(rec, &b.opacities, &d_inputs, d_samples, g);
                // The lift adjoint per sample writes channels 0..10; opacity logit and colours copy.
                self.fwd.k.lift.record_backward(
                    rec,
                    LiftInputs { local: &b.local_samples, frames: &b.sample_frames, n: g },
                    d_samples,
                    d_local,
                );
                rec.copy_buffer(d_samples.range(PAYLOAD_OPACITY * g, g), d_local.range(GEOMETRY_OPACITY * g, g));
                rec.copy_buffer(d_samples.range(PAYLOAD_RGB * g, 3 * g), d_local.range(LOCAL_PAYLOAD_RGB * g, 3 * g));
                self.fwd.k.sample.record_backward(
                    rec,
                    SampleInputs {
                        map: &b.local_payload,
                        shape: self.fwd.local_payload_shape(),
                        points: &tables.points,
                        n: g,
                    },
                    &self.sample_inverse,
                    d_local,
                    &self.d_payload,
                    &self.d_points,
                );
            });
            rec.scope("backward.texel", |rec| {
                rec.copy_buffer(
                    self.d_payload.range(0, GEOMETRY_CHANNELS * n),
                    d_geometry.range(0, GEOMETRY_CHANNELS * n),
                );
                rec.copy_buffer(self.d_payload.range(LOCAL_PAYLOAD_RGB * n, 3 * n), d_appearance.range(0, 3 * n));
                self.k.regularizer.record(rec, geometry, d_geometry, &self.reg_partials, n, cfg.regularizer_weights());
            });
        } else {
            rec.scope("backward.sample", |rec| {
                self.fwd.k.gaussians.record_backward(rec, &b.opacities, &d_inputs, &self.d_samples, g);
                self.fwd.k.sample.record_backward(
                    rec,
                    SampleInputs { map: &b.payload, shape: self.fwd.payload_shape(), points: &tables.points, n: g },
                    &self.sample_inverse,
                    &self.d_samples,
                    &self.d_payload,
                    &self.d_points,
                );
            });
            rec.scope("backward.texel", |rec| {
                // The lift adjoint writes geometry channels 0..10 (LOCAL_CHANNELS) from payload
                // channels 0..9; the opacity logit and the colours are plain copies.
                self.fwd.k.lift.record_backward(
                    rec,
                    LiftInputs { local: geometry, frames: &b.frames, n },
                    &self.d_payload,
                    d_geometry,
                );
                rec.copy_buffer(
                    self.d_payload.range(PAYLOAD_OPACITY * n, n),
                    d_geometry.range(GEOMETRY_OPACITY * n, n),
                );
                rec.copy_buffer(self.d_payload.range(PAYLOAD_RGB * n, 3 * n), d_appearance.range(0, 3 * n));
                self.k.regularizer.record(rec, geometry, d_geometry, &self.reg_partials, n, cfg.regularizer_weights());
            });
        }
        rec.scope("backward.decoders", |rec| stack.record_backward(rec));
        rec.copy_buffer(self.loss_values.whole(), self.readbacks.stats.range(0, LOSS_VALUES));
        rec.copy_buffer(self.reg_partials.whole(), self.readbacks.stats.range(LOSS_VALUES, self.reg_partials.len()));
    }

    /// Records the zeroing of the submission's non-finite gradient count: before the first
    /// [`Pipeline::record_step`] of a submission, whose every step adds the count of its
    /// gradient (one read of the gradient on the GPU, no atomics while it is finite).
    pub fn record_health_reset(&self, rec: &mut Recorder) {
        self.k.fill.record(rec, &self.health, 0, 1, 0);
    }

    /// Records the copy of the count to [`Readbacks::words`], after the submission's last step.
    pub fn record_health_readback(&self, rec: &mut Recorder) {
        rec.copy_buffer(self.health.whole(), self.readbacks.words.range(NON_FINITE_SLOT, 1));
    }

    /// Non-finite gradient elements over the last submission's steps (read after its wait).
    pub fn non_finite_gradients(&self) -> u32 {
        self.readbacks.words.read()[NON_FINITE_SLOT]
    }

    /// Records the photometric loss of the rendered image against `target` (no gradient use),
    /// values copied to the stats readback (evaluation).
    pub fn record_eval_loss(&self, rec: &mut Recorder, cfg: &TrainConfig, target: &Buffer<f32>) {
        let images = LossImages { image: &self.frame().outputs.image, target, shape: self.image };
        self.k.loss.record(rec, images.pass(cfg.loss_weights(), &self.loss_scratch), &self.loss_values);
        rec.copy_buffer(self.loss_values.whole(), self.readbacks.stats.range(0, LOSS_VALUES));
    }

    /// Grows the bins when the last render's intersections overflowed (read from the
    /// readback); returns whether it grew.
    pub fn grow_if_needed(&mut self, ctx: &Context) -> crate::Result<bool> {
        let total = self.readbacks.words.read()[0];
        Ok(self.fwd.grow_if_needed(ctx, total)?)
    }
}
