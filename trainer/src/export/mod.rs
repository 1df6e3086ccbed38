//! Exports of a trained run: [`avatar`] writes the avatar file the runtime loads; [`ply`]
//! writes the standard 3DGS PLY of one frame's Gaussians (what the reference implementation's
//! `save_ply` writes and common splat viewers open); [`eigen`] recovers rotation and scales
//! from a covariance.

pub mod avatar;
pub mod eigen;
pub mod frame;
pub mod ply;

pub use ply::{decode_3dgs_ply, encode_3dgs_ply, write_3dgs_ply, Gaussians3d, PlyError, PLY_PROPERTIES, SH_DC};
