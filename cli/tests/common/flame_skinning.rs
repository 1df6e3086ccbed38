//! The skinning of the hand-written FLAME-structured test models (5 joints), shared by the CLI's
//! FLAME suite and the C ABI's fixture: each vertex regresses one joint, and its weights are
//! random, positive and sum to 1.

/// `J_regressor` `[5][nv]` and `weights` `[nv][5]`, the weights drawn from `next` (numbers in
/// [-1, 1)), five per vertex in order.
pub fn skinning(nv: usize, mut next: impl FnMut() -> f64) -> (Vec<f64>, Vec<f64>) {
    let mut j_regressor = vec![0.0; 5 * nv];
    for v in 0..nv {
        j_regressor[(v % 5) * nv + v] = 1.0 / (nv / 5) as f64;
    }
    let weights = (0..nv)
        .flat_map(|_| {
            let row: Vec<f64> = (0..5).map(|_| next().abs() + 0.05).collect();
            let sum: f64 = row.iter().sum();
            row.into_iter().map(move |x| x / sum)
        })
        .collect();
    (j_regressor, weights)
}
