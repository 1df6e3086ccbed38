//! `texavatars-cli`: what only the command line does — the demo ([`demo`]), the self-check
//! ([`selfcheck`]), the kernel runner ([`kernel_runner`]), Slurm batches ([`batch`]: the
//! manifest, sbatch, the cluster state) and the progress bars ([`bar`]) the library's long calls
//! report to. Training runs, their directories and resume policy, and the ablation study are the
//! library's (`texavatars::run`, `texavatars::ablate`); the binary (`src/main.rs`) parses the
//! commands with clap and drives those.

pub mod bar;
pub mod batch;
pub mod demo;
pub mod kernel_runner;
pub mod selfcheck;
