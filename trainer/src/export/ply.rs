//! The standard 3D Gaussian Splatting PLY (binary little endian, one `vertex` element per
//! Gaussian), property for property as the reference implementation's `save_ply` writes it:
//! `x y z nx ny nz f_dc_0..2 f_rest_0..44 opacity scale_0..2 rot_0..3`, all float32.
//!
//! - position: the mean;
//! - `scale_i = ln √λᵢ` and `rot = (w, x, y, z)` from the covariance's eigen-decomposition
//!   `Σ = R diag(λ) Rᵀ` (eigenvalues descending, `R` a proper rotation, `w ≥ 0`); eigenvalues are
//!   clamped at [`MIN_VARIANCE`] so a flat Gaussian gets a finite log-scale;
//! - `opacity` is the logit of the opacity (clamped to `[1e-6, 1 − 1e-6]`);
//! - `f_dc = (rgb − 0.5)/SH_DC` (degree-0 spherical harmonics, what viewers turn back into
//!   `0.5 + SH_DC·f_dc`); `f_rest` (degree 1–3) is zero: the avatar's colour is view-dependent
//!   only through the decoder, per frame and camera;
//! - normals are zero, as the reference writes them.
//!
//! A non-finite or non-positive-definite input is refused with the index of the Gaussian.

use std::path::Path;

use super::eigen::{quat_from_rotation, sym_eigen, sym_from_six};

/// `Y₀⁰ = 1/(2√π)`, the degree-0 real spherical harmonic.
pub const SH_DC: f64 = 0.282_094_791_773_878_14;

/// Variance floor before the log: a Gaussian flattened to a plane still has a finite scale.
pub const MIN_VARIANCE: f64 = 1e-20;

/// Number of higher-order SH coefficients the reference layout carries (degree 3: 15 × 3).
const SH_REST: usize = 45;

/// Float32 properties per vertex.
pub const PLY_PROPERTIES: usize = 3 + 3 + 3 + SH_REST + 1 + 3 + 4;

/// Gaussians in world space, one entry per Gaussian.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gaussians3d {
    /// Means.
    pub means: Vec<[f32; 3]>,
    /// Covariances `(xx, xy, xz, yy, yz, zz)`.
    pub covariances: Vec<[f32; 6]>,
    /// Linear RGB in `[0, 1]`.
    pub colors: Vec<[f32; 3]>,
    /// Opacities in `[0, 1]`.
    pub opacities: Vec<f32>,
}

/// Why an export was refused.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    /// The four arrays disagree in length.
    #[error("Gaussians: {means} means, {covariances} covariances, {colors} colours and {opacities} opacities (must be equal)")]
    Lengths { means: usize, covariances: usize, colors: usize, opacities: usize },
    /// A value is NaN or infinite.
    #[error("Gaussian {index}: non-finite {what}")]
    NonFinite { index: usize, what: &'static str },
    /// The covariance has a negative eigenvalue (beyond rounding).
    #[error("Gaussian {index}: covariance is not positive semi-definite (eigenvalue {eigenvalue:e})")]
    NotPositive { index: usize, eigenvalue: f64 },
    /// Writing failed.
    #[error("writing {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

/// One Gaussian's PLY properties, in file order.
pub fn ply_properties(
    index: usize,
    mean: [f32; 3],
    cov: [f32; 6],
    rgb: [f32; 3],
    opacity: f32,
) -> Result<[f32; PLY_PROPERTIES], PlyError> {
    let finite = |what, values: &[f32]| {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(PlyError::NonFinite { index, what })
        }
    };
    finite("mean", &mean)?;
    finite("covariance", &cov)?;
    finite("colour", &rgb)?;
    finite("opacity", &[opacity])?;
    let (values, rotation) = sym_eigen(sym_from_six(cov.map(f64::from)));
    let scale_of_matrix = values[0].abs().max(MIN_VARIANCE);
    // Rounding of a float32 covariance leaves eigenvalues a few ulps below zero; more is a bug.
    if values[2] < -1e-6 * scale_of_matrix {
        return Err(PlyError::NotPositive { index, eigenvalue: values[2] });
    }
    let quat = quat_from_rotation(rotation);
    let mut p = [0.0f32; PLY_PROPERTIES];
    p[..3].copy_from_slice(&mean);
    for c in 0..3 {
        p[6 + c] = ((f64::from(rgb[c]) - 0.5) / SH_DC) as f32;
    }
    let o = f64::from(opacity).clamp(1e-6, 1.0 - 1e-6);
    let base = 9 + SH_REST;
    p[base] = (o / (1.0 - o)).ln() as f32;
    for i in 0..3 {
        p[base + 1 + i] = (0.5 * values[i].max(MIN_VARIANCE).ln()) as f32;
    }
    for i in 0..4 {
        p[base + 4 + i] = quat[i] as f32;
    }
    Ok(p)
}

