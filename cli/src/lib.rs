//! `texavatars-cli`: what only the command line does — the `texavatars train` loop and its run
//! directory ([`run`]: progress bar, Ctrl-C, loss curve, checkpoints, profile windows), the
//! demo ([`demo`]), the ablation study ([`ablate`]), the self-check ([`selfcheck`]), the kernel runner ([`kernel_runner`]), Slurm
//! batches ([`batch`]) and the progress bars ([`bar`]) the library's long calls report to. The
//! binary (`src/main.rs`) parses the commands with clap.

pub mod ablate;
pub mod bar;
pub mod batch;
pub mod demo;
pub mod kernel_runner;
pub mod run;
pub mod selfcheck;
