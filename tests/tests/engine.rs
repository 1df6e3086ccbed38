//! The engine's machinery: device choice, interface checks against SPIR-V, deferred
//! destruction, noise-filled buffers, uploads and readbacks, timestamp scopes and the profiler,
//! and embedding in a host that owns its device.

use engine::kernel::check_declaration;
use engine::kernels::copy::CopyParams;
use engine::kernels::fill::{Fill, FillParams};
use engine::kernels::scan::{exclusive_scan_cpu, ExclusiveScan};
use engine::{include_spirv, Access, BindingDecl, Buffer, Context, ContextOptions, Error, KernelDecl, MemoryKind};
use texavatars_tests::{gpu, test_options, Rng};

#[path = "../../engine/examples/embed_in_host.rs"]
mod embed_in_host;

fn kernel_problem(result: engine::Result<[u32; 3]>) -> String {
    match result {
        Err(Error::Kernel { kernel, problem }) => format!("{kernel}: {problem}"),
        other => panic!("expected a kernel interface error, got {other:?}"),
    }
}

const DST_WRITE: BindingDecl = BindingDecl { name: "Dst", access: Access::Write };

#[test]
fn the_real_declarations_match_their_spirv() {
    assert_eq!(check_declaration::<FillParams>(&engine::kernels::fill::FILL).unwrap(), [256, 1, 1]);
    check_declaration::<FillParams>(&engine::kernels::fill::FILL_INDIRECT).unwrap();
    check_declaration::<CopyParams>(&engine::kernels::copy::COPY).unwrap();
}

#[test]
fn a_binding_missing_from_the_shader_is_named() {
    static DECL: KernelDecl = KernelDecl {
        name: "fill",
        spirv: include_spirv!("fill"),
        bindings: &[DST_WRITE, BindingDecl { name: "Weights", access: Access::Read }],
    };
    let problem = kernel_problem(check_declaration::<FillParams>(&DECL));
    assert!(problem.contains("\"Weights\"") && problem.contains("not in the shader"), "{problem}");
}

#[test]
fn a_shader_binding_missing_from_rust_is_named() {
    static DECL: KernelDecl =
        KernelDecl { name: "fill_indirect", spirv: include_spirv!("fill_indirect"), bindings: &[DST_WRITE] };
    let problem = kernel_problem(check_declaration::<FillParams>(&DECL));
    assert!(problem.contains("\"Count\"") && problem.contains("not declared in Rust"), "{problem}");
}

#[test]
fn a_wrong_access_is_named() {
    static DECL: KernelDecl = KernelDecl {
        name: "fill",
        spirv: include_spirv!("fill"),
        bindings: &[BindingDecl { name: "Dst", access: Access::Read }],
    };
    let problem = kernel_problem(check_declaration::<FillParams>(&DECL));
    assert!(problem.contains("\"Dst\"") && problem.contains("readonly"), "{problem}");
}

#[test]
fn a_texel_buffer_declared_writable_is_named() {
    use engine::kernels::nn::gemm::{GemmParams, NN_GEMM_CONV_FETCH};
    let real = &NN_GEMM_CONV_FETCH[0];
    let mut bindings = real.bindings.to_vec();
    bindings[0].access = Access::ReadWrite;
    let decl = KernelDecl { name: real.name, spirv: real.spirv, bindings: Vec::leak(bindings) };
    let problem = kernel_problem(engine::kernel::check_specialized_declaration::<GemmParams, _>(
        &decl,
        &engine::kernels::nn::gemm::ConvSpec { sg: 8, wg: 64, tm: 4, tn: 8, gx: 4, gy: 16, ns_blocks: 1, cb: 8 },
    ));
    assert!(problem.contains("\"In\"") && problem.contains("uniform texel buffer"), "{problem}");
}

