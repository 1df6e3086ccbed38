//! GPU FLAME skinning (`engine::kernels::flame`) against the float64 reference vectors
//! (`tests/reference/flame_lbs.safetensors`) and the float64 CPU LBS of `data::flame` on random
//! FLAME-structured models, at the reference README's float32 forward tolerance
//! `1e-5 + 1e-4·|ref|`; the θ = 0 identity path, run-to-run bit identity with a reused scratch,
//! and the table checks of `FlameRigBuffers::new`.
//!
//! 1-D tiling past 65,535 workgroups is out of reach here: that is 4.2 M vertices, whose
//! `pose_dirs` (432 bytes a vertex) exceed one binding on lavapipe (128 MiB); fill and copy
//! test the tiling.

use data::flame::{FlameFrame, FlameIdentity, FlameModel, FlameRig, JOINTS};
use engine::kernels::flame::{
    ExprLayout, FlameRigBuffers, FlameSkin, FlameTables, FEATURES_AT, SCRATCH_LEN, TRANSFORM_FLOATS,
};
use engine::{Buffer, Error, MemoryKind};
use safetensors::SafeTensors;
use std::path::Path;
use texavatars_tests::{assert_close, f32s, f64s, gpu, reference_bytes, Gpu, Rng};

const ATOL: f32 = 1e-5;
const RTOL: f32 = 1e-4;

fn tables_of(t: [&[f32]; 6]) -> FlameTables<'_> {
    let [base, expr_dirs, pose_dirs, weights, joint_base, joint_expr_dirs] = t;
    FlameTables { base, expr_dirs, pose_dirs, weights, joint_base, joint_expr_dirs }
}

fn tables(rig: &FlameRig) -> FlameTables<'_> {
    tables_of([&rig.base, &rig.expr_dirs, &rig.pose_dirs, &rig.weights, &rig.joint_base, &rig.joint_expr_dirs])
}

/// Records every packed frame into its own output, all through one scratch, in one submission;
/// returns the outputs and the scratch as the last frame left it.
fn skin_frames(gpu: &Gpu, kernel: &FlameSkin, rig: &FlameRigBuffers, frames: &[Vec<f32>]) -> (Vec<Vec<f32>>, Vec<f32>) {
    let scratch = Buffer::<f32>::new(gpu, SCRATCH_LEN, MemoryKind::DeviceLocal, "flame scratch").unwrap();
    let mut rec = gpu.recorder().unwrap();
    let mut keep = Vec::new();
    let mut readbacks = Vec::new();
    for packed in frames {
        let frame = Buffer::from_slice(gpu, packed, MemoryKind::DeviceLocal, "flame frame").unwrap();
        let out = Buffer::<f32>::new(gpu, 3 * rig.vertices(), MemoryKind::DeviceLocal, "flame vertices").unwrap();
        kernel.record(&mut rec, rig, &frame, &scratch, &out);
        readbacks.push(rec.download(&out).unwrap());
        keep.push((frame, out));
    }
    let scratch_back = rec.download(&scratch).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    (readbacks.iter().map(|r| r.read()).collect(), scratch_back.read())
}

fn skin(gpu: &Gpu, kernel: &FlameSkin, rig: &FlameRig, frame: &FlameFrame) -> (Vec<f32>, Vec<f32>) {
    let buffers = FlameRigBuffers::new(gpu, rig.vertices, rig.n_expr, tables(rig)).unwrap();
    assert_eq!(
        (buffers.vertices(), buffers.n_expr(), buffers.frame_len()),
        (rig.vertices, rig.n_expr, rig.frame_len())
    );
    let (mut outs, scratch) = skin_frames(gpu, kernel, &buffers, &[rig.pack_frame(frame).unwrap()]);
    (outs.remove(0), scratch)
}

