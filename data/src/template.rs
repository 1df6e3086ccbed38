//! The template mesh: topology and UV layout shared by every frame of a dataset or avatar.

/// Topology and UV layout shared by every frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Template {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub faces: Vec<[u32; 3]>,
    /// Per-corner indices into `uvs`.
    pub face_uvs: Vec<[u32; 3]>,
}
