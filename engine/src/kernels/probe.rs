//! Device probes for benchmarks: a float32 FMA throughput kernel whose measured rate is the
//! ceiling against which compute-bound kernels (the decoder layers) report their GFLOP/s.
//!
//! [`FmaPeak::record`] dispatches `invocations` invocations (256 per workgroup), each running
//! `rounds` rounds of [`FmaPeak::FLOP_PER_ROUND`] floating-point operations on registers only,
//! and writes one float per invocation to `sink` (so the work is not optimized away; the values
//! are meaningless). A CPU driver such as lavapipe has no published peak, so the benchmarks
//! measure this one in the same run instead.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};

pub use crate::kernels::generated::{FmaPeakParams, PROBE_FMA_PEAK as FMA_PEAK};

/// The FMA throughput kernel.
#[derive(Debug, Clone)]
pub struct FmaPeak {
    kernel: Kernel<FmaPeakParams>,
}

impl FmaPeak {
    /// FLOP per invocation and round: 8 independent vec4 FMAs, 2 FLOP per lane.
    pub const FLOP_PER_ROUND: u64 = 8 * 4 * 2;

    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &FMA_PEAK)? })
    }

    /// Records the probe over `sink.len()` invocations; returns the FLOP it performs.
    pub fn record(&self, rec: &mut Recorder, sink: &Buffer<f32>, rounds: u32) -> u64 {
        let invocations = sink.len();
        if invocations == 0 || rounds == 0 {
            return 0;
        }
        let params =
            FmaPeakParams { n: as_u32(invocations, "probe invocations"), rounds, scale: 0.999_9, offset: 1e-4 };
        rec.dispatch(
            &self.kernel,
            &[bind("Sink", sink)],
            &params,
            groups_for(invocations, ELEMENTWISE_WORKGROUP as usize),
        );
        invocations as u64 * u64::from(rounds) * Self::FLOP_PER_ROUND
    }
}