/// `assert_close` at the README's tolerance; returns the worst `|got − want|` and the worst
/// `|got − want| / (ATOL + RTOL·|want|)` (≤ 1 passes), both in float64.
fn check(what: &str, got: &[f32], want: &[f64]) -> (f64, f64) {
    assert_close(what, got, &f32s(want), ATOL, RTOL);
    got.iter().zip(want).fold((0.0, 0.0), |(abs, frac), (&g, &w)| {
        let e = (f64::from(g) - w).abs();
        (f64::max(abs, e), f64::max(frac, e / (f64::from(ATOL) + f64::from(RTOL) * w.abs())))
    })
}

fn cpu_lbs(model: &FlameModel, id: &FlameIdentity, frame: &FlameFrame) -> Vec<f64> {
    model.lbs(&frame.with_identity(id)).unwrap().vertices.concat()
}

fn case_param(st: &SafeTensors<'_>, name: &str) -> Vec<f64> {
    let t = st.tensor(name).unwrap_or_else(|_| panic!("reference has no {name}"));
    assert_eq!(t.dtype(), safetensors::Dtype::F64, "{name}");
    texavatars_tests::decode::<f64>(t.data())
}

#[test]
fn skinning_matches_the_reference_vectors() {
    let bytes = reference_bytes("flame_lbs");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let model = FlameModel::from_safetensors(Path::new("tests/reference/flame_lbs.safetensors"), &bytes).unwrap();
    let offset: Vec<[f64; 3]> = case_param(&st, "static_offset").chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let gpu = gpu();
    let kernel = FlameSkin::new(&gpu).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for c in 0..4 {
        let p = |name: &str| case_param(&st, &format!("{name}_{c}"));
        let three = |name: &str| <[f64; 3]>::try_from(p(name)).unwrap();
        let frame = FlameFrame {
            expr: p("expr"),
            rotation: three("rotation"),
            neck: three("neck_pose"),
            jaw: three("jaw_pose"),
            eyes: p("eyes_pose").try_into().unwrap(),
            translation: three("translation"),
        };
        let rig = model.rig(&FlameIdentity { shape: p("shape"), static_offset: Some(offset.clone()) }).unwrap();
        let (got, _) = skin(&gpu, &kernel, &rig, &frame);
        let (abs, frac) = check(&format!("flame_lbs case {c}"), &got, &p("verts"));
        eprintln!("case {c}: worst |error| {abs:.3e}, {frac:.3} of the tolerance");
        worst = (worst.0.max(abs), worst.1.max(frac));
    }
    eprintln!("reference vectors: worst |error| {:.3e}, {:.3} of the tolerance", worst.0, worst.1);
}

fn uniform(rng: &mut Rng, n: usize, scale: f32) -> Vec<f64> {
    f64s(&rng.noise(n, scale))
}

fn positive(rng: &mut Rng) -> f64 {
    f64::from(rng.next_u32() >> 8) / f64::from(1u32 << 24) + 0.05
}

