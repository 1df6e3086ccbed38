//! A decoder stack declared as data ([`StackSpec`]): named activation tensors (planar
//! `[C][H][W]`), layers reading a channel slice of one tensor and writing a channel slice of
//! another (channel concat = two layers writing disjoint slices of one tensor; fan-out = two
//! layers reading one tensor), and parameter groups with learning rates.
//!
//! [`Stack`] allocates everything once: ONE flat parameter buffer and ONE flat gradient buffer
//! (layers ordered by group, so every group is one contiguous run for Adam; each layer's run is
//! `[v | g | b]`), one buffer per tensor and per tensor gradient, the weight-norm state and the
//! shared weight-gradient scratch. [`Stack::record_forward`] / [`Stack::record_backward`]
//! record into a caller's recorder. The backward pass reads the gradients of the *output*
//! tensors (those no layer reads) from [`Stack::tensor_grad`], writes every parameter gradient,
//! and the gradients of the *input* tensors (those no layer writes). Where a tensor feeds
//! several layers its gradient is accumulated (the first layer in backward order writes).
//!
//! Checked at construction (panics, caller bugs): names unique and known, shapes consistent,
//! each tensor channel written by at most one layer, layers in dependency order, and every
//! channel of a non-output tensor read by some layer (so no gradient is left unwritten).
//! The paper's models: [`ModelConfig`] and [`StackSpec::texavatars`] (Exp2Code + `D_g` +
//! `D_a`), or each part alone.

use std::ops::Range;

use crate::buffer::{Buffer, MemoryKind};
use crate::kernels::optim::adam::AdamGroup;
use crate::recorder::Recorder;
use crate::rng::SplitMix64;
use crate::{Context, Result};

use super::init::init_layer;
use super::layer::{at, Backward, Forward, WnLayers};
use super::{Activation, LayerKind, LayerShape, LEAKY_SLOPE};

/// An activation tensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Unique name.
    pub name: String,
    /// Channels.
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl TensorSpec {
    /// Elements.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// True when empty (never, for a checked spec).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A layer of the stack.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSpec {
    /// Name (profiles, errors).
    pub name: String,
    /// Shape (input size = the input tensor's; linear reads the whole tensor flattened).
    pub shape: LayerShape,
    /// Output nonlinearity.
    pub activation: Activation,
    /// Input tensor index and first channel read.
    pub input: (usize, usize),
    /// Output tensor index and first channel written.
    pub output: (usize, usize),
    /// Parameter group.
    pub group: usize,
}

/// A parameter group.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupSpec {
    /// Name.
    pub name: String,
    /// Adam learning rate.
    pub lr: f32,
}

/// A stack: tensors, layers (in execution order) and groups.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StackSpec {
    /// Tensors.
    pub tensors: Vec<TensorSpec>,
    /// Layers, in execution order.
    pub layers: Vec<LayerSpec>,
    /// Groups.
    pub groups: Vec<GroupSpec>,
}

/// Sizes of the TexAvatars model (DESIGN §7); `paper()` and a `tiny()` test preset.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    /// Texel map side `R` (a power-of-two multiple of the concat size).
    pub r: usize,
    /// Code length (ψ 100 + θ 15 + η 128 = 243).
    pub code_len: usize,
    /// Exp2Code output `[C][S][S]`: channels.
    pub feature_channels: usize,
    /// Exp2Code output side `S` (8).
    pub feature_size: usize,
    /// `D_g` widths after the feature map (top ones dropped at smaller R).
    pub geometry_widths: Vec<usize>,
    /// `D_g` output channels (11).
    pub geometry_out: usize,
    /// `D_a` transposed convs before the concat (each doubles the side).
    pub appearance_up: Vec<usize>,
    /// View-embedding conv widths (two stride-2 3×3 convs from the 6-channel Plücker map).
    pub view_widths: [usize; 2],
    /// `D_a` 3×3 convs after the concat.
    pub appearance_convs: Vec<usize>,
    /// `D_a` transposed convs after the convs, before the output layer (top ones dropped).
    pub appearance_top: Vec<usize>,
    /// `D_a` output channels (3).
    pub appearance_out: usize,
    /// Learning rate of Exp2Code (4e-4).
    pub lr_code: f32,
    /// Learning rate of the decoders (6e-4).
    pub lr_decoders: f32,
}

