//! Decoder benchmarks: forward and backward of every layer of the paper-size decoders
//! (Exp2Code, D_g and D_a at R = 512; `ModelConfig::tiny()` in smoke mode) and of each whole
//! stack, from the per-layer GPU timestamp scopes of `Stack::record_forward/backward`.
//!
//! FLOP counts: forward `2·MACs`, `MACs = Cout·OH·OW·Cin·taps` (taps 9 for the 3×3 conv,
//! 4 for the stride-2 4×4 transposed conv, whose outputs each see one stride phase, 1 for
//! linear); backward `4·MACs` (input adjoint + weight gradient; the bias, weight-norm and
//! LeakyReLU terms are lower order and not counted).
//!
//! GFLOP/s are also given as a fraction of the device's FP32 FMA rate measured in the same run
//! by the probe kernel ([`engine::kernels::probe`]): once at the start, and in full mode again
//! just before and just after each stack, whose fractions use the mean of those two (a shared
//! machine's load moves the probe and the kernels alike).
//!
//! The batch-1 linear layer (Exp2Code) is a matrix–vector product, bound by memory, not FMAs:
//! it is also reported in GB/s of weight traffic (forward: the norm pass and the product each
//! read `v`; backward: 8 weight-sized streams — the outer-product gradient written, read and
//! re-written by the weight-norm gradient with `v`, read again with `v` to write `d_v`, and `v`
//! read by the input adjoint) against the copy kernel's bandwidth measured in the same run.
//!
//! `cargo bench -p texavatars-benches --bench nn` → `target/bench/nn.json`
//! (`NN_BENCH_ONLY=geometry,appearance` measures only the named stacks).

use std::collections::BTreeMap;