#[test]
#[should_panic(expected = "bind it with bind_texels()")]
fn a_texel_binding_bound_as_storage_panics() {
    use engine::kernels::nn::gemm::{ConvSpec, GemmParams, NN_GEMM_CONV_FETCH};
    let gpu = gpu();
    let spec = ConvSpec {
        sg: gpu.caps().subgroup_size,
        wg: 4 * gpu.caps().subgroup_size,
        tm: 4,
        tn: 8,
        gx: 4,
        gy: gpu.caps().subgroup_size,
        ns_blocks: 1,
        cb: 8,
    };
    let kernel = engine::Kernel::<GemmParams>::specialized(&gpu, NN_GEMM_CONV_FETCH[0], &spec).unwrap();
    let buffer = Buffer::<f32>::new(&gpu, 64, MemoryKind::DeviceLocal, "texels").unwrap();
    let _ = gpu.run(|rec| {
        let binds = ["In", "InAct", "Packed", "Params", "Out"].map(|name| engine::bind(name, &buffer));
        rec.dispatch_grid(&kernel, &binds, &GemmParams::default(), [1, 1, 1]);
    });
}

#[test]
fn texel_ranges_fit_when_aligned_and_within_the_device_limit() {
    use engine::{texels_fit, TexelFormat};
    let gpu = gpu();
    let caps = gpu.caps();
    let buffer = Buffer::<f32>::new(&gpu, 4096, MemoryKind::DeviceLocal, "texels").unwrap();
    assert!(texels_fit(&gpu, buffer.whole(), TexelFormat::F32x4));
    let aligned = (caps.texel_buffer_offset_alignment as usize).div_ceil(4);
    assert!(texels_fit(&gpu, buffer.range(aligned, 16), TexelFormat::F32));
    if caps.texel_buffer_offset_alignment > 4 {
        assert!(!texels_fit(&gpu, buffer.range(1, 16), TexelFormat::F32));
    }
    if caps.max_texel_buffer_elements < 4096 {
        assert!(!texels_fit(&gpu, buffer.whole(), TexelFormat::F32));
    }
}

#[test]
fn mismatched_push_constants_are_named() {
    static DECL: KernelDecl = KernelDecl { name: "fill", spirv: include_spirv!("fill"), bindings: &[DST_WRITE] };
    let problem = kernel_problem(check_declaration::<CopyParams>(&DECL));
    assert!(problem.contains("src_offset") && problem.contains("offset"), "{problem}");
    let problem = kernel_problem(check_declaration::<()>(&DECL));
    assert!(problem.contains("push constants"), "{problem}");
}

#[test]
fn corrupt_and_truncated_spirv_are_refused_with_the_kernel_name() {
    static GARBAGE: KernelDecl = KernelDecl { name: "garbage", spirv: b"this is not SPIR-V at all", bindings: &[] };
    let problem = kernel_problem(check_declaration::<()>(&GARBAGE));
    assert!(problem.starts_with("garbage: corrupt SPIR-V"), "{problem}");
    let full = include_spirv!("fill");
    let bytes = full[..64].to_vec();
    let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    let decl: &'static KernelDecl =
        Box::leak(Box::new(KernelDecl { name: "truncated", spirv: leaked, bindings: &[DST_WRITE] }));
    let problem = kernel_problem(check_declaration::<FillParams>(decl));
    assert!(problem.starts_with("truncated: corrupt SPIR-V"), "{problem}");
}

#[test]
fn pipeline_creation_runs_the_same_check() {
    static DECL: KernelDecl = KernelDecl { name: "fill", spirv: include_spirv!("fill"), bindings: &[] };
    let gpu = gpu();
    let err = engine::Kernel::<FillParams>::new(&gpu, &DECL).unwrap_err();
    assert!(err.to_string().contains("\"Dst\""), "{err}");
}

#[test]
fn an_unknown_device_name_is_an_error_listing_the_devices() {
    let options = ContextOptions { device_name: Some("no such gpu 9000".into()), ..test_options() };
    let err = Context::new(options).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, Error::NoDevice(_)) && text.contains("no such gpu 9000") && text.contains("matches none of"),
        "{text}"
    );
}

#[test]
fn capabilities_are_reported() {
    let gpu = gpu();
    let caps = gpu.caps();
    assert!(!caps.device_name.is_empty());
    assert!(caps.subgroup_size >= 1 && caps.timestamp_valid_bits > 0 && caps.timestamp_period_ns > 0.0);
    assert!(caps.max_workgroup_count[0] >= 65_535);
}

