//! One entry per reader of outside bytes, for the libFuzzer targets in `fuzz/` (nightly, not a
//! workspace member) and for the replay of the committed corpus and regressions in this crate's
//! ordinary test (`tests/corpus.rs`, stable).
//!
//! Each target ([`TARGETS`]) feeds its input to the real parser through the public entry the
//! program uses (writing a scratch file only where the reader takes a path) and ignores the
//! result: an `Err` is fine; a panic, a hang or a huge allocation is a finding. The `*_parts`
//! targets take `header JSON ‖ 0x00 ‖ payload` and build a consistent length prefix (and
//! checksum) around it ([`parts`]), so that mutations reach past the length and CRC checks.

pub mod parts;
pub mod scratch;
pub mod targets;

/// A fuzz target: its name (the folder under `fuzz/corpus/` and `fuzz/regressions/`, and the
/// `fuzz_target!` of `fuzz/fuzz_targets/<name>.rs`) and its entry.
pub type Target = (&'static str, fn(&[u8]));

/// Every target, by name.
pub const TARGETS: &[Target] = &[
    ("avatar_file", targets::avatar_file),
    ("avatar_parts", targets::avatar_parts),
    ("checkpoint", targets::checkpoint),
    ("checkpoint_parts", targets::checkpoint_parts),
    ("dataset_manifest", targets::dataset_manifest),
    ("obj", targets::obj),
    ("png", targets::png),
    ("npz", targets::npz),
    ("flame_model", targets::flame_model),
    ("flame_model_parts", targets::flame_model_parts),
    ("batch_manifest", targets::batch_manifest),
    ("kernel_tensors", targets::kernel_tensors),
    ("train_config", targets::train_config),
    ("template_obj", targets::template_obj),
    ("transforms", targets::transforms),
];

/// The target called `name`.
pub fn target(name: &str) -> Option<fn(&[u8])> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|&(_, f)| f)
}
