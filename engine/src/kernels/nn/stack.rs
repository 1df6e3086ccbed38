//! A decoder stack declared as data ([`StackSpec`]): named activation tensors (planar
//! `[C][H][W]`), layers reading a channel slice of one tensor and writing a channel slice of
//! another (channel concat = two layers writing disjoint slices of one tensor; fan-out = two
//! layers reading one tensor), and parameter groups with learning rates.
//!
//! [`Stack`] allocates everything once: ONE flat parameter buffer and ONE flat gradient buffer
//! (layers ordered by group, so every group is one contiguous run for Adam; each layer's run is
//! `[v | g | b]`), one buffer per tensor and per tensor gradient, the weight-norm state and the
//! shared weight-gradient scratch. A forward-only stack ([`Stack::forward_only`], for renderers)
//! allocates parameters, tensors and the weight-norm state only. [`Stack::record_forward`] / [`Stack::record_backward`]
//! record into a caller's recorder. The backward pass reads the gradients of the *output*
//! tensors (those no layer reads) from [`Stack::tensor_grad`], writes every parameter gradient,
//! and the gradients of the *input* tensors (those no layer writes). Where a tensor feeds
//! several layers its gradient is accumulated (the first layer in backward order writes).
//!
//! Checked at construction (panics, caller bugs): names unique and known, shapes consistent,
//! each tensor channel written by at most one layer, layers in dependency order, and every
//! channel of a non-output tensor read by some layer (so no gradient is left unwritten).
//! The paper's models are built in the avatar crate (`avatar::presets`).

use std::ops::Range;

use crate::buffer::{Buffer, MemoryKind};
use crate::kernels::optim::adam::AdamGroup;
use crate::recorder::Recorder;
use crate::rng::SplitMix64;
use crate::{Context, Result};

use super::init::init_layer;
use super::layer::{at, Backward, Forward, WnLayers};
use super::{Activation, LayerKind, LayerShape};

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
            assert!(
                (t.channels, t.height, t.width) == (channels, height, width),
                "tensor \"{name}\" redeclared as [{channels}][{height}][{width}]; it is [{}][{}][{}]",
                t.channels,
                t.height,
                t.width
            );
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
    pub fn layer(
        &mut self,
        name: &str,
        kind: LayerKind,
        input: (&str, usize),
        cin: usize,
        output: (&str, usize),
        cout: usize,
        activation: Activation,
        group: usize,
    ) {
        let (ti, to) = (self.find(input.0), self.find(output.0));
        assert!(
            ti != to,
            "layer \"{name}\" reads and writes \"{}\": a layer's input and output must be different tensors",
            input.0
        );
        let (tin, tout) = (&self.tensors[ti], &self.tensors[to]);
        let shape = match kind {
            LayerKind::Linear => {
                assert!(
                    input.1 == 0 && cin == tin.len() && output.1 == 0 && cout == tout.len(),
                    "linear layer \"{name}\" reads and writes whole tensors"
                );
                LayerShape::linear(cin, cout)
            }
            LayerKind::Conv3x3 { stride } => LayerShape::conv3x3(cin, cout, tin.height, tin.width, stride),
            LayerKind::ConvTranspose4x4 => LayerShape::conv_transpose(cin, cout, tin.height, tin.width),
        };
        if kind != LayerKind::Linear {
            for (verb, first, count, t) in [("reads", input.1, cin, tin), ("writes", output.1, cout, tout)] {
                assert!(
                    first + count <= t.channels,
                    "layer \"{name}\" {verb} channels {first}..{} of \"{}\" ({} channels)",
                    first + count,
                    t.name,
                    t.channels
                );
            }
            assert!(
                (shape.out_height(), shape.out_width()) == (tout.height, tout.width),
                "layer \"{name}\" outputs {}×{} but \"{}\" is {}×{}",
                shape.out_height(),
                shape.out_width(),
                tout.name,
                tout.height,
                tout.width
            );
        }
        assert!(group < self.groups.len(), "layer \"{name}\": no group {group}");
        self.layers.push(LayerSpec {
            name: name.into(),
            shape,
            activation,
            input: (ti, input.1),
            output: (to, output.1),
            group,
        });
    }

    fn read_range(&self, l: &LayerSpec) -> Range<usize> {
        if l.shape.kind == LayerKind::Linear {
            0..self.tensors[l.input.0].channels
        } else {
            l.input.1..l.input.1 + l.shape.in_channels
        }
    }

    fn write_range(&self, l: &LayerSpec) -> Range<usize> {
        if l.shape.kind == LayerKind::Linear {
            0..self.tensors[l.output.0].channels
        } else {
            l.output.1..l.output.1 + l.shape.out_channels
        }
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
        let mut written: Vec<Vec<bool>> =
            self.tensors.iter().enumerate().map(|(i, t)| vec![inputs.contains(&i); t.channels]).collect();
        let mut read: Vec<Vec<bool>> = self.tensors.iter().map(|t| vec![false; t.channels]).collect();
        for l in &self.layers {
            for c in self.read_range(l) {
                assert!(
                    written[l.input.0][c],
                    "layer \"{}\" reads channel {c} of \"{}\" before any layer writes it",
                    l.name, self.tensors[l.input.0].name
                );
                read[l.input.0][c] = true;
            }
            for c in self.write_range(l) {
                assert!(
                    !written[l.output.0][c],
                    "layer \"{}\" writes channel {c} of \"{}\", which is already written",
                    l.name, self.tensors[l.output.0].name
                );
                written[l.output.0][c] = true;
            }
        }
        let outputs = self.outputs();
        for (t, spec) in self.tensors.iter().enumerate() {
            assert!(written[t].iter().all(|&w| w), "tensor \"{}\" has channels no layer writes", spec.name);
            assert!(
                outputs.contains(&t) || read[t].iter().all(|&r| r),
                "tensor \"{}\" has channels no layer reads (their gradient would be undefined)",
                spec.name
            );
        }
        let mut grad_written: Vec<Vec<bool>> = self.tensors.iter().map(|t| vec![false; t.channels]).collect();
        let mut accumulate = vec![false; self.layers.len()];
        for (i, l) in self.layers.iter().enumerate().rev() {
            let range = self.read_range(l);
            let seen: Vec<bool> = range.clone().map(|c| grad_written[l.input.0][c]).collect();
            assert!(
                seen.iter().all(|&s| s) || seen.iter().all(|&s| !s),
                "layer \"{}\" reads a channel range of \"{}\" that other layers read only in part",
                l.name,
                self.tensors[l.input.0].name
            );
            accumulate[i] = seen.first().copied().unwrap_or(false);
            range.for_each(|c| grad_written[l.input.0][c] = true);
        }
        accumulate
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
    tensors: Vec<Buffer<f32>>,
    state: Buffer<f32>,
    /// `None` for a forward-only stack.
    adjoint: Option<AdjointBuffers>,
}