use avatar::presets::{ModelConfig, TexAvatarsStacks};
use engine::kernels::nn::stack::{Stack, StackSpec};
use engine::kernels::nn::LayerKind;
use engine::{Context, SplitMix64};
use serde_json::json;
use texavatars_benches::{
    device_json, full_run, measured_copy_bandwidth, measured_fma_peak_gflops, write_report, Stats,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    // NN_BENCH_REPS overrides the timed repetitions (one untimed warm-up precedes them in
    // full mode): a CPU driver spends seconds per repetition at R = 512.
    let reps = std::env::var("NN_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(if full { 3 } else { 1 });
    let warmup = usize::from(full);
    // NN_BENCH_R picks the texel side of a full run (512, the paper's, by default).
    let r = std::env::var("NN_BENCH_R").ok().and_then(|v| v.parse().ok()).unwrap_or(512);
    let cfg = if full { ModelConfig::paper(r) } else { ModelConfig::tiny() };
    let peak = measured_fma_peak_gflops(&ctx)?;
    let copy_bandwidth = measured_copy_bandwidth(&ctx, if full { 1 << 24 } else { 1 << 16 })?;
    println!(
        "device: {}; R = {}; measured FP32 FMA peak {peak:.1} GFLOP/s (probe, this run), copy {copy_bandwidth:.1} GB/s",
        ctx.caps().device_name,
        cfg.r
    );
    let mut results = Vec::new();
    let mut stack_peaks = Vec::new();
    let only = std::env::var("NN_BENCH_ONLY").ok();
    for (stack_name, spec) in [
        ("exp2code", StackSpec::exp2code(&cfg)),
        ("geometry", StackSpec::geometry_decoder(&cfg)),
        ("appearance", StackSpec::appearance_decoder(&cfg)),
    ]
    .into_iter()
    .filter(|(name, _)| only.as_deref().is_none_or(|o| o.split(',').any(|w| w == *name)))
    {
        let stack = Stack::new(&ctx, spec)?;
        stack.upload_params(&ctx, &stack.spec().initial_params(5))?;
        let mut rng = SplitMix64::new(2);
        for i in stack.spec().inputs() {
            let t = &stack.spec().tensors[i];
            ctx.upload(stack.tensor(&t.name), 0, &(0..t.len()).map(|_| rng.range(-1.0, 1.0)).collect::<Vec<_>>())?;
        }
        for o in stack.spec().outputs() {
            let t = &stack.spec().tensors[o];
            ctx.upload(stack.tensor_grad(&t.name), 0, &(0..t.len()).map(|_| rng.range(-1.0, 1.0)).collect::<Vec<_>>())?;
        }
        let mut samples: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        // Compile the pipelines (the first recording creates them) before the probe's bracket.
        if full {
            ctx.submit({
                let mut rec = ctx.recorder()?;
                stack.record_forward(&mut rec);
                stack.record_backward(&mut rec);
                rec
            })?
            .wait()?;
        }
        let peak_before = if full { measured_fma_peak_gflops(&ctx)? } else { peak };
        for rep in 0..warmup + reps {
            let mut rec = ctx.recorder()?;
            rec.scope("forward", |rec| stack.record_forward(rec));
            rec.scope("backward", |rec| stack.record_backward(rec));
            let scopes = ctx.submit(rec)?.wait()?;
            if rep >= warmup {
                for s in scopes {
                    samples.entry(s.label.to_string()).or_default().push(s.end_ns - s.start_ns);
                }
            }
        }
        let peak_after = if full { measured_fma_peak_gflops(&ctx)? } else { peak };
        let stack_peak = 0.5 * (peak_before + peak_after);
        println!("{stack_name:>10} probe {peak_before:.1} GFLOP/s before, {peak_after:.1} after");
        stack_peaks.push(json!({ "stack": stack_name, "before": peak_before, "after": peak_after }));
        let total_macs: usize = stack.spec().layers.iter().map(|l| l.shape.forward_macs()).sum();
        let mut report = |label: &str, what: &str, flops: f64, weight_bytes: Option<f64>| {
            let stats = Stats::of(&samples[label]);
            let gflops = flops / stats.median;
            let of_peak = gflops / stack_peak;
            let memory = weight_bytes.map(|bytes| {
                let gbps = bytes / stats.median;
                println!(
                    "{stack_name:>10} {label:<28} {what:<26} weights {gbps:>7.2} GB/s  {:>5.1}% of copy bandwidth",
                    100.0 * gbps / copy_bandwidth
                );
                json!({ "weight_bytes": bytes, "gb_per_s": gbps, "fraction_of_copy": gbps / copy_bandwidth })
            });
            println!(
                "{stack_name:>10} {label:<28} {what:<26} median {:>10.3} ms  min {:>10.3}  max {:>10.3}  {gflops:>7.2} GFLOP/s  {:>5.1}% of peak",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6,
                100.0 * of_peak
            );
            results.push(json!({ "stack": stack_name, "scope": label, "layer": what, "gpu_ms": stats.json(1e-6), "gflop": flops / 1e9, "gflop_per_s": gflops, "fraction_of_peak": of_peak, "peak_gflop_per_s": stack_peak, "memory": memory }));
        };
        for l in &stack.spec().layers {
            let s = l.shape;
            let what = format!("{:?} {}→{} {}²", s.kind, s.in_channels, s.out_channels, s.height)
                .replace("Conv3x3 { stride: ", "conv3x3/s")
                .replace(" }", "")
                .replace("ConvTranspose4x4", "convT4x4");
            let macs = s.forward_macs() as f64;
            let weight_bytes = 4.0 * s.weight_len() as f64;
            let streams = |n: f64| (s.kind == LayerKind::Linear).then_some(n * weight_bytes);
            report(&l.name, &what, 2.0 * macs, streams(2.0));
            report(&format!("{}.backward", l.name), &what, 4.0 * macs, streams(8.0));
        }
        report("forward", "whole stack", 2.0 * total_macs as f64, None);
        report("backward", "whole stack", 4.0 * total_macs as f64, None);
    }
    let report = json!({ "bench": "nn", "full_run": full, "r": cfg.r, "device": device_json(&ctx), "peak_gflop_per_s": peak, "copy_gb_per_s": copy_bandwidth, "peak": "measured in this run by the FP32 FMA probe (engine::kernels::probe); fractions against the mean of the probe just before and after each stack (full mode)", "stack_peaks": stack_peaks, "flops": "forward 2·Cout·OH·OW·Cin·taps, backward twice that", "kernels": results });
    let path = write_report(if full { "nn" } else { "nn-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}
