//! Test support: a context on lavapipe (or `TEXAVATARS_DEVICE`) with the Khronos validation layer,
//! synchronization validation and noise-filled buffers, whose guard fails the test on any
//! validation warning or error — including those reported while the device is destroyed.
//!
//! `TEXAVATARS_GPU_AV=1` adds GPU-assisted validation (out-of-bounds shader accesses).
//!
//! Also what the kernel suites share around the kernel under test: device-local buffers, one
//! recorded run read back, deterministic data and the reference vectors.

use std::ops::Deref;

use engine::{Buffer, Context, ContextOptions, MemoryKind, Recorder, ValidationLog, ValidationMessage};

pub mod splat;

/// A validated context; dropping it panics if the layer reported anything.
pub struct Gpu {
    ctx: Option<Context>,
    log: ValidationLog,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("ctx", &self.ctx).finish()
    }
}

/// Options every test context uses.
pub fn test_options() -> ContextOptions {
    ContextOptions {
        validation: true,
        synchronization_validation: true,
        gpu_assisted_validation: std::env::var("TEXAVATARS_GPU_AV").is_ok_and(|v| v == "1"),
        echo_validation: false,
        noise_fill: true,
        device_name: std::env::var("TEXAVATARS_DEVICE").ok(),
        device_profile: engine::DeviceProfile::override_from_env()
            .unwrap_or_else(|e| panic!("cannot create a test context: {e}")),
        fault: engine::FaultPlan::default(),
        fence_timeout: None,
    }
}

/// A validated test context (panics with the engine's message if none can be made).
pub fn gpu() -> Gpu {
    gpu_with(test_options())
}

/// A validated test context made with `options` (e.g. [`test_options`] with a fault plan).
pub fn gpu_with(options: ContextOptions) -> Gpu {
    let ctx = Context::new(options).unwrap_or_else(|e| panic!("cannot create a test context: {e}"));
    let log = ctx.validation_log();
    Gpu { ctx: Some(ctx), log }
}

/// A validated test context and a kernel made on it by `new` (e.g. `Fill::new`); bound as
/// `let (gpu, kernel)`, the kernel is dropped before the context checks the layer's messages.
pub fn gpu_and<K, E: std::fmt::Debug>(new: impl FnOnce(&Context) -> Result<K, E>) -> (Gpu, K) {
    let gpu = gpu();
    let kernel = new(&gpu).unwrap();
    (gpu, kernel)
}

impl Gpu {
    /// Drains messages so far (for canary tests that expect some).
    pub fn take_messages(&self) -> Vec<ValidationMessage> {
        self.log.take()
    }
}

impl Deref for Gpu {
    type Target = Context;
    fn deref(&self) -> &Context {
        self.ctx.as_ref().expect("context alive until drop")
    }
}

impl Drop for Gpu {
    fn drop(&mut self) {
        drop(self.ctx.take());
        let messages = self.log.take();
        if !messages.is_empty() && !std::thread::panicking() {
            let text: Vec<String> = messages.iter().map(ToString::to_string).collect();
            panic!("{} validation message(s):\n{}", messages.len(), text.join("\n"));
        }
    }
}

/// Deterministic test data (the project's SplitMix64).
#[derive(Debug, Clone)]
pub struct Rng(engine::SplitMix64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(engine::SplitMix64::new(seed))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        self.0.next_u32()
    }

    /// One value uniform in `[0, 1)` (24-bit mantissa).
    pub fn unit(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 / (1 << 24) as f32
    }

    /// `n` values uniform in `[-scale, scale)` (24-bit mantissas).
    pub fn noise(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| (self.unit() * 2.0 - 1.0) * scale).collect()
    }

    /// `n` random words.
    pub fn words(&mut self, n: usize) -> Vec<u32> {
        (0..n).map(|_| self.next_u32()).collect()
    }
}

/// Raw bytes of `tests/reference/<name>.safetensors` (copied from the shared reference set so a
/// clone outside this workplace still has them).
pub fn reference_bytes(name: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("reference").join(format!("{name}.safetensors"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// A reference file (`tests/reference/<name>.safetensors`), read once, its tensors by name.
#[derive(Debug)]
pub struct Reference {
    bytes: Vec<u8>,
}

impl Reference {
    /// Reads `tests/reference/<name>.safetensors` (panics naming it if it cannot be read).
    pub fn open(name: &str) -> Self {
        Self { bytes: reference_bytes(name) }
    }

    /// The file's bytes, for its metadata.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The parsed file, for tensors that are not float32.
    pub fn tensors(&self) -> safetensors::SafeTensors<'_> {
        safetensors::SafeTensors::deserialize(&self.bytes).unwrap_or_else(|e| panic!("parsing a reference file: {e}"))
    }

    /// A float32 tensor's elements (row-major) and shape.
    pub fn f32_shaped(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        reference_f32(&self.tensors(), name)
    }

    /// A float32 tensor's elements (row-major).
    pub fn f32(&self, name: &str) -> Vec<f32> {
        self.f32_shaped(name).0
    }
}

/// A float32 tensor of a reference file: elements (row-major) and shape.
pub fn reference_f32(file: &safetensors::SafeTensors<'_>, name: &str) -> (Vec<f32>, Vec<usize>) {
    let view = file.tensor(name).unwrap_or_else(|e| panic!("reference tensor {name}: {e}"));
    assert_eq!(view.dtype(), safetensors::Dtype::F32, "{name} is not float32");
    (decode(view.data()), view.shape().to_vec())
}

/// Decodes little-endian 4-byte elements of a tensor's data.
pub fn decode<T: bytemuck::Pod>(bytes: &[u8]) -> Vec<T> {
    bytes.chunks_exact(size_of::<T>()).map(bytemuck::pod_read_unaligned).collect()
}

/// `|got − want| ≤ atol + rtol·|want|` element-wise (the reference README's tolerance form);
/// panics naming the worst element. NaN counts as the worst possible excess.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut worst = (0.0f32, 0usize);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let excess = (g - w).abs() - (atol + rtol * w.abs());
        let excess = if excess.is_nan() { f32::INFINITY } else { excess };
        if excess > worst.0 {
            worst = (excess, i);
        }
    }
    assert!(
        worst.0 <= 0.0,
        "{what}: element {} is {} but the reference is {} (tolerance {atol} + {rtol}·|ref|)",
        worst.1,
        got[worst.1],
        want[worst.1]
    );
}