/// Plücker ray-map channels.
pub const PLUCKER_CHANNELS: usize = 6;

impl ModelConfig {
    /// The paper's sizes at texel side `r` (512 in the paper).
    pub fn paper(r: usize) -> Self {
        Self {
            r,
            code_len: 243,
            feature_channels: 256,
            feature_size: 8,
            geometry_widths: vec![256, 128, 128, 64, 32],
            geometry_out: 11,
            appearance_up: vec![256, 128],
            view_widths: [16, 32],
            appearance_convs: vec![128, 128],
            appearance_top: vec![64, 64, 3],
            appearance_out: 3,
            lr_code: 4e-4,
            lr_decoders: 6e-4,
        }
    }

    /// A tiny model for tests: feature `[5][2][2]`, R = 16, concat at 8², view map at 32².
    pub fn tiny() -> Self {
        Self {
            r: 16,
            code_len: 7,
            feature_channels: 5,
            feature_size: 2,
            geometry_widths: vec![6, 4],
            geometry_out: 3,
            appearance_up: vec![6, 3],
            view_widths: [3, 2],
            appearance_convs: vec![4, 5],
            appearance_top: vec![3],
            appearance_out: 3,
            lr_code: 4e-4,
            lr_decoders: 6e-4,
        }
    }

    /// Side of the `D_a` concat.
    pub fn concat_size(&self) -> usize {
        self.feature_size << self.appearance_up.len()
    }

    /// Side of the Plücker input (four times the concat side: two stride-2 convs).
    pub fn view_size(&self) -> usize {
        4 * self.concat_size()
    }

    fn levels(&self, from: usize) -> usize {
        assert!(self.r >= 2 * from && self.r % from == 0 && (self.r / from).is_power_of_two(), "R = {} must be a power-of-two multiple (≥ 2×) of {from}", self.r);
        (self.r / from).trailing_zeros() as usize
    }
}

const LEAKY: Activation = Activation::LeakyRelu(LEAKY_SLOPE);

impl StackSpec {
    /// An empty spec.
    pub fn new() -> Self {
        Self::default()
    }

    /// Index of tensor `name` (panics if unknown).
    pub fn find(&self, name: &str) -> usize {
        self.tensors.iter().position(|t| t.name == name).unwrap_or_else(|| panic!("stack has no tensor \"{name}\""))
    }

    /// Adds a tensor, or returns the existing one when its shape matches (panics otherwise).
    pub fn tensor(&mut self, name: &str, channels: usize, height: usize, width: usize) -> usize {
        if let Some(i) = self.tensors.iter().position(|t| t.name == name) {
            let t = &self.tensors[i];
            assert!((t.channels, t.height, t.width) == (channels, height, width), "tensor \"{name}\" redeclared as [{channels}][{height}][{width}]; it is [{}][{}][{}]", t.channels, t.height, t.width);
            return i;
        }
        assert!(channels > 0 && height > 0 && width > 0, "tensor \"{name}\": sizes must be positive");
        self.tensors.push(TensorSpec { name: name.into(), channels, height, width });
        self.tensors.len() - 1
    }

    /// Adds a group (or returns the one with this name).
    pub fn group(&mut self, name: &str, lr: f32) -> usize {
        if let Some(i) = self.groups.iter().position(|g| g.name == name) {
            return i;
        }
        self.groups.push(GroupSpec { name: name.into(), lr });
        self.groups.len() - 1
    }

