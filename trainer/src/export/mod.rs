//! Exports of an avatar's Gaussians for other tools: [`ply`] writes the standard 3DGS PLY
//! (what the reference implementation's `save_ply` writes and common splat viewers open);
//! [`eigen`] recovers rotation and scales from a covariance.

pub mod eigen;
pub mod frame;
pub mod ply;

pub use ply::{decode_3dgs_ply, encode_3dgs_ply, write_3dgs_ply, Gaussians3d, PlyError, PLY_PROPERTIES, SH_DC};
