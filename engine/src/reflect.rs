//! SPIR-V reflection: the `texavatars-reflect` crate, which xtask shares to generate the kernel
//! declarations from the same reading of the modules that pipeline creation checks them with.

pub use reflect::*;