    /// Adds a layer reading `cin` channels of `input` from `in_channel` and writing `cout`
    /// channels of `output` from `out_channel`. Linear layers read and write whole tensors.
    #[allow(clippy::too_many_arguments)]
    pub fn layer(&mut self, name: &str, kind: LayerKind, input: (&str, usize), cin: usize, output: (&str, usize), cout: usize, activation: Activation, group: usize) {
        let (ti, to) = (self.find(input.0), self.find(output.0));
        let (tin, tout) = (&self.tensors[ti], &self.tensors[to]);
        let shape = match kind {
            LayerKind::Linear => {
                assert!(input.1 == 0 && cin == tin.len() && output.1 == 0 && cout == tout.len(), "linear layer \"{name}\" reads and writes whole tensors");
                LayerShape::linear(cin, cout)
            }
            LayerKind::Conv3x3 { stride } => LayerShape::conv3x3(cin, cout, tin.height, tin.width, stride),
            LayerKind::ConvTranspose4x4 => LayerShape::conv_transpose(cin, cout, tin.height, tin.width),
        };
        if kind != LayerKind::Linear {
            assert!(input.1 + cin <= tin.channels, "layer \"{name}\" reads channels {}..{} of \"{}\" ({} channels)", input.1, input.1 + cin, tin.name, tin.channels);
            assert!(output.1 + cout <= tout.channels, "layer \"{name}\" writes channels {}..{} of \"{}\" ({} channels)", output.1, output.1 + cout, tout.name, tout.channels);
            assert!((shape.out_height(), shape.out_width()) == (tout.height, tout.width), "layer \"{name}\" outputs {}×{} but \"{}\" is {}×{}", shape.out_height(), shape.out_width(), tout.name, tout.height, tout.width);
        }
        assert!(group < self.groups.len(), "layer \"{name}\": no group {group}");
        self.layers.push(LayerSpec { name: name.into(), shape, activation, input: (ti, input.1), output: (to, output.1), group });
    }

    fn read_range(&self, l: &LayerSpec) -> Range<usize> {
        if l.shape.kind == LayerKind::Linear { 0..self.tensors[l.input.0].channels } else { l.input.1..l.input.1 + l.shape.in_channels }
    }

    fn write_range(&self, l: &LayerSpec) -> Range<usize> {
        if l.shape.kind == LayerKind::Linear { 0..self.tensors[l.output.0].channels } else { l.output.1..l.output.1 + l.shape.out_channels }
    }

    /// Tensors no layer writes (the caller fills them).
    pub fn inputs(&self) -> Vec<usize> {
        (0..self.tensors.len()).filter(|&t| !self.layers.iter().any(|l| l.output.0 == t)).collect()
    }

    /// Tensors no layer reads (the caller provides their gradients).
    pub fn outputs(&self) -> Vec<usize> {
        (0..self.tensors.len()).filter(|&t| !self.layers.iter().any(|l| l.input.0 == t)).collect()
    }

    /// Checks the whole spec (see the module docs) and returns, per layer, whether its
    /// backward pass accumulates into the input gradient.
    pub fn check(&self) -> Vec<bool> {
        let inputs = self.inputs();
        let mut written: Vec<Vec<bool>> = self.tensors.iter().enumerate().map(|(i, t)| vec![inputs.contains(&i); t.channels]).collect();
        let mut read: Vec<Vec<bool>> = self.tensors.iter().map(|t| vec![false; t.channels]).collect();
        for l in &self.layers {
            for c in self.read_range(l) {
                assert!(written[l.input.0][c], "layer \"{}\" reads channel {c} of \"{}\" before any layer writes it", l.name, self.tensors[l.input.0].name);
                read[l.input.0][c] = true;
            }
            for c in self.write_range(l) {
                assert!(!written[l.output.0][c], "layer \"{}\" writes channel {c} of \"{}\", which is already written", l.name, self.tensors[l.output.0].name);
                written[l.output.0][c] = true;
            }
        }
        let outputs = self.outputs();
        for (t, spec) in self.tensors.iter().enumerate() {
            assert!(written[t].iter().all(|&w| w), "tensor \"{}\" has channels no layer writes", spec.name);
            assert!(outputs.contains(&t) || read[t].iter().all(|&r| r), "tensor \"{}\" has channels no layer reads (their gradient would be undefined)", spec.name);
        }
        let mut grad_written: Vec<Vec<bool>> = self.tensors.iter().map(|t| vec![false; t.channels]).collect();
        let mut accumulate = vec![false; self.layers.len()];
        for (i, l) in self.layers.iter().enumerate().rev() {
            let range = self.read_range(l);
            let seen: Vec<bool> = range.clone().map(|c| grad_written[l.input.0][c]).collect();
            assert!(seen.iter().all(|&s| s) || seen.iter().all(|&s| !s), "layer \"{}\" reads a channel range of \"{}\" that other layers read only in part", l.name, self.tensors[l.input.0].name);
            accumulate[i] = seen.first().copied().unwrap_or(false);
            range.for_each(|c| grad_written[l.input.0][c] = true);
        }
        accumulate
    }

