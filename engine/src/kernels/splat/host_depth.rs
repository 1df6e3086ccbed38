//! A host's depth buffer as the occluding rasterizer reads it ([`super::rasterize::Rasterize::record_behind`]).
//!
//! - Input: `[H][W]` floats, one per pixel of the render, in the host's convention
//!   ([`DepthConvention`]): linear view depth, or a perspective depth-buffer value `d ∈ [0, 1]`
//!   of a standard (near → 0) or reversed (near → 1) projection with a finite or infinite far
//!   plane.
//! - Rule: a Gaussian whose view depth (its mean's camera-space z, the depth the tile sort uses)
//!   exceeds the host's view depth at a pixel does not contribute there, as if an opaque host
//!   surface hid it. A NaN host value hides nothing. Forward only: nothing trains through it.
//! - Every perspective convention decodes as `z = a / (b + c·d)` with constants computed here in
//!   float64 (one form, so the kernel has no branch per convention); a cleared buffer (`d = 1`
//!   standard, `d = 0` reversed) decodes to the far plane (+∞ for an infinite one).

use crate::buffer::Buffer;

/// Why a [`DepthConvention`] is refused (bad input, never a device error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadDepthConvention(pub String);

impl std::fmt::Display for BadDepthConvention {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "host depth convention: {}", self.0)
    }
}

impl std::error::Error for BadDepthConvention {}

/// How the host's depth values relate to view depth (camera-space z, OpenCV axes: z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepthConvention {
    /// The values are view depth itself.
    LinearViewDepth,
    /// A Vulkan perspective depth buffer (`d ∈ [0, 1]`): standard Z maps `near` to 0 and `far`
    /// to 1, reversed Z the other way round; `far` may be `f32::INFINITY`.
    Perspective {
        /// Near plane, view depth > 0.
        near: f32,
        /// Far plane, > near (or +∞).
        far: f32,
        /// Reversed Z (near → 1).
        reversed: bool,
    },
}

impl DepthConvention {
    /// Refuses a near plane that is not positive and finite, or a far plane not past it.
    pub fn check(&self) -> Result<(), BadDepthConvention> {
        let bad = |problem: String| Err(BadDepthConvention(problem));
        match *self {
            DepthConvention::LinearViewDepth => Ok(()),
            DepthConvention::Perspective { near, far, .. } => {
                if !(near.is_finite() && near > 0.0) {
                    return bad(format!("near = {near} must be finite and positive"));
                }
                if far.is_nan() || far <= near {
                    return bad(format!("far = {far} must be greater than near = {near} (or +inf)"));
                }
                Ok(())
            }
        }
    }

    /// `(linear, [a, b, c])` of the kernel's decode `z = a / (b + c·d)` (module docs).
    pub(crate) fn constants(&self) -> (bool, [f32; 3]) {
        match *self {
            DepthConvention::LinearViewDepth => (true, [0.0; 3]),
            DepthConvention::Perspective { near, far, reversed } => {
                let (n, f) = (f64::from(near), f64::from(far));
                let abc = match (far.is_infinite(), reversed) {
                    (false, false) => [n * f, f, n - f],
                    (false, true) => [n * f, n, f - n],
                    (true, false) => [n, 1.0, -1.0],
                    (true, true) => [n, 0.0, 1.0],
                };
                (false, abc.map(|x| x as f32))
            }
        }
    }

    /// The view depth a host value `d` stands for (float64; the kernel decodes the same way
    /// in float32).
    pub fn view_depth(&self, d: f64) -> f64 {
        match *self {
            DepthConvention::LinearViewDepth => d,
            DepthConvention::Perspective { near, far, reversed } => {
                let (n, f) = (f64::from(near), f64::from(far));
                let d_standard = if reversed { 1.0 - d } else { d };
                if far.is_infinite() {
                    n / (1.0 - d_standard)
                } else {
                    n * f / (f - d_standard * (f - n))
                }
            }
        }
    }

    /// The value a host stores for view depth `z` (the inverse of [`DepthConvention::view_depth`]).
    pub fn encode(&self, z: f64) -> f64 {
        match *self {
            DepthConvention::LinearViewDepth => z,
            DepthConvention::Perspective { near, far, reversed } => {
                let (n, f) = (f64::from(near), f64::from(far));
                let d_standard = if far.is_infinite() { 1.0 - n / z } else { f * (z - n) / (z * (f - n)) };
                if reversed {
                    1.0 - d_standard
                } else {
                    d_standard
                }
            }
        }
    }
}

/// The host's depth plane of one render: `[H][W]` floats at the start of `depth`.
#[derive(Debug, Clone, Copy)]
pub struct HostDepthPlane<'a> {
    /// The values, row-major, the render's size.
    pub depth: &'a Buffer<f32>,
    /// What they mean.
    pub convention: DepthConvention,
}
