//! Texel-space kernels (DESIGN §5 steps 1, 3 and 4): the UV raster and sample grid of the
//! template (CPU, once), per-face Jacobians and per-texel frames of each deformed mesh, the
//! lift of texel-local Gaussians to global space, and bilinear grid sampling — forward and
//! adjoint.
//!
//! Layout: texel maps are **planar** (`[C][n]`, channel `c` of texel `i` at `c·n + i`), so
//! consecutive invocations read consecutive addresses in every channel, and the geometry
//! decoder's output and the sampling payload are used in place without repacking.

pub mod face_jacobian;
pub mod grid_sample;
pub mod lift;
pub mod texel_frames;
pub mod uv_raster;