    /// Exp2Code: `code [L] → feature [C·S·S]` (linear, LeakyReLU), into `feature`.
    pub fn add_exp2code(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("code", cfg.code_len, 1, 1);
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        self.layer("exp2code", LayerKind::Linear, ("code", 0), cfg.code_len, ("feature", 0), cfg.feature_channels * cfg.feature_size * cfg.feature_size, LEAKY, group);
    }

    /// `D_g`: transposed convs from `feature` to `geometry [out][R][R]`, no activation last.
    pub fn add_geometry_decoder(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        let levels = cfg.levels(cfg.feature_size);
        assert!(levels - 1 <= cfg.geometry_widths.len(), "D_g at R = {} needs {} widths", cfg.r, levels - 1);
        let mut widths: Vec<usize> = cfg.geometry_widths[..levels - 1].to_vec();
        widths.push(cfg.geometry_out);
        let (mut from, mut cin, mut side) = ("feature".to_string(), cfg.feature_channels, cfg.feature_size);
        for (j, &cout) in widths.iter().enumerate() {
            side *= 2;
            let last = j + 1 == widths.len();
            let to = if last { "geometry".to_string() } else { format!("geometry.{j}") };
            self.tensor(&to, cout, side, side);
            self.layer(&format!("geometry.up{j}"), LayerKind::ConvTranspose4x4, (&from, 0), cin, (&to, 0), cout, if last { Activation::None } else { LEAKY }, group);
            (from, cin) = (to, cout);
        }
    }

    /// `D_a`: transposed convs to the concat side, concat with the view embedding (two stride-2
    /// 3×3 convs of the `view [6][4s][4s]` Plücker map), 3×3 convs, transposed convs to
    /// `appearance [out][R][R]`, no activation last.
    pub fn add_appearance_decoder(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        let cs = cfg.concat_size();
        let up_out = *cfg.appearance_up.last().expect("D_a needs at least one transposed conv before the concat");
        let concat_channels = up_out + cfg.view_widths[1];
        self.tensor("appearance.concat", concat_channels, cs, cs);
        let (mut from, mut cin, mut side) = ("feature".to_string(), cfg.feature_channels, cfg.feature_size);
        for (j, &cout) in cfg.appearance_up.iter().enumerate() {
            side *= 2;
            let last = j + 1 == cfg.appearance_up.len();
            let to = if last { "appearance.concat".to_string() } else { format!("appearance.up{j}") };
            self.tensor(&to, if last { concat_channels } else { cout }, side, side);
            self.layer(&format!("appearance.up{j}"), LayerKind::ConvTranspose4x4, (&from, 0), cin, (&to, 0), cout, LEAKY, group);
            (from, cin) = (to, cout);
        }
        let vs = cfg.view_size();
        self.tensor("view", PLUCKER_CHANNELS, vs, vs);
        self.tensor("appearance.view0", cfg.view_widths[0], vs / 2, vs / 2);
        self.layer("appearance.view0", LayerKind::Conv3x3 { stride: 2 }, ("view", 0), PLUCKER_CHANNELS, ("appearance.view0", 0), cfg.view_widths[0], LEAKY, group);
        self.layer("appearance.view1", LayerKind::Conv3x3 { stride: 2 }, ("appearance.view0", 0), cfg.view_widths[0], ("appearance.concat", up_out), cfg.view_widths[1], LEAKY, group);
        let (mut from, mut cin) = ("appearance.concat".to_string(), concat_channels);
        for (j, &cout) in cfg.appearance_convs.iter().enumerate() {
            let to = format!("appearance.conv{j}");
            self.tensor(&to, cout, cs, cs);
            self.layer(&to, LayerKind::Conv3x3 { stride: 1 }, (&from, 0), cin, (&to, 0), cout, LEAKY, group);
            (from, cin) = (to, cout);
        }
        let levels = cfg.levels(cs);
        assert!(levels - 1 <= cfg.appearance_top.len(), "D_a at R = {} needs {} top widths", cfg.r, levels - 1);
        let mut widths: Vec<usize> = cfg.appearance_top[..levels - 1].to_vec();
        widths.push(cfg.appearance_out);
        let mut side = cs;
        for (j, &cout) in widths.iter().enumerate() {
            side *= 2;
            let last = j + 1 == widths.len();
            let to = if last { "appearance".to_string() } else { format!("appearance.top{j}") };
            self.tensor(&to, cout, side, side);
            self.layer(&format!("appearance.top{j}"), LayerKind::ConvTranspose4x4, (&from, 0), cin, (&to, 0), cout, if last { Activation::None } else { LEAKY }, group);
            (from, cin) = (to, cout);
        }
    }