/// A random model with FLAME's structure and scales: a head-sized template, small blend shapes,
/// a joint regressor averaging a few vertices per joint, and convex skinning weights.
fn random_model(rng: &mut Rng, vertices: usize, n_shape: usize, n_expr: usize) -> FlameModel {
    let mut j_regressor = vec![0.0; JOINTS * vertices];
    if vertices > 0 {
        for row in j_regressor.chunks_exact_mut(vertices) {
            for _ in 0..6 {
                row[rng.next_u32() as usize % vertices] += positive(rng);
            }
            let sum: f64 = row.iter().sum();
            row.iter_mut().for_each(|w| *w /= sum);
        }
    }
    let mut weights = Vec::with_capacity(JOINTS * vertices);
    for _ in 0..vertices {
        // Most FLAME vertices follow one or two joints.
        let mut w: Vec<f64> =
            (0..JOINTS).map(|_| if rng.next_u32().is_multiple_of(3) { positive(rng) } else { 0.0 }).collect();
        w[rng.next_u32() as usize % JOINTS] += positive(rng);
        let sum: f64 = w.iter().sum();
        weights.extend(w.iter().map(|x| x / sum));
    }
    FlameModel {
        v_template: uniform(rng, 3 * vertices, 0.2).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        shapedirs: uniform(rng, 3 * vertices * (n_shape + n_expr), 4e-3),
        n_shape,
        n_expr,
        posedirs: uniform(rng, 36 * 3 * vertices, 4e-3),
        j_regressor,
        weights,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pose {
    Zero,
    Posed,
    /// Neck and right eye at rest; the root turned 5.5 rad and the jaw 8.5 rad, so that the
    /// shader's sin/cos of θ/2 meets all four quadrants of its reduction.
    Mixed,
}

fn with_angle(r: [f64; 3], theta: f64) -> [f64; 3] {
    let norm = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    r.map(|x| x * theta / norm)
}

fn random_frame(rng: &mut Rng, n_expr: usize, pose: Pose) -> FlameFrame {
    let expr = uniform(rng, n_expr, 2.0);
    let mut three = |scale| <[f64; 3]>::try_from(uniform(rng, 3, scale)).unwrap();
    // The global rotation reaches ~3.5 rad, past the first quarter turn of the shader's sin/cos.
    let [rotation, neck, jaw, left, right] = [2.0, 0.4, 0.4, 0.4, 0.4].map(&mut three);
    let translation = three(0.3);
    let rest = [0.0; 3];
    let (rotation, neck, jaw, left, right) = match pose {
        Pose::Zero => (rest, rest, rest, rest, rest),
        Pose::Posed => (rotation, neck, jaw, left, right),
        Pose::Mixed => (with_angle(rotation, 5.5), rest, with_angle(jaw, 8.5), left, rest),
    };
    let eyes = [left[0], left[1], left[2], right[0], right[1], right[2]];
    FlameFrame { expr, rotation, neck, jaw, eyes, translation }
}

/// A zero rotation must take the θ = 0 path: exact identity blocks and exact zero features
/// (an epsilon or a 0/0 axis would show here).
fn assert_identity_path(what: &str, scratch: &[f32]) {
    for k in 0..JOINTS {
        let r = &scratch[TRANSFORM_FLOATS * k..TRANSFORM_FLOATS * k + 9];
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(r.iter().zip(eye).all(|(&a, b)| a.to_bits() == f32::to_bits(b)), "{what}: R_{k} = {r:?}");
    }
    let features = &scratch[FEATURES_AT..SCRATCH_LEN];
    assert!(features.iter().all(|&f| f == 0.0), "{what}: pose features {features:?}");
}

#[test]
fn skinning_matches_the_float64_cpu_lbs_on_random_models() {
    let gpu = gpu();
    let kernel = FlameSkin::new(&gpu).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for vertices in [0usize, 1, 7, 65, 5023] {
        for n_expr in [0usize, 1, 50] {
            let mut rng = Rng::new((vertices * 100 + n_expr) as u64);
            let model = random_model(&mut rng, vertices, 4, n_expr);
            let shape = uniform(&mut rng, 4, 2.0);
            let offset: Vec<[f64; 3]> =
                uniform(&mut rng, 3 * vertices, 3e-3).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            for with_offset in [false, true] {
                let id = FlameIdentity { shape: shape.clone(), static_offset: with_offset.then(|| offset.clone()) };
                let rig = model.rig(&id).unwrap();
                for pose in [Pose::Zero, Pose::Posed, Pose::Mixed] {
                    let what = format!("V = {vertices}, E = {n_expr}, {pose:?}, static offset {with_offset}");
                    let frame = random_frame(&mut rng, n_expr, pose);
                    let (got, scratch) = skin(&gpu, &kernel, &rig, &frame);
                    assert_eq!(got.len(), 3 * vertices, "{what}");
                    if vertices == 0 {
                        // FlameModel::lbs panics on an empty model (chunks_exact(0) over posedirs).
                        continue;
                    }
                    let (abs, frac) = check(&what, &got, &cpu_lbs(&model, &id, &frame));
                    if pose == Pose::Zero {
                        assert_identity_path(&what, &scratch);
                    }
                    worst = (worst.0.max(abs), worst.1.max(frac));
                }
            }
        }
    }
    eprintln!("random models vs float64: worst |error| {:.3e}, {:.3} of the tolerance", worst.0, worst.1);
}

#[test]
fn a_large_rig_matches_the_cpu_lbs() {
    // 300,000 vertices: pose_dirs is 129.6 MB, just inside lavapipe's 128 MiB binding.
    let (vertices, n_expr) = (300_000, 2);
    let mut rng = Rng::new(7);
    let model = random_model(&mut rng, vertices, 2, n_expr);
    let id = FlameIdentity { shape: uniform(&mut rng, 2, 2.0), static_offset: None };
    let rig = model.rig(&id).unwrap();
    let frame = random_frame(&mut rng, n_expr, Pose::Posed);
    let gpu = gpu();
    let (got, _) = skin(&gpu, &FlameSkin::new(&gpu).unwrap(), &rig, &frame);
    let (abs, frac) = check("V = 300000", &got, &cpu_lbs(&model, &id, &frame));
    eprintln!("V = {vertices}: worst |error| {abs:.3e}, {frac:.3} of the tolerance");
}

#[test]
fn skinning_is_bit_identical_run_to_run_and_through_a_shared_scratch() {
    let mut rng = Rng::new(11);
    let model = random_model(&mut rng, 5023, 4, 50);
    let rig = model.rig(&FlameIdentity { shape: uniform(&mut rng, 4, 2.0), static_offset: None }).unwrap();
    let a = rig.pack_frame(&random_frame(&mut rng, 50, Pose::Posed)).unwrap();
    let b = rig.pack_frame(&random_frame(&mut rng, 50, Pose::Mixed)).unwrap();
    let gpu = gpu();
    let kernel = FlameSkin::new(&gpu).unwrap();
    let buffers = FlameRigBuffers::new(&gpu, rig.vertices, rig.n_expr, tables(&rig)).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    // Fresh (noise-filled) scratch and outputs each run.
    let first = skin_frames(&gpu, &kernel, &buffers, std::slice::from_ref(&a)).0.remove(0);
    let second = skin_frames(&gpu, &kernel, &buffers, std::slice::from_ref(&a)).0.remove(0);
    let alone_b = skin_frames(&gpu, &kernel, &buffers, std::slice::from_ref(&b)).0.remove(0);
    assert_eq!(bits(&first), bits(&second), "two runs of one frame differ");
    // A, B, A through one scratch in one submission: each frame must see only its own transforms.
    let chained = skin_frames(&gpu, &kernel, &buffers, &[a.clone(), b, a]).0;
    assert_eq!(bits(&chained[0]), bits(&first), "first of three frames");
    assert_eq!(bits(&chained[1]), bits(&alone_b), "second of three frames");
    assert_eq!(bits(&chained[2]), bits(&first), "third of three frames");
    assert_ne!(bits(&first), bits(&alone_b), "the two frames should pose differently");
}

/// The expression table as given (CPU drivers) and transposed on upload (GPUs) give the same
/// bits: the sums run in one order either way. Lavapipe picks the first; both run here.
#[test]
fn both_expression_layouts_give_the_same_bits() {
    let mut rng = Rng::new(12);
    let gpu = gpu();
    let kernel = FlameSkin::new(&gpu).unwrap();
    assert_eq!(ExprLayout::for_device(&gpu), ExprLayout::VertexMajor, "lavapipe is a CPU driver");
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    for (vertices, n_expr) in [(1, 1), (65, 50), (5023, 100)] {
        let model = random_model(&mut rng, vertices, 3, n_expr);
        let id = FlameIdentity { shape: uniform(&mut rng, 3, 2.0), static_offset: None };
        let rig = model.rig(&id).unwrap();
        let frame = random_frame(&mut rng, n_expr, Pose::Posed);
        let packed = rig.pack_frame(&frame).unwrap();
        let mut outs = Vec::new();
        for layout in [ExprLayout::VertexMajor, ExprLayout::ComponentMajor] {
            let buffers = FlameRigBuffers::with_layout(&gpu, rig.vertices, rig.n_expr, tables(&rig), layout).unwrap();
            assert_eq!(buffers.layout(), layout);
            outs.push(skin_frames(&gpu, &kernel, &buffers, std::slice::from_ref(&packed)).0.remove(0));
        }
        assert_eq!(bits(&outs[0]), bits(&outs[1]), "V = {vertices}, E = {n_expr}: the layouts disagree");
        check(&format!("V = {vertices}, E = {n_expr}"), &outs[1], &cpu_lbs(&model, &id, &frame));
    }
}

#[test]
fn wrong_table_lengths_are_errors_naming_the_table() {
    let mut rng = Rng::new(3);
    let rig = random_model(&mut rng, 7, 2, 3).rig(&FlameIdentity::default()).unwrap();
    let gpu = gpu();
    let t = tables(&rig);
    let names = ["base", "expr_dirs", "pose_dirs", "weights", "joint_base", "joint_expr_dirs"];
    for (i, name) in names.into_iter().enumerate() {
        let all = [t.base, t.expr_dirs, t.pose_dirs, t.weights, t.joint_base, t.joint_expr_dirs];
        let want = all[i].len();
        let mut short = all;
        short[i] = &all[i][1..];
        let e = FlameRigBuffers::new(&gpu, 7, 3, tables_of(short)).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, Error::Input { .. }), "{text}");
        let holds = format!("holds {} floats", want - 1);
        assert!(
            text.contains(&format!("`{name}`")) && text.contains(&holds) && text.contains(&format!("need {want}")),
            "{text}"
        );
    }
}

