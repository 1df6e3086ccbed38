//! Adam: the shared PyTorch reference step, the CPU reference over several steps and groups
//! (sizes past one workgroup and past 65,535 workgroups, an empty group, untouched elements
//! between groups), and caller-bug panics.

use engine::kernels::optim::adam::{adam_step_cpu, Adam, AdamBuffers, AdamConfig, AdamGroup};
use engine::Buffer;
use safetensors::SafeTensors;
use texavatars_tests::{assert_close, gpu, record_and_read, record_unsubmitted, upload, Gpu, Reference, Rng};

fn metadata(st_bytes: &[u8], key: &str) -> f64 {
    let (_, meta) = SafeTensors::read_metadata(st_bytes).unwrap();
    let map = meta.metadata().as_ref().expect("metadata");
    map[key].parse().unwrap_or_else(|e| panic!("{key}: {e}"))
}

struct State {
    params: Buffer<f32>,
    grads: Buffer<f32>,
    m: Buffer<f32>,
    v: Buffer<f32>,
}

fn state(gpu: &Gpu, p: &[f32], g: &[f32], m: &[f32], v: &[f32]) -> State {
    let b = |d: &[f32], n: &str| upload(gpu, d, n);
    State { params: b(p, "params"), grads: b(g, "grads"), m: b(m, "m"), v: b(v, "v") }
}

impl State {
    fn buffers(&self) -> AdamBuffers<'_> {
        AdamBuffers { params: &self.params, grads: &self.grads, m: &self.m, v: &self.v }
    }
}

#[test]
fn adam_matches_the_reference_step() {
    let reference = Reference::open("adam");
    let (bytes, t) = (reference.bytes(), |n: &str| reference.f32(n));
    let cfg = AdamConfig {
        beta1: metadata(bytes, "beta1") as f32,
        beta2: metadata(bytes, "beta2") as f32,
        eps: metadata(bytes, "eps") as f32,
    };
    assert_eq!(cfg, AdamConfig::default(), "the reference uses the project's defaults");
    let (lr, step) = (metadata(bytes, "lr") as f32, metadata(bytes, "step") as u32);
    let gpu = gpu();
    let adam = Adam::new(&gpu, cfg).unwrap();
    let s = state(&gpu, &t("param"), &t("grad"), &t("m"), &t("v"));
    let n = t("param").len();
    let [p, m, v] = record_and_read(&gpu, [&s.params, &s.m, &s.v], |rec| {
        adam.record_step(rec, &s.buffers(), &[AdamGroup { offset: 0, len: n, lr }], step)
    });
    assert_close("param_out", &p, &t("param_out"), 1e-5, 1e-4);
    assert_close("m_out", &m, &t("m_out"), 1e-5, 1e-4);
    assert_close("v_out", &v, &t("v_out"), 1e-5, 1e-4);
    // And the CPU reference agrees with PyTorch.
    let (mut cp, mut cm, mut cv) = (t("param"), t("m"), t("v"));
    adam_step_cpu(cfg, lr, step, &mut cp, &t("grad"), &mut cm, &mut cv);
    assert_close("CPU param_out", &cp, &t("param_out"), 1e-5, 1e-4);
}

#[test]
fn adam_matches_the_cpu_reference_over_groups_and_steps() {
    let gpu = gpu();
    let cfg = AdamConfig::default();
    let adam = Adam::new(&gpu, cfg).unwrap();
    let mut rng = Rng::new(5);
    // Past 65,535 workgroups of 256 in the last group.
    let groups = [
        AdamGroup { offset: 3, len: 257, lr: 6e-4 },
        AdamGroup { offset: 300, len: 0, lr: 1.0 },
        AdamGroup { offset: 301, len: 65_536 * 256 + 5, lr: 4e-4 },
    ];
    let n = 301 + 65_536 * 256 + 5 + 2;
    let mut noise = |scale: f32| (0..n).map(|_| (rng.unit() - 0.5) * scale).collect::<Vec<f32>>();
    let (mut p, mut m) = (noise(2.0), vec![0.0f32; n]);
    let mut v = vec![0.0f32; n];
    let grads: Vec<Vec<f32>> = (0..3).map(|_| noise(1e-2)).collect();
    let s = state(&gpu, &p, &grads[0], &m, &v);
    for (k, g) in grads.iter().enumerate() {
        let step = k as u32 + 1;
        gpu.upload(&s.grads, 0, g).unwrap();
        gpu.run(|rec| adam.record_step(rec, &s.buffers(), &groups, step)).unwrap();
        for grp in &groups {
            let r = grp.offset..grp.offset + grp.len;
            adam_step_cpu(cfg, grp.lr, step, &mut p[r.clone()], &g[r.clone()], &mut m[r.clone()], &mut v[r]);
        }
    }
    assert_close("params", &gpu.download(&s.params).unwrap(), &p, 1e-5, 1e-4);
    assert_close("m", &gpu.download(&s.m).unwrap(), &m, 1e-5, 1e-4);
    assert_close("v", &gpu.download(&s.v).unwrap(), &v, 1e-5, 1e-4);
}

/// Records one step of `groups` over ten zeros, unsubmitted: the caller bugs.
fn record_step_on_zeros(groups: &[AdamGroup], step: u32) {
    record_unsubmitted(|gpu, rec| {
        let adam = Adam::new(gpu, AdamConfig::default()).unwrap();
        let z = vec![0.0f32; 10];
        adam.record_step(rec, &state(gpu, &z, &z, &z, &z).buffers(), groups, step);
    });
}

#[test]
#[should_panic(expected = "overflows")]
fn a_group_past_the_buffer_panics() {
    record_step_on_zeros(&[AdamGroup { offset: 5, len: 6, lr: 1e-3 }], 1);
}

#[test]
#[should_panic(expected = "count from 1")]
fn step_zero_panics() {
    record_step_on_zeros(&[AdamGroup { offset: 0, len: 10, lr: 1e-3 }], 0);
}