    /// Exp2Code alone (`code → feature`).
    pub fn exp2code(cfg: &ModelConfig) -> Self {
        let mut s = Self::new();
        let g = s.group("exp2code", cfg.lr_code);
        s.add_exp2code(cfg, g);
        s
    }

    /// `D_g` alone (`feature → geometry`).
    pub fn geometry_decoder(cfg: &ModelConfig) -> Self {
        let mut s = Self::new();
        let g = s.group("geometry", cfg.lr_decoders);
        s.add_geometry_decoder(cfg, g);
        s
    }

    /// `D_a` alone (`feature`, `view → appearance`).
    pub fn appearance_decoder(cfg: &ModelConfig) -> Self {
        let mut s = Self::new();
        let g = s.group("appearance", cfg.lr_decoders);
        s.add_appearance_decoder(cfg, g);
        s
    }

    /// The whole model: `code`, `view` → `geometry`, `appearance`, three groups.
    pub fn texavatars(cfg: &ModelConfig) -> Self {
        let mut s = Self::new();
        let (gc, gg, ga) = (s.group("exp2code", cfg.lr_code), s.group("geometry", cfg.lr_decoders), s.group("appearance", cfg.lr_decoders));
        s.add_exp2code(cfg, gc);
        s.add_geometry_decoder(cfg, gg);
        s.add_appearance_decoder(cfg, ga);
        s
    }

    /// Parameter offsets per layer, group ranges and the total (layers ordered by group).
    pub fn param_layout(&self) -> (Vec<usize>, Vec<Range<usize>>, usize) {
        let mut offsets = vec![0; self.layers.len()];
        let mut ranges = Vec::new();
        let mut at = 0;
        for g in 0..self.groups.len() {
            let start = at;
            for (i, l) in self.layers.iter().enumerate().filter(|(_, l)| l.group == g) {
                offsets[i] = at;
                at += l.shape.param_len();
            }
            ranges.push(start..at);
        }
        (offsets, ranges, at)
    }

    /// Seeded initial parameters of the whole stack (layers initialized in declaration order
    /// from one stream), in the flat layout.
    pub fn initial_params(&self, seed: u64) -> Vec<f32> {
        let (offsets, _, total) = self.param_layout();
        let mut params = vec![0.0; total];
        let mut rng = SplitMix64::new(seed);
        for (l, &off) in self.layers.iter().zip(&offsets) {
            let p = init_layer(&l.shape, &mut rng);
            params[off..off + p.len()].copy_from_slice(&p);
        }
        params
    }
}

/// A stack's GPU buffers and kernels. See the module docs.
#[derive(Debug)]
pub struct Stack {
    spec: StackSpec,
    kernels: WnLayers,
    accumulate: Vec<bool>,
    param_offsets: Vec<usize>,
    group_ranges: Vec<Range<usize>>,
    state_offsets: Vec<usize>,
    /// All parameters, flat.
    pub params: Buffer<f32>,
    /// All parameter gradients, the layout of `params`.
    pub grads: Buffer<f32>,
    tensors: Vec<Buffer<f32>>,
    tensor_grads: Vec<Buffer<f32>>,
    state: Buffer<f32>,
    scratch: Buffer<f32>,
}

