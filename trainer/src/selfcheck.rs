//! Self-check: list the device, run every engine kernel against its CPU reference, print the profile.

/// Runs the self-check; returns an error message when a kernel disagrees with its reference.
pub fn run() -> Result<(), String> {
    Err("the self-check is being written".into())
}
