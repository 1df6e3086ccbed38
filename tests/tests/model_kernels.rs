//! The model glue kernels against their float64 CPU references: the payload → splatting
//! inputs split (sigmoid opacity) and its adjoint, and the texel regularizers (value and
//! gradient, with values on both sides of each threshold), at sizes 0, 1 and past one
//! workgroup; and the regularizer's gradient against central finite differences of its value.

use engine::kernels::model::gaussians::{gaussians_backward_cpu, gaussians_cpu, GaussianInputs, Gaussians};
use engine::kernels::model::regularizer::{regularizer_cpu, Regularizer, RegularizerValues, RegularizerWeights};
use engine::kernels::model::{GEOMETRY_CHANNELS, PAYLOAD_CHANNELS};
use texavatars_tests::{
    alloc, alloc_holding, assert_close, assert_derivative, central_difference, f32s as to32, f64s as to64, gpu,
    record_and_read, Rng,
};

fn uniform(rng: &mut Rng, a: f32, b: f32) -> f32 {
    a + (b - a) * rng.unit()
}

#[test]
fn gaussians_split_and_adjoint_match_the_cpu_reference() {
    let gpu = gpu();
    let kernel = Gaussians::new(&gpu).unwrap();
    let mut rng = Rng::new(7);
    for n in [0usize, 1, 255, 257, 1000] {
        let samples: Vec<f32> = (0..PAYLOAD_CHANNELS * n).map(|_| uniform(&mut rng, -4.0, 4.0)).collect();
        let (dm, dc, dop): (Vec<f32>, Vec<f32>, Vec<f32>) = (
            (0..3 * n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect(),
            (0..3 * n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect(),
            (0..n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect(),
        );
        let len = |k: usize| (k * n).max(1);
        let up = |d: &[f32], k: usize, name: &str| alloc_holding(&gpu, len(k), d, name);
        let samples_b = up(&samples, PAYLOAD_CHANNELS, "samples");
        let (means, colors, opac) = (up(&[], 3, "means"), up(&[], 3, "colors"), up(&[], 1, "opacities"));
        let (d_means, d_colors, d_opac) = (up(&dm, 3, "d_means"), up(&dc, 3, "d_colors"), up(&dop, 1, "d_opacities"));
        // Channels 0..6 of d_samples belong to the projection adjoint: a marker there must survive.
        let marker: Vec<f32> = (0..PAYLOAD_CHANNELS * n).map(|i| i as f32).collect();
        let d_samples = up(&marker, PAYLOAD_CHANNELS, "d_samples");
        let mut rec = gpu.recorder().unwrap();
        kernel.record(&mut rec, &samples_b, &GaussianInputs { means: &means, colors: &colors, opacities: &opac }, n);
        kernel.record_backward(
            &mut rec,
            &opac,
            &GaussianInputs { means: &d_means, colors: &d_colors, opacities: &d_opac },
            &d_samples,
            n,
        );
        let reads = [
            rec.download(&means).unwrap(),
            rec.download(&colors).unwrap(),
            rec.download(&opac).unwrap(),
            rec.download(&d_samples).unwrap(),
        ];
        gpu.submit(rec).unwrap().wait().unwrap();
        if n == 0 {
            continue;
        }
        let (wm, wc, wo) = gaussians_cpu(&to64(&samples), n);
        assert_close("means", &reads[0].read()[..3 * n], &to32(&wm), 0.0, 0.0);
        assert_close("colors", &reads[1].read()[..3 * n], &to32(&wc), 0.0, 0.0);
        assert_close("opacities", &reads[2].read()[..n], &to32(&wo), 1e-7, 1e-6);
        let mut want = gaussians_backward_cpu(&to64(&reads[2].read()[..n]), &to64(&dm), &to64(&dc), &to64(&dop));
        want[..6 * n].copy_from_slice(&to64(&marker[..6 * n]));
        assert_close("d_samples", &reads[3].read()[..PAYLOAD_CHANNELS * n], &to32(&want), 1e-7, 1e-6);
    }
}

fn random_geometry(rng: &mut Rng, n: usize) -> Vec<f32> {
    // μ in [−1.5, 1.5]³ (norms on both sides of 1), log-scales in [−2, 0.5] (exp on both sides of 0.6).
    (0..GEOMETRY_CHANNELS * n)
        .map(|k| if (7..10).contains(&(k / n)) { uniform(rng, -2.0, 0.5) } else { uniform(rng, -1.5, 1.5) })
        .collect()
}

#[test]
fn regularizer_matches_the_cpu_reference_and_finite_differences() {
    let gpu = gpu();
    let kernel = Regularizer::new(&gpu).unwrap();
    let w = RegularizerWeights::default();
    let mut rng = Rng::new(11);
    for n in [0usize, 1, 256, 1000, 4099] {
        let geometry = random_geometry(&mut rng, n);
        let prior: Vec<f32> = (0..GEOMETRY_CHANNELS * n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
        let buf = |d: &[f32], len: usize, name: &str| alloc_holding(&gpu, len.max(1), d, name);
        let g = buf(&geometry, GEOMETRY_CHANNELS * n, "geometry");
        let dg = buf(&prior, GEOMETRY_CHANNELS * n, "d_geometry");
        let partials = buf(&[], Regularizer::partials_len(n), "partials");
        let mut rec = gpu.recorder().unwrap();
        kernel.record(&mut rec, &g, &dg, &partials, n, w);
        let (dg_back, p_back) = (rec.download(&dg).unwrap(), rec.download(&partials).unwrap());
        gpu.submit(rec).unwrap().wait().unwrap();
        if n == 0 {
            continue;
        }
        let geometry64 = to64(&geometry);
        let (want, grad) = regularizer_cpu(&geometry64, n, w);
        let got = RegularizerValues::from_partials(&p_back.read()[..Regularizer::partials_len(n)]);
        assert!(n < 256 || (want.mu > 0.0 && want.scale > 0.0), "n = {n}: both terms should be active: {want:?}");
        for (what, a, b) in [("mu", got.mu, want.mu), ("scale", got.scale, want.scale)] {
            assert!((a - b).abs() <= 1e-6 * b.abs() + 1e-9, "n = {n}: {what} term {a} vs {b}");
        }
        let want_grad: Vec<f32> = grad.iter().zip(&prior).map(|(g, &p)| (g + f64::from(p)) as f32).collect();
        assert_close("d_geometry (accumulated)", &dg_back.read()[..GEOMETRY_CHANNELS * n], &want_grad, 1e-7, 1e-5);
        // The CPU gradient is the derivative of the CPU value (away from the kinks).
        for probe in 0..20 {
            let i = (probe * 7919) % (GEOMETRY_CHANNELS * n);
            let fd = central_difference(&geometry64, i, 1e-6, |g| regularizer_cpu(g, n, w).0.total());
            assert_derivative(format_args!("n = {n}, element {i}: gradient"), grad[i], fd, 1e-6);
        }
    }
}

#[test]
fn rgb8_unpack_matches_the_cpu_reference() {
    use engine::kernels::model::rgb8::{pack_rgb8, unpack_rgb8_cpu, UnpackRgb8};
    let gpu = gpu();
    let kernel = UnpackRgb8::new(&gpu).unwrap();
    let mut rng = Rng::new(5);
    // Odd pixel counts leave a partial last word; 0 records nothing.
    for pixels in [0usize, 1, 3, 255, 257, 1001] {
        let bytes: Vec<u8> = (0..3 * pixels).map(|_| rng.next_u32() as u8).collect();
        let words = pack_rgb8(&bytes);
        let packed = alloc_holding(&gpu, words.len().max(1), &words, "packed");
        let image = alloc(&gpu, (3 * pixels).max(1), "image");
        let [back] = record_and_read(&gpu, [&image], |rec| kernel.record(rec, &packed, &image, pixels));
        if pixels > 0 {
            assert_eq!(back, unpack_rgb8_cpu(&bytes), "{pixels} pixels");
        }
    }
}