impl Stack {
    /// Checks `spec` and allocates its buffers (parameters uninitialized: see
    /// [`Stack::upload_params`] and [`StackSpec::initial_params`]).
    pub fn new(ctx: &Context, spec: StackSpec) -> Result<Self> {
        let accumulate = spec.check();
        let (param_offsets, group_ranges, total) = spec.param_layout();
        let mut state_offsets = Vec::new();
        let mut state_len = 0;
        for l in &spec.layers {
            state_offsets.push(state_len);
            state_len += l.shape.state_len();
        }
        let scratch_len = spec.layers.iter().map(|l| WnLayers::scratch_requirements(&l.shape)).max().unwrap_or(0);
        let buf = |len: usize, name: &str| Buffer::<f32>::new(ctx, len.max(1), MemoryKind::DeviceLocal, name);
        let tensors = spec.tensors.iter().map(|t| buf(t.len(), &t.name)).collect::<Result<Vec<_>>>()?;
        let tensor_grads = spec.tensors.iter().map(|t| buf(t.len(), &format!("d_{}", t.name))).collect::<Result<Vec<_>>>()?;
        Ok(Self {
            kernels: WnLayers::new(ctx)?,
            accumulate,
            param_offsets,
            group_ranges,
            state_offsets,
            params: buf(total, "stack params")?,
            grads: buf(total, "stack grads")?,
            tensors,
            tensor_grads,
            state: buf(state_len, "stack weight-norm state")?,
            scratch: buf(scratch_len, "stack weight-gradient scratch")?,
            spec,
        })
    }

    /// The spec.
    pub fn spec(&self) -> &StackSpec {
        &self.spec
    }

    /// Total parameters.
    pub fn param_len(&self) -> usize {
        self.group_ranges.last().map_or(0, |r| r.end)
    }

    /// Offset of layer `i`'s `[v | g | b]` in the flat buffers.
    pub fn param_offset(&self, layer: usize) -> usize {
        self.param_offsets[layer]
    }

    /// Uploads a full flat parameter vector (and waits).
    pub fn upload_params(&self, ctx: &Context, params: &[f32]) -> Result<()> {
        assert_eq!(params.len(), self.param_len(), "parameter vector length");
        ctx.upload(&self.params, 0, params)
    }

    /// Tensor `name`'s buffer.
    pub fn tensor(&self, name: &str) -> &Buffer<f32> {
        &self.tensors[self.spec.find(name)]
    }

    /// Tensor `name`'s gradient buffer.
    pub fn tensor_grad(&self, name: &str) -> &Buffer<f32> {
        &self.tensor_grads[self.spec.find(name)]
    }

    /// One Adam group per stack group.
    pub fn adam_groups(&self) -> Vec<AdamGroup> {
        self.group_ranges.iter().zip(&self.spec.groups).map(|(r, g)| AdamGroup { offset: r.start, len: r.len(), lr: g.lr }).collect()
    }

    fn slice_offset(&self, tensor: usize, channel: usize) -> usize {
        let t = &self.spec.tensors[tensor];
        channel * t.height * t.width
    }

    /// Records the forward pass of every layer (one timestamp scope per layer).
    pub fn record_forward(&self, rec: &mut Recorder) {
        for (i, l) in self.spec.layers.iter().enumerate() {
            let io = Forward {
                x: at(&self.tensors[l.input.0], self.slice_offset(l.input.0, l.input.1)),
                y: at(&self.tensors[l.output.0], self.slice_offset(l.output.0, l.output.1)),
                params: at(&self.params, self.param_offsets[i]),
                state: at(&self.state, self.state_offsets[i]),
            };
            rec.scope(l.name.clone(), |rec| self.kernels.record_forward(rec, &l.shape, l.activation, &io));
        }
    }

    /// Records the backward pass (layers in reverse order), after a forward pass in the same or
    /// an earlier submission with unchanged parameters.
    pub fn record_backward(&self, rec: &mut Recorder) {
        for (i, l) in self.spec.layers.iter().enumerate().rev() {
            let x_off = self.slice_offset(l.input.0, l.input.1);
            let y_off = self.slice_offset(l.output.0, l.output.1);
            let io = Backward {
                x: at(&self.tensors[l.input.0], x_off),
                y: at(&self.tensors[l.output.0], y_off),
                d_y: at(&self.tensor_grads[l.output.0], y_off),
                d_x: Some(at(&self.tensor_grads[l.input.0], x_off)),
                accumulate_d_x: self.accumulate[i],
                params: at(&self.params, self.param_offsets[i]),
                grads: at(&self.grads, self.param_offsets[i]),
                state: at(&self.state, self.state_offsets[i]),
                scratch: &self.scratch,
            };
            rec.scope(format!("{}.backward", l.name), |rec| self.kernels.record_backward(rec, &l.shape, l.activation, &io));
        }
    }
}
