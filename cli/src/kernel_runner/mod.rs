//! `texavatars kernel`: run and time any engine kernel on tensors from a file.
//!
//! The file format is the one of `tests/reference/*.safetensors` (see [`tensors`]): per kernel,
//! inputs, upstream gradients (`d_<output>`, read with `--backward`), outputs and gradients
//! (`d_<input>`) by those files' names, and scalar parameters (width, lr, ...) in the metadata.
//! Shapes are patterns with named sizes (`[N, 3]`); any sizes the kernel accepts are accepted.
//! With a repeat count, each phase is also timed from GPU timestamps.

mod adam;
pub mod cli;
mod dims;
mod flame;
mod loss;
mod nn;
mod perceptual;
mod splat;
pub mod tensors;
mod texel;

use std::cell::RefCell;
use std::path::Path;

use engine::{Context, Recorder};

use tensors::{shape_text, Dim, Outputs, Sizes, TensorFile};

/// What can go wrong, naming the tensor, parameter or file.
#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    /// No such kernel.
    #[error("unknown kernel \"{name}\"; `texavatars kernel list` shows: {available}")]
    UnknownKernel {
        /// The name asked for.
        name: String,
        /// Every kernel's name.
        available: String,
    },
    /// A required tensor is absent.
    #[error("tensor \"{name}\" {shape} is missing from the input file")]
    MissingTensor {
        /// Its name.
        name: String,
        /// Its expected shape.
        shape: String,
    },
    /// A tensor has the wrong dtype.
    #[error("tensor \"{name}\" is {got}, expected {expected}")]
    WrongDtype {
        /// Its name.
        name: String,
        /// Expected dtype.
        expected: &'static str,
        /// Found dtype.
        got: &'static str,
    },
    /// A tensor has the wrong shape.
    #[error("tensor \"{name}\" has shape {got}, expected {expected}")]
    WrongShape {
        /// Its name.
        name: String,
        /// Expected pattern.
        expected: String,
        /// Found shape.
        got: String,
    },
    /// A tensor holds NaN or infinity where the kernel forbids it.
    #[error("tensor \"{name}\" has a non-finite element ({value} at flat index {index})")]
    NonFinite {
        /// Its name.
        name: String,
        /// Flat index of the first one.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A metadata parameter is missing or invalid.
    #[error("parameter \"{name}\": {reason}")]
    BadParam {
        /// Its name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What failed.
        reason: String,
    },
    /// Serializing the outputs failed.
    #[error("writing the outputs: {0}")]
    Output(String),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] engine::Error),
}

/// One tensor of a kernel's interface.
#[derive(Debug, Clone, Copy)]
pub struct TensorInfo {
    /// Name in the file.
    pub name: &'static str,
    /// `float32` or `int32`.
    pub dtype: &'static str,
    /// Shape pattern.
    pub dims: &'static [Dim],
}

const fn f32_tensor(name: &'static str, dims: &'static [Dim]) -> TensorInfo {
    TensorInfo { name, dtype: "float32", dims }
}

const fn i32_tensor(name: &'static str, dims: &'static [Dim]) -> TensorInfo {
    TensorInfo { name, dtype: "int32", dims }
}

/// The gradient `name` of input `of`: its dtype and shape pattern.
const fn grad(name: &'static str, of: TensorInfo) -> TensorInfo {
    TensorInfo { name, ..of }
}

/// A runnable kernel: its interface (listed by `kernel list`) and its adapter.
#[derive(Debug)]
pub struct KernelInfo {
    /// Name on the command line (the reference file's stem).
    pub name: &'static str,
    /// One line on what it computes.
    pub about: &'static str,
    /// Metadata parameters: name and meaning (with the default, if any).
    pub params: &'static [(&'static str, &'static str)],
    /// Inputs.
    pub inputs: &'static [TensorInfo],
    /// Forward outputs.
    pub outputs: &'static [TensorInfo],
    /// Upstream gradients read with `--backward`.
    pub upstream: &'static [TensorInfo],
    /// Gradients written with `--backward`.
    pub grads: &'static [TensorInfo],
    /// What the throughput counts (e.g. "points").
    pub unit: &'static str,
    /// Runs the kernel in a session.
    pub run: fn(&Session<'_>) -> Result<Outputs, RunnerError>,
}

/// Every kernel the runner offers.
pub fn kernels() -> Vec<&'static KernelInfo> {
    vec![
        &texel::GRID_SAMPLE,
        &texel::FACE_JACOBIAN,
        &texel::LIFT,
        &splat::PROJECTION,
        &splat::RASTERIZE,
        &loss::SSIM,
        &nn::LINEAR_WN,
        &nn::CONV2D_WN,
        &nn::CONV_TRANSPOSE_WNUB,
        &nn::RESIZE_BILINEAR,
        &adam::ADAM,
        &perceptual::PERCEPTUAL,
        &flame::FLAME_LBS,
    ]
}

