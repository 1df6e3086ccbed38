//! `texavatars export --avatar`: a trained run as one avatar file ([`avatar::file`]) that the
//! runtime ([`avatar::Renderer`]) and Python's `safetensors` open without the trainer.
//!
//! From the run directory's checkpoint: the decoder parameters and the resolved
//! configuration; from the dataset it trained on (loaded without its images, and checked to
//! be the same data): the template, the cameras, the background and the subject's FLAME
//! identity when the dataset has one. Nothing of the optimizer, the targets or the adjoint
//! goes into the file.

use std::path::{Path, PathBuf};

use avatar::file::{stack_spec, AvatarFile};

use crate::dataset::{load_with, Dataset, LoadOptions};
use crate::model::TrainConfig;
use crate::progress::Progress;
use crate::train::snapshot::{check_checkpoint_data, checkpoint_config, checkpoint_data_dir, read_run_checkpoint};

/// What was written.
#[derive(Debug, Clone)]
pub struct AvatarExportSummary {
    /// Decoder parameters.
    pub parameters: usize,
    /// The checkpoint's iteration.
    pub iteration: u64,
    /// The file's size.
    pub bytes: u64,
}

/// The avatar file of run directory `run`, whose dataset is `data` (default: the one the
/// checkpoint names).
pub fn avatar_of_run(run: &Path, data: Option<&Path>, progress: &mut dyn Progress) -> crate::Result<AvatarFile> {
    Ok(avatar_and_dataset_of_run(run, data, progress)?.0)
}

/// [`avatar_of_run`], with the dataset (loaded without its images).
pub fn avatar_and_dataset_of_run(
    run: &Path,
    data: Option<&Path>,
    progress: &mut dyn Progress,
) -> crate::Result<(AvatarFile, Dataset)> {
    let (c, path) = read_run_checkpoint(run, progress)?;
    let cfg = checkpoint_config(&c, &path)?;
    let dir: PathBuf = match data {
        Some(d) => d.to_path_buf(),
        None => checkpoint_data_dir(&c).ok_or_else(|| {
            crate::Error::Input(format!("{}: the checkpoint does not name its dataset; pass --data", path.display()))
        })?,
    };
    let ds = load_with(&dir, &LoadOptions { keep_images: false, threads: 0 })?;
    check_checkpoint_data(&c, &ds, &path)?;
    let len = stack_spec(&cfg.forward_config()).param_layout().2;
    let params = c.f32s("params", len, &path)?.to_vec();
    Ok((avatar_file(&cfg, &ds, params, c.iteration), ds))
}

/// The avatar file of decoder parameters `params` (the stack's flat layout) trained `iteration`
/// steps under `cfg` on `ds`.
pub fn avatar_file(cfg: &TrainConfig, ds: &Dataset, params: Vec<f32>, iteration: u64) -> AvatarFile {
    let training_config = serde_json::from_str(&cfg.to_json()).expect("the configuration's own JSON parses");
    AvatarFile {
        config: cfg.forward_config(),
        template: ds.template.clone(),
        params,
        background: ds.background,
        cameras: ds.cameras.clone(),
        downscale: cfg.downscale,
        iteration,
        training_config,
        flame: ds.flame.clone(),
        // The 3D filter's rates are the training split's cameras', never a held-out one's.
        filter_cameras: cfg.antialias.filter3d().then(|| {
            let train = &ds.splits.train.cameras;
            ds.cameras.iter().filter(|c| train.contains(&c.id)).map(|c| c.id.clone()).collect()
        }),
    }
}

/// Writes the avatar file of `run` to `out` (atomically).
pub fn export_avatar(
    run: &Path,
    data: Option<&Path>,
    out: &Path,
    progress: &mut dyn Progress,
) -> crate::Result<AvatarExportSummary> {
    let file = avatar_of_run(run, data, progress)?;
    file.write(out)?;
    let bytes = std::fs::metadata(out).map_err(|e| crate::Error::io(out, e))?.len();
    Ok(AvatarExportSummary { parameters: file.params.len(), iteration: file.iteration, bytes })
}