#[test]
fn new_buffers_are_noise_not_zeros() {
    let gpu = gpu();
    for kind in [MemoryKind::DeviceLocal, MemoryKind::Upload, MemoryKind::Readback] {
        let buffer = Buffer::<u32>::new(&gpu, 4096, kind, "noisy").unwrap();
        let words = gpu.download(&buffer).unwrap();
        let zeros = words.iter().filter(|&&w| w == 0).count();
        assert!(zeros < 64, "{kind:?}: {zeros} of 4096 words are zero");
    }
}

#[test]
fn uploads_and_downloads_round_trip_for_every_kind_and_type() {
    let gpu = gpu();
    let data: Vec<f32> = (0..1001).map(|i| i as f32 * 0.5 - 17.25).collect();
    for kind in [MemoryKind::DeviceLocal, MemoryKind::Upload, MemoryKind::Readback] {
        let buffer = Buffer::from_slice(&gpu, &data, kind, "floats").unwrap();
        assert_eq!(gpu.download(&buffer).unwrap(), data, "{kind:?}");
        let words = buffer.cast::<u32>();
        assert_eq!(words.len(), 1001);
        assert_eq!(gpu.download(&words).unwrap()[3], data[3].to_bits());
    }
    let empty = Buffer::<u32>::from_slice(&gpu, &[], MemoryKind::DeviceLocal, "empty").unwrap();
    assert!(gpu.download(&empty).unwrap().is_empty());
}

#[test]
#[should_panic(expected = "overflows")]
fn writing_past_a_buffer_is_a_caller_bug_with_a_message() {
    let gpu = gpu();
    let buffer = Buffer::<u32>::new(&gpu, 4, MemoryKind::Upload, "small").unwrap();
    buffer.write(2, &[1, 2, 3]);
}

#[test]
fn dropping_a_buffer_in_flight_defers_its_destruction() {
    let gpu = gpu();
    let scan = ExclusiveScan::new(&gpu).unwrap();
    let n = 3_000_000;
    let data = Rng::new(1).words(n);
    let src = Buffer::from_slice(&gpu, &data, MemoryKind::DeviceLocal, "in flight").unwrap();
    let dst = Buffer::<u32>::new(&gpu, n, MemoryKind::DeviceLocal, "dst").unwrap();
    let scratch = Buffer::<u32>::new(&gpu, scan.scratch_requirements(n), MemoryKind::DeviceLocal, "scratch").unwrap();
    let mut rec = gpu.recorder().unwrap();
    scan.record(&mut rec, &src, &dst, n, None, &scratch);
    let readback = rec.download(&dst).unwrap();
    let submission = gpu.submit(rec).unwrap();
    // The GPU still reads these; destroying them now would be reported by the validation layer
    // (VUID-vkDestroyBuffer-buffer-00922) when the guard drops.
    drop(src);
    drop(scratch);
    drop(dst);
    assert_eq!(gpu.in_flight_count(), 1);
    submission.wait().unwrap();
    assert_eq!(gpu.in_flight_count(), 0);
    assert_eq!(readback.read(), exclusive_scan_cpu(&data).0);
}

#[test]
fn timestamp_scopes_feed_the_profiler_and_the_trace() {
    let gpu = gpu();
    let fill = Fill::new(&gpu).unwrap();
    let buffer = Buffer::<u32>::new(&gpu, 1 << 20, MemoryKind::DeviceLocal, "profiled").unwrap();
    for _ in 0..3 {
        let mut rec = gpu.recorder().unwrap();
        rec.scope("iteration", |rec| {
            rec.scope("fill a", |rec| fill.record(rec, &buffer, 0, 1 << 20, 1));
            rec.scope("fill \"b\"", |rec| fill.record(rec, &buffer, 0, 1 << 19, 2));
        });
        let scopes = gpu.submit(rec).unwrap().wait().unwrap();
        assert_eq!(scopes.len(), 3);
        let outer = &scopes[0];
        assert_eq!((outer.label.as_ref(), outer.depth), ("iteration", 0));
        for inner in &scopes[1..] {
            assert_eq!(inner.depth, 1);
            assert!(
                inner.start_ns >= outer.start_ns && inner.end_ns <= outer.end_ns,
                "nested scope outside its parent"
            );
        }
    }
    let profiler = gpu.profiler();
    let fill_a = profiler.stats_for("fill a").expect("fill a recorded");
    assert_eq!(fill_a.count, 3);
    assert!(fill_a.min_ns > 0.0 && fill_a.min_ns <= fill_a.mean_ns && fill_a.mean_ns <= fill_a.max_ns);
    let table = profiler.table();
    assert!(table.contains("iteration") && table.contains("fill \"b\""), "{table}");
    let trace: serde_json::Value = serde_json::from_str(&profiler.chrome_trace_json()).expect("trace is JSON");
    assert_eq!(trace["traceEvents"].as_array().map(Vec::len), Some(9));
}

