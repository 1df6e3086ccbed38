//! `texavatars-avatar`: a trained TexAvatar outside the trainer.
//!
//! - [`file`]: the avatar file (one safetensors file: decoder parameters by name, the template,
//!   the forward configuration, the training cameras, a format version), written atomically
//!   and checked field by field when read;
//! - [`Avatar`] and [`Renderer`]: the forward-only runtime — decoders, lift, sample and
//!   splatting with every buffer allocated once for one image size, recorded into a caller's
//!   recorder (its own context, or a host engine's, `engine::Context::from_raw`);
//! - what a host composites: premultiplied RGBA and expected depth ([`Renderer::rgba`],
//!   [`Renderer::depth`]), occlusion by the host's depth ([`Renderer::set_occlusion`]), a world
//!   placement per avatar ([`Placement`]) and several avatars splatted together ([`Scene`]);
//! - [`FlameDrive`]: FLAME parameters (from a user-supplied model file) posing the avatar in
//!   its own shape, skinned on the GPU ([`Renderer::record_driven`]);
//! - [`play`]: driving sequences (a dataset's tracked meshes and codes, or FLAME parameters) and
//!   playback of an avatar file by one into PNGs (`texavatars play`; the viewer plays the same
//!   sequences), reporting through [`progress`];
//! - the model pieces the trainer builds on: the code layout and decoder sizes ([`model`]),
//!   the template and its texel tables ([`template`]), cameras and the Plücker view input
//!   ([`camera`]) and the forward pass after the decoders ([`forward`]).
//!
//! Nothing here depends on targets, optimizer state or adjoint buffers; only [`play`] reads
//! datasets, as driving sequences.

pub mod camera;
pub mod error;
pub mod file;
pub mod flame;
pub mod forward;
pub mod model;
pub mod placement;
pub mod play;
pub mod presets;
pub mod progress;
mod renderer;
mod scene;
pub mod targets;
pub mod template;

pub use data::write_atomic;
pub use engine::kernels::splat::host_depth::DepthConvention;
pub use error::AvatarError;
pub use file::AvatarFile;
pub use flame::FlameDrive;
pub use placement::Placement;
pub use renderer::{Avatar, DrivenInput, FrameInput, RenderedPlanes, Renderer, MAX_IMAGE_SIDE};
pub use scene::{Member, Pose, Scene};