/// What only the backward pass uses.
#[derive(Debug)]
struct AdjointBuffers {
    /// All parameter gradients, the layout of `params`.
    grads: Buffer<f32>,
    tensor_grads: Vec<Buffer<f32>>,
    scratch: Buffer<f32>,
}

impl Stack {
    /// Checks `spec` and allocates its buffers (parameters uninitialized: see
    /// [`Stack::upload_params`] and [`StackSpec::initial_params`]).
    pub fn new(ctx: &Context, spec: StackSpec) -> Result<Self> {
        Self::allocate(ctx, spec, true)
    }

    /// Like [`Stack::new`], without gradient buffers or scratch: it records forward passes
    /// only ([`Stack::record_backward`], [`Stack::grads`] and [`Stack::tensor_grad`] panic).
    pub fn forward_only(ctx: &Context, spec: StackSpec) -> Result<Self> {
        Self::allocate(ctx, spec, false)
    }

    fn allocate(ctx: &Context, spec: StackSpec, with_adjoint: bool) -> Result<Self> {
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
        let adjoint = if with_adjoint {
            let tensor_grads =
                spec.tensors.iter().map(|t| buf(t.len(), &format!("d_{}", t.name))).collect::<Result<Vec<_>>>()?;
            Some(AdjointBuffers {
                grads: buf(total, "stack grads")?,
                tensor_grads,
                scratch: buf(scratch_len, "stack weight-gradient scratch")?,
            })
        } else {
            None
        };
        Ok(Self {
            kernels: WnLayers::new(ctx)?,
            accumulate,
            param_offsets,
            group_ranges,
            state_offsets,
            params: buf(total, "stack params")?,
            tensors,
            state: buf(state_len, "stack weight-norm state")?,
            adjoint,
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

    fn adjoint(&self) -> &AdjointBuffers {
        self.adjoint.as_ref().expect("a forward-only stack (Stack::forward_only) has no gradients")
    }

    /// All parameter gradients, flat, the layout of [`Stack::params`].
    pub fn grads(&self) -> &Buffer<f32> {
        &self.adjoint().grads
    }

    /// Tensor `name`'s gradient buffer.
    pub fn tensor_grad(&self, name: &str) -> &Buffer<f32> {
        &self.adjoint().tensor_grads[self.spec.find(name)]
    }

    /// One Adam group per stack group.
    pub fn adam_groups(&self) -> Vec<AdamGroup> {
        self.group_ranges
            .iter()
            .zip(&self.spec.groups)
            .map(|(r, g)| AdamGroup { offset: r.start, len: r.len(), lr: g.lr })
            .collect()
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
        let adjoint = self.adjoint();
        for (i, l) in self.spec.layers.iter().enumerate().rev() {
            let x_off = self.slice_offset(l.input.0, l.input.1);
            let y_off = self.slice_offset(l.output.0, l.output.1);
            let io = Backward {
                x: at(&self.tensors[l.input.0], x_off),
                y: at(&self.tensors[l.output.0], y_off),
                d_y: at(&adjoint.tensor_grads[l.output.0], y_off),
                d_x: Some(at(&adjoint.tensor_grads[l.input.0], x_off)),
                accumulate_d_x: self.accumulate[i],
                params: at(&self.params, self.param_offsets[i]),
                grads: at(&adjoint.grads, self.param_offsets[i]),
                state: at(&self.state, self.state_offsets[i]),
                scratch: &adjoint.scratch,
            };
            rec.scope(format!("{}.backward", l.name), |rec| {
                self.kernels.record_backward(rec, &l.shape, l.activation, &io)
            });
        }
    }
}