#[test]
#[should_panic(expected = "left open")]
fn an_unclosed_scope_is_a_caller_bug() {
    let gpu = gpu();
    let mut rec = gpu.recorder().unwrap();
    rec.begin_scope("never closed");
    let _ = gpu.submit(rec);
}

#[test]
fn recorders_reuse_their_frames() {
    let gpu = gpu();
    let fill = Fill::new(&gpu).unwrap();
    let buffer = Buffer::<u32>::new(&gpu, 300, MemoryKind::DeviceLocal, "reused").unwrap();
    for i in 0..50u32 {
        let mut rec = gpu.recorder().unwrap();
        fill.record(&mut rec, &buffer, 0, 300, i);
        gpu.submit(rec).unwrap().wait().unwrap();
    }
    assert!(gpu.download(&buffer).unwrap().iter().all(|&v| v == 49));
}

#[test]
fn the_embedding_example_scans_in_a_host_owned_command_buffer() {
    let data: Vec<u32> = (0..70_001u32).map(|i| i.wrapping_mul(2_654_435_761) >> 20).collect();
    let result = embed_in_host::run(&data).expect("embedding example");
    assert_eq!(result, exclusive_scan_cpu(&data).0);
}

/// `scripts/test.sh` reruns the kernel suites with llvmpipe's vector width set so lavapipe runs
/// subgroups of 4, 16, 32 and 64 lanes; this proves the setting reached the device.
#[test]
fn the_subgroup_size_follows_llvmpipe_vector_width() {
    let gpu = gpu();
    let Ok(width) = std::env::var("LP_NATIVE_VECTOR_WIDTH") else { return };
    if !gpu.caps().device_name.contains("llvmpipe") {
        return;
    }
    let width: u32 = width.parse().expect("LP_NATIVE_VECTOR_WIDTH is a number of bits");
    assert_eq!(
        gpu.caps().subgroup_size,
        width / 32,
        "llvmpipe should run {width}-bit vectors as {}-lane subgroups",
        width / 32
    );
}

/// The synthetic head's generator (the data crate, which cannot depend on the engine) draws
/// the engine's SplitMix64 stream, so a seed means the same numbers on both sides.
#[test]
fn the_data_crates_generator_is_the_engines_splitmix64() {
    for seed in [0u64, 7, 0xC0FFEE, u64::MAX] {
        let mut ours = data::synth::noise::Rng::new(seed);
        let mut engine = engine::SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15);
        for _ in 0..64 {
            assert_eq!(ours.next_u64(), engine.next_u64(), "seed {seed}");
        }
        assert_eq!(ours.unit().to_bits(), engine.f32().to_bits(), "seed {seed}");
    }
}

#[test]
fn a_profile_override_decides_every_per_device_choice() {
    for profile in [engine::DeviceProfile::Cpu, engine::DeviceProfile::Gpu] {
        let options = ContextOptions { device_profile: Some(profile), ..test_options() };
        let ctx = Context::new(options).unwrap();
        assert_eq!(ctx.caps().profile(), profile);
        assert_eq!(ctx.caps().load_path(), profile.load_path());
        let tile_write = engine::kernels::radix_sort::TileWrite::for_device(ctx.caps());
        let expected = match profile {
            engine::DeviceProfile::Cpu => engine::kernels::radix_sort::TileWrite::Direct,
            engine::DeviceProfile::Gpu => engine::kernels::radix_sort::TileWrite::Reorder,
        };
        assert_eq!(tile_write, expected);
    }
    let unset = Context::new(ContextOptions { device_profile: None, ..test_options() }).unwrap();
    assert_eq!(unset.caps().profile(), engine::DeviceProfile::of(unset.caps().device_type));
}