/// GPU time of one phase over the timed repetitions.
#[derive(Debug, Clone)]
pub struct PhaseTiming {
    /// `forward`, `backward` (GPU timestamps) or `cpu` (host clock).
    pub phase: &'static str,
    /// Milliseconds per run: median, min, max.
    pub median_ms: f64,
    /// See `median_ms`.
    pub min_ms: f64,
    /// See `median_ms`.
    pub max_ms: f64,
    /// Elements per run (in the kernel's unit).
    pub elements: usize,
}

/// Records one phase of a kernel.
pub type RecordFn<'a> = dyn Fn(&mut Recorder) + 'a;

/// One run's context for a kernel adapter.
#[derive(Debug)]
pub struct Session<'a> {
    /// The device.
    pub ctx: &'a Context,
    /// The inputs.
    pub input: &'a TensorFile,
    /// Whether to run the adjoint.
    pub backward: bool,
    /// Timed repetitions (0: none).
    pub repeat: usize,
    sizes: RefCell<Sizes>,
    timings: RefCell<Vec<PhaseTiming>>,
}

impl Session<'_> {
    /// A float32 input (or upstream gradient) by its interface entry.
    pub fn f32(&self, info: &TensorInfo) -> Result<Vec<f32>, RunnerError> {
        self.input.f32(info.name, info.dims, &mut self.sizes.borrow_mut())
    }

    /// An int32 input by its interface entry.
    pub fn i32(&self, info: &TensorInfo) -> Result<Vec<i32>, RunnerError> {
        self.input.i32(info.name, info.dims, &mut self.sizes.borrow_mut())
    }

    /// A named size bound by the inputs read so far.
    pub fn size(&self, name: &str) -> usize {
        *self.sizes.borrow().get(name).unwrap_or_else(|| panic!("size {name} is not bound by any input read so far"))
    }

    /// Runs a host (CPU) kernel once, then times it `repeat` times with the host clock.
    pub fn time_host(&self, elements: usize, body: &mut dyn FnMut()) {
        body();
        if self.repeat == 0 {
            return;
        }
        let mut ms: Vec<f64> = (0..self.repeat)
            .map(|_| {
                let start = std::time::Instant::now();
                body();
                start.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        self.timings.borrow_mut().push(PhaseTiming {
            phase: "cpu",
            median_ms: median(&ms),
            min_ms: ms[0],
            max_ms: ms[ms.len() - 1],
            elements,
        });
    }

    /// Runs `forward` (then `backward` when asked) once, then times each `repeat` times.
    pub fn execute(&self, elements: usize, forward: &RecordFn, backward: &RecordFn) -> Result<(), RunnerError> {
        self.execute_from(elements, &|_| {}, forward, backward)
    }

    /// [`Session::execute`] for kernels that update their inputs in place (Adam): `reset` is
    /// recorded before every forward run, outside its timed scope, so the run whose outputs are
    /// written and every timed one start from the file's inputs (repeats do not compound).
    pub fn execute_from(
        &self,
        elements: usize,
        reset: &RecordFn,
        forward: &RecordFn,
        backward: &RecordFn,
    ) -> Result<(), RunnerError> {
        let mut rec = self.ctx.recorder()?;
        reset(&mut rec);
        forward(&mut rec);
        if self.backward {
            backward(&mut rec);
        }
        self.ctx.submit(rec)?.wait()?;
        let phases: [(&'static str, &RecordFn); 2] = [("forward", forward), ("backward", backward)];
        for (phase, body) in phases.into_iter().take(if self.backward { 2 } else { 1 }) {
            if self.repeat == 0 {
                continue;
            }
            let mut ms = Vec::with_capacity(self.repeat);
            for _ in 0..self.repeat {
                let mut rec = self.ctx.recorder()?;
                if phase == "forward" {
                    reset(&mut rec);
                }
                rec.scope(phase, body);
                let scopes = self.ctx.submit(rec)?.wait()?;
                let scope = scopes.iter().find(|s| &*s.label == phase).expect("the phase's scope was timed");
                ms.push((scope.end_ns - scope.start_ns) * 1e-6);
            }
            ms.sort_by(f64::total_cmp);
            self.timings.borrow_mut().push(PhaseTiming {
                phase,
                median_ms: median(&ms),
                min_ms: ms[0],
                max_ms: ms[ms.len() - 1],
                elements,
            });
        }
        Ok(())
    }
}

/// Median of sorted, non-empty samples.
fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// What a run wrote and measured.
#[derive(Debug)]
pub struct RunReport {
    /// The kernel.
    pub kernel: &'static KernelInfo,
    /// Tensors written.
    pub written: Vec<String>,
    /// Timings (empty without a repeat count).
    pub timings: Vec<PhaseTiming>,
}

/// Finds a kernel by name.
pub fn find(name: &str) -> Result<&'static KernelInfo, RunnerError> {
    kernels().into_iter().find(|k| k.name == name).ok_or_else(|| RunnerError::UnknownKernel {
        name: name.to_string(),
        available: kernels().iter().map(|k| k.name).collect::<Vec<_>>().join(", "),
    })
}

/// Runs `kernel` on `input` and returns its outputs (for tests and embedding).
pub fn run_on(
    ctx: &Context,
    kernel: &'static KernelInfo,
    input: &TensorFile,
    backward: bool,
    repeat: usize,
) -> Result<(Outputs, Vec<PhaseTiming>), RunnerError> {
    if backward && kernel.grads.is_empty() {
        return Err(RunnerError::BadParam {
            name: "--backward".into(),
            reason: format!("{} has no adjoint", kernel.name),
        });
    }
    let session =
        Session { ctx, input, backward, repeat, sizes: RefCell::new(Sizes::new()), timings: RefCell::new(Vec::new()) };
    let outputs = (kernel.run)(&session)?;
    Ok((outputs, session.timings.into_inner()))
}

/// Reads `input`, runs the kernel, writes `output` (atomically; nothing on failure).
pub fn run_files(
    ctx: &Context,
    name: &str,
    input: &Path,
    output: &Path,
    backward: bool,
    repeat: usize,
) -> Result<RunReport, RunnerError> {
    let kernel = find(name)?;
    let file = TensorFile::read(input)?;
    let (outputs, timings) = run_on(ctx, kernel, &file, backward, repeat)?;
    let metadata = [
        ("kernel".to_string(), kernel.name.to_string()),
        ("device".to_string(), ctx.caps().device_name.clone()),
        ("backward".to_string(), backward.to_string()),
    ]
    .into();
    outputs.write(output, metadata)?;
    Ok(RunReport { kernel, written: outputs.names().iter().map(|s| s.to_string()).collect(), timings })
}

/// The `kernel list` text.
pub fn list_text() -> String {
    let mut out = String::new();
    let line = |t: &TensorInfo| format!("      {:<14} {:<8} {}\n", t.name, t.dtype, shape_text(t.dims));
    for k in kernels() {
        out += &format!("{} — {}\n", k.name, k.about);
        if !k.params.is_empty() {
            out += "    parameters (metadata):\n";
            for (name, what) in k.params {
                out += &format!("      {name:<14} {what}\n");
            }
        }
        let sections = [
            ("inputs", k.inputs),
            ("outputs", k.outputs),
            ("with --backward, upstream", k.upstream),
            ("with --backward, gradients", k.grads),
        ];
        for (title, list) in sections.into_iter().filter(|(_, list)| !list.is_empty()) {
            out += &format!("    {title}:\n");
            out += &list.iter().map(line).collect::<String>();
        }
        if k.grads.is_empty() {
            out += "    (no adjoint)\n";
        }
        out += "\n";
    }
    out
}
