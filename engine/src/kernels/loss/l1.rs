//! L1 and MSE between two equally long float64 arrays (CPU references; the GPU computes them
//! inside the photometric-loss tiles, [`super::photometric`]).
//!
//! - `l1 = mean(|x − t|)`; `d l1 / d x = sign(x − t)/n` with `sign(0) = 0` (PyTorch).
//! - `mse = mean((x − t)²)`.

fn check(image: &[f64], target: &[f64]) {
    assert_eq!(image.len(), target.len(), "image and target lengths differ");
    assert!(!image.is_empty(), "the L1 of empty images is undefined");
}

/// `mean(|x − t|)`.
pub fn l1_cpu(image: &[f64], target: &[f64]) -> f64 {
    check(image, target);
    image.iter().zip(target).map(|(x, t)| (x - t).abs()).sum::<f64>() / image.len() as f64
}

/// `d l1 / d image = sign(x − t)/n`, `sign(0) = 0`.
pub fn l1_backward_cpu(image: &[f64], target: &[f64]) -> Vec<f64> {
    check(image, target);
    let n = image.len() as f64;
    image.iter().zip(target).map(|(x, t)| sign(x - t) / n).collect()
}

/// `mean((x − t)²)`.
pub fn mse_cpu(image: &[f64], target: &[f64]) -> f64 {
    check(image, target);
    image.iter().zip(target).map(|(x, t)| (x - t) * (x - t)).sum::<f64>() / image.len() as f64
}

/// PyTorch's sign: `0` at `0` (where `f64::signum` would give `±1`).
pub fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}
