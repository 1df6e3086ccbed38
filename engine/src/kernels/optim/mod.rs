//! Optimizers over flat parameter buffers.

pub mod adam;
