//! Model-side glue kernels of one training iteration (DESIGN §5 steps 4 and 6), forward and
//! adjoint, with float64 CPU references:
//!
//! - [`gaussians`]: the sampled 13-channel payload → the splatting inputs (means, colours,
//!   opacity = sigmoid(logit); covariances used in place), and back.
//! - [`regularizer`]: the two texel regularizers of DESIGN §6 on the geometry decoder's
//!   output, value and gradient in one pass.
//! - [`rgb8`]: interleaved RGB8 targets (resident as bytes) → planar float images.
//! - [`place`]: a similarity applied to Gaussians in place (a host placing an avatar; forward only).

pub mod gaussians;
pub mod place;
pub mod regularizer;
pub mod rgb8;

/// Channels of the sampling payload: covariance 6, mean 3, rgb 3, opacity logit 1.
pub const PAYLOAD_CHANNELS: usize = 13;
/// First payload channel of the mean.
pub const PAYLOAD_MEAN: usize = 6;
/// First payload channel of the colour.
pub const PAYLOAD_RGB: usize = 9;
/// Payload channel of the opacity logit.
pub const PAYLOAD_OPACITY: usize = 12;
/// Channels of the geometry decoder's output: μˡ 3, quaternion 4, log-scale 3, opacity logit 1.
pub const GEOMETRY_CHANNELS: usize = 11;
/// Geometry channel of the opacity logit.
pub const GEOMETRY_OPACITY: usize = 10;
/// First geometry channel of the quaternion `(w, x, y, z)`.
pub const GEOMETRY_QUATERNION: usize = 3;
/// First geometry channel of the log-scale.
pub const GEOMETRY_LOG_SCALE: usize = 7;