#[test]
fn a_table_past_the_binding_limit_is_a_limit_error() {
    let gpu = gpu();
    let max = gpu.caps().max_storage_buffer_range;
    let vertices = (max / 432 + 1) as usize;
    if 432 * vertices as u64 > 1 << 31 {
        eprintln!("skipped: maxStorageBufferRange {max} would need over 2 GiB of host tables");
        return;
    }
    // Zeroed allocations stay untouched (and unbacked): the check comes before any upload.
    let (base, weights, pose_dirs) = (vec![0.0; 3 * vertices], vec![0.0; 5 * vertices], vec![0.0; 108 * vertices]);
    let t = tables_of([&base, &[], &pose_dirs, &weights, &[0.0; 15], &[]]);
    let e = FlameRigBuffers::new(&gpu, vertices, 0, t).unwrap_err();
    assert!(matches!(&e, Error::Limit(m) if m.contains("`pose_dirs`") && m.contains("maxStorageBufferRange")), "{e}");
}

#[test]
#[should_panic(expected = "a frame of 3 expression components needs 21")]
fn a_short_frame_panics() {
    let mut rng = Rng::new(5);
    let rig = random_model(&mut rng, 7, 2, 3).rig(&FlameIdentity::default()).unwrap();
    let gpu = gpu();
    let buffers = FlameRigBuffers::new(&gpu, 7, 3, tables(&rig)).unwrap();
    let frame = Buffer::<f32>::new(&gpu, 20, MemoryKind::DeviceLocal, "short frame").unwrap();
    let scratch = Buffer::<f32>::new(&gpu, SCRATCH_LEN, MemoryKind::DeviceLocal, "scratch").unwrap();
    let out = Buffer::<f32>::new(&gpu, 21, MemoryKind::DeviceLocal, "out").unwrap();
    let mut rec = gpu.recorder().unwrap();
    FlameSkin::new(&gpu).unwrap().record(&mut rec, &buffers, &frame, &scratch, &out);
}