/// `‖got − want‖₂ ≤ tol·‖want‖₂` (the reference README's whole-tensor criterion where atomic
/// ordering or a compositing cut-off makes single elements differ); the message names the
/// worst element.
pub fn assert_rel_l2(what: &str, got: &[f32], want: &[f32], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (mut err, mut norm, mut worst) = (0.0f64, 0.0f64, (0.0f64, 0usize));
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let d = f64::from(g) - f64::from(w);
        let d = if d.is_nan() { f64::INFINITY } else { d };
        err += d * d;
        norm += f64::from(w) * f64::from(w);
        if d.abs() > worst.0 {
            worst = (d.abs(), i);
        }
    }
    let rel = err.sqrt() / norm.sqrt().max(f64::MIN_POSITIVE);
    assert!(
        rel <= tol,
        "{what}: relative L2 error {rel:.3e} > {tol:.0e}; worst element {} is {} vs {}",
        worst.1,
        got[worst.1],
        want[worst.1]
    );
}

/// The central difference of `f` at `x` along element `i`: `(f(x + h·eᵢ) − f(x − h·eᵢ)) / 2h`.
pub fn central_difference<X: Clone + std::ops::IndexMut<usize, Output = f64>>(
    x: &X,
    i: usize,
    h: f64,
    f: impl Fn(&X) -> f64,
) -> f64 {
    let (mut plus, mut minus) = (x.clone(), x.clone());
    plus[i] += h;
    minus[i] -= h;
    (f(&plus) - f(&minus)) / (2.0 * h)
}

/// Asserts that an `analytic` derivative matches its central difference `fd`:
/// `|fd − analytic| ≤ rtol·(1 + |fd|)`.
#[track_caller]
pub fn assert_derivative(what: impl std::fmt::Display, analytic: f64, fd: f64, rtol: f64) {
    assert!((fd - analytic).abs() <= rtol * (1.0 + fd.abs()), "{what}: analytic {analytic} vs central difference {fd}");
}

/// Widens float32 values for the float64 CPU references.
pub fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&a| f64::from(a)).collect()
}

/// Rounds float64 reference values to float32.
pub fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&a| a as f32).collect()
}

/// A device-local buffer holding `data`.
pub fn upload<T: bytemuck::Pod>(ctx: &Context, data: &[T], name: &str) -> Buffer<T> {
    Buffer::from_slice(ctx, data, MemoryKind::DeviceLocal, name).unwrap_or_else(|e| panic!("buffer {name}: {e}"))
}

/// A device-local buffer of `len` elements, noise-filled (the test contexts' option) so a kernel
/// that leaves an element unwritten shows it.
pub fn alloc<T: bytemuck::Pod>(ctx: &Context, len: usize, name: &str) -> Buffer<T> {
    Buffer::new(ctx, len, MemoryKind::DeviceLocal, name).unwrap_or_else(|e| panic!("buffer {name}: {e}"))
}

/// A device-local buffer of `len` elements whose first ones are `data` (the rest noise).
pub fn alloc_holding<T: bytemuck::Pod>(ctx: &Context, len: usize, data: &[T], name: &str) -> Buffer<T> {
    let buffer = alloc(ctx, len, name);
    ctx.upload(&buffer, 0, data).unwrap_or_else(|e| panic!("uploading {name}: {e}"));
    buffer
}

/// Records `body`, then the copies of `outputs` back; submits, waits and returns their contents.
pub fn record_and_read<T: bytemuck::Pod, const N: usize>(
    ctx: &Context,
    outputs: [&Buffer<T>; N],
    body: impl FnOnce(&mut Recorder),
) -> [Vec<T>; N] {
    let mut rec = ctx.recorder().unwrap();
    body(&mut rec);
    let reads = outputs.map(|b| rec.download(b).unwrap());
    ctx.submit(rec).unwrap().wait().unwrap();
    reads.map(|r| r.read())
}

/// Records `body` on a fresh context without submitting it: the caller-bug tests, whose record
/// call is to panic before anything runs.
pub fn record_unsubmitted(body: impl FnOnce(&Gpu, &mut Recorder)) {
    let gpu = gpu();
    let mut rec = gpu.recorder().unwrap();
    body(&gpu, &mut rec);
}
