//! Texel-space kernels (DESIGN §5 steps 1 and 3): per-face Jacobians of the deformed mesh and
//! the lift of texel-local Gaussians to global space, forward and adjoint.
//!
//! Layout: texel maps are **planar** (`[C][n]`, channel `c` of texel `i` at `c·n + i`), so
//! consecutive invocations read consecutive addresses in every channel, and the geometry
//! decoder's output and the sampling payload are used in place without repacking.

pub mod face_jacobian;
pub mod grid_sample;
pub mod lift;
pub mod uv_raster;
pub mod texel_frames;