/// The PLY header for `count` Gaussians.
pub fn ply_header(count: usize) -> String {
    let mut h = format!("ply\nformat binary_little_endian 1.0\nelement vertex {count}\n");
    let mut names: Vec<String> = ["x", "y", "z", "nx", "ny", "nz"].iter().map(|s| (*s).to_owned()).collect();
    names.extend((0..3).map(|i| format!("f_dc_{i}")));
    names.extend((0..SH_REST).map(|i| format!("f_rest_{i}")));
    names.push("opacity".into());
    names.extend((0..3).map(|i| format!("scale_{i}")));
    names.extend((0..4).map(|i| format!("rot_{i}")));
    for n in names {
        h.push_str(&format!("property float {n}\n"));
    }
    h.push_str("end_header\n");
    h
}

/// The whole file in memory.
pub fn encode_3dgs_ply(g: &Gaussians3d) -> Result<Vec<u8>, PlyError> {
    let n = g.means.len();
    if g.covariances.len() != n || g.colors.len() != n || g.opacities.len() != n {
        return Err(PlyError::Lengths {
            means: n,
            covariances: g.covariances.len(),
            colors: g.colors.len(),
            opacities: g.opacities.len(),
        });
    }
    let header = ply_header(n);
    let mut bytes = Vec::with_capacity(header.len() + n * PLY_PROPERTIES * 4);
    bytes.extend_from_slice(header.as_bytes());
    for i in 0..n {
        let p = ply_properties(i, g.means[i], g.covariances[i], g.colors[i], g.opacities[i])?;
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(bytes)
}

/// Writes the file atomically (temporary sibling, then rename): a refused export leaves any
/// previous file untouched.
pub fn write_3dgs_ply(path: &Path, g: &Gaussians3d) -> Result<(), PlyError> {
    let bytes = encode_3dgs_ply(g)?;
    crate::write_atomic(path, &bytes).map_err(|source| PlyError::Io { path: path.display().to_string(), source })
}

/// Reads a file written by [`encode_3dgs_ply`] back (the header must be exactly the layout
/// above): one property array per Gaussian. For checks and tests, not a general PLY reader.
pub fn decode_3dgs_ply(bytes: &[u8]) -> crate::Result<Vec<[f32; PLY_PROPERTIES]>> {
    let end = b"end_header\n";
    let header_len =
        bytes.windows(end.len()).position(|w| w == end).ok_or_else(|| crate::Error::input("no end_header line"))?
            + end.len();
    let header =
        std::str::from_utf8(&bytes[..header_len]).map_err(|_| crate::Error::input("the header is not UTF-8"))?;
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .ok_or_else(|| crate::Error::input("no `element vertex` line"))?
        .trim()
        .parse()
        .map_err(|_| crate::Error::input("the vertex count is not a number"))?;
    if header != ply_header(count) {
        return Err(crate::Error::input("the header is not the 3DGS layout this exporter writes"));
    }
    let body = &bytes[header_len..];
    // Checked: the count is the file's, and a product that wrapped could match a short body.
    let needed = count.checked_mul(PLY_PROPERTIES * 4);
    if needed != Some(body.len()) {
        return Err(crate::Error::Input(format!(
            "{count} vertices need {} bytes after the header; the file has {}",
            needed.map_or("more than a usize of".to_string(), |n| n.to_string()),
            body.len()
        )));
    }
    Ok(body
        .chunks_exact(PLY_PROPERTIES * 4)
        .map(|chunk| {
            let mut p = [0.0f32; PLY_PROPERTIES];
            for (v, b) in p.iter_mut().zip(chunk.chunks_exact(4)) {
                *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            p
        })
        .collect())
}
