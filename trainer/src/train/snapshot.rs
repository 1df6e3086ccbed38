//! Training checkpoints of a [`Trainer`]: everything it needs to continue exactly, in the
//! [`crate::checkpoint`] file format.
//!
//! - arrays: `params`, `adam.m`, `adam.v` (f32, the stack's flat layout) and `state` (u64:
//!   the view-picking SplitMix64 state, the tile-bin capacity, the bin-growth count);
//! - `iteration`: Adam steps taken;
//! - meta: `config` (the resolved [`TrainConfig`] as `config.json` holds it) and `dataset`
//!   ([`DatasetIdentity`]): a resume against other data is refused, naming what differs.
//!
//! Restoring into a fresh `Trainer` built from the same configuration and data reproduces the
//! state of the one that wrote the checkpoint: the next iteration picks the same view, uses
//! the same bins and the same Adam step count.

use std::path::{Path, PathBuf};

use engine::{Context, SplitMix64};
use serde::{Deserialize, Serialize};

use super::trainer::Trainer;
use crate::checkpoint::{ArrayData, Checkpoint};
use crate::dataset::Dataset;
use crate::model::config::TrainConfig;
use crate::progress::Progress;

pub use crate::run::dir::CHECKPOINT_FILE;

/// What identifies the data a run trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIdentity {
    /// The dataset directory as given (informational: a moved dataset is still the same).
    pub dir: String,
    /// Camera ids in dataset order.
    pub cameras: Vec<String>,
    /// Frame timesteps in dataset order.
    pub timesteps: Vec<u32>,
    /// Template vertices.
    pub vertices: usize,
    /// Training views.
    pub train_views: usize,
    /// CRC-32 of every frame's code (expression, pose, emotion) and vertices, every camera's
    /// size, intrinsics and pose, and the background colour (the images are not read: their
    /// paths and sizes are checked by the loader, their pixels would cost a full read).
    pub fingerprint: u32,
}

impl DatasetIdentity {
    /// The identity of `ds`.
    pub fn of(ds: &Dataset) -> Self {
        let mut crc = flate2::Crc::new();
        for f in &ds.frames {
            for part in [&f.expression, &f.pose, &f.emotion] {
                part.iter().for_each(|x| crc.update(&x.to_le_bytes()));
            }
            f.vertices.iter().flatten().for_each(|x| crc.update(&x.to_le_bytes()));
        }
        for c in &ds.cameras {
            crc.update(&c.width.to_le_bytes());
            crc.update(&c.height.to_le_bytes());
            [c.fx, c.fy, c.cx, c.cy]
                .iter()
                .chain(c.world_to_camera.iter().flatten())
                .for_each(|x| crc.update(&x.to_le_bytes()));
        }
        ds.background.iter().for_each(|x| crc.update(&x.to_le_bytes()));
        Self {
            dir: ds.dir.display().to_string(),
            cameras: ds.cameras.iter().map(|c| c.id.clone()).collect(),
            timesteps: ds.frames.iter().map(|f| f.timestep).collect(),
            vertices: ds.template.positions.len(),
            train_views: ds.views(&ds.splits.train).len(),
            fingerprint: crc.sum(),
        }
    }

    /// `Err` naming the first difference that makes `self` (the data at hand) other data than
    /// `saved` (the checkpoint's).
    pub fn check_against(&self, saved: &Self, checkpoint: &Path) -> crate::Result<()> {
        let m =
            |what: &str, a: String, b: String| Err(crate::Error::Input(mismatch(checkpoint, saved, self, what, a, b)));
        if saved.cameras != self.cameras {
            return m("cameras", format!("{:?}", saved.cameras), format!("{:?}", self.cameras));
        }
        if saved.timesteps != self.timesteps {
            return m("timesteps", format!("{:?}", saved.timesteps), format!("{:?}", self.timesteps));
        }
        if saved.vertices != self.vertices {
            return m("template vertices", saved.vertices.to_string(), self.vertices.to_string());
        }
        if saved.train_views != self.train_views {
            return m("training views", saved.train_views.to_string(), self.train_views.to_string());
        }
        if saved.fingerprint != self.fingerprint {
            return m(
                "frame codes, meshes, cameras and background (CRC-32)",
                format!("{:08x}", saved.fingerprint),
                format!("{:08x}", self.fingerprint),
            );
        }
        Ok(())
    }
}

fn mismatch(
    checkpoint: &Path,
    saved: &DatasetIdentity,
    here: &DatasetIdentity,
    what: &str,
    a: String,
    b: String,
) -> String {
    format!("{}: the checkpoint was trained on other data than {} (its data: {}): {what} {a} there, {b} here; refusing to use it", checkpoint.display(), here.dir, saved.dir)
}

#[derive(Serialize, Deserialize)]
struct Meta {
    config: serde_json::Value,
    dataset: DatasetIdentity,
}

impl Trainer {
    /// A checkpoint of the whole training state (see the module docs); `ds` is the data the
    /// trainer was built on.
    pub fn snapshot(&self, ctx: &Context, ds: &Dataset) -> crate::Result<Checkpoint> {
        let params = ctx.download(&self.model.stack.params)?;
        let len = self.model.len();
        let m = ctx.download(&self.model.m)?;
        let v = ctx.download(&self.model.v)?;
        let config: serde_json::Value =
            serde_json::from_str(&self.cfg.to_json()).map_err(|e| crate::Error::json("the configuration", e))?;
        let meta = serde_json::to_value(Meta { config, dataset: DatasetIdentity::of(ds) })
            .map_err(|e| crate::Error::json("the checkpoint's meta", e))?;
        Ok(Checkpoint {
            iteration: u64::from(self.step),
            meta,
            arrays: vec![
                ("params".into(), ArrayData::F32(params[..len].to_vec())),
                ("adam.m".into(), ArrayData::F32(m[..len].to_vec())),
                ("adam.v".into(), ArrayData::F32(v[..len].to_vec())),
                (
                    "state".into(),
                    ArrayData::U64(vec![
                        self.rng.state(),
                        self.pipeline.bin_capacity() as u64,
                        u64::from(self.growths),
                    ]),
                ),
            ],
        })
    }

    /// Loads checkpoint `c` (read from `path`, named in errors) into this trainer, built from
    /// the checkpoint's configuration ([`checkpoint_config`]) on data `ds`.
    pub fn restore(&mut self, ctx: &Context, ds: &Dataset, c: &Checkpoint, path: &Path) -> crate::Result<()> {
        check_checkpoint_data(c, ds, path)?;
        // The switches do not all change the parameter count, so the count cannot tell them apart.
        let (trained, asked) = (checkpoint_config(c, path)?.forward_config(), self.cfg.forward_config());
        if (trained.variant(), trained.emotion_code) != (asked.variant(), asked.emotion_code) {
            return Err(crate::Error::Input(format!(
                "{}: the checkpoint was trained with {}; this configuration asks for {}",
                path.display(),
                trained.switches(),
                asked.switches()
            )));
        }
        let len = self.model.len();
        self.model.stack.upload_params(ctx, c.f32s("params", len, path)?)?;
        ctx.upload(&self.model.m, 0, c.f32s("adam.m", len, path)?)?;
        ctx.upload(&self.model.v, 0, c.f32s("adam.v", len, path)?)?;
        let state = c.u64s("state", 3, path)?;
        self.rng = SplitMix64::from_state(state[0]);
        // Streamed targets: decode ahead from the restored point of the sequence.
        self.data.targets.follow(&self.rng)?;
        self.pipeline.set_bin_capacity(ctx, state[1] as usize).map_err(|m| m.at(path.display()))?;
        self.growths = state[2] as u32;
        self.step = u32::try_from(c.iteration).map_err(|_| {
            crate::Error::Input(format!("{}: iteration {} is out of range", path.display(), c.iteration))
        })?;
        Ok(())
    }
}

/// Refuses checkpoint `c` (read from `path`) for data `ds` other than it trained on, naming
/// what differs.
pub fn check_checkpoint_data(c: &Checkpoint, ds: &Dataset, path: &Path) -> crate::Result<()> {
    let meta: Meta = serde_json::from_value(c.meta.clone())
        .map_err(|e| crate::Error::Input(format!("{}: checkpoint meta: {e}", path.display())))?;
    DatasetIdentity::of(ds).check_against(&meta.dataset, path)
}

/// The resolved configuration a checkpoint was trained with.
pub fn checkpoint_config(c: &Checkpoint, path: &Path) -> crate::Result<TrainConfig> {
    let mut config = c
        .meta
        .get("config")
        .ok_or_else(|| crate::Error::Input(format!("{}: checkpoint meta has no \"config\"", path.display())))?
        .clone();
    // Checkpoints written before the perceptual term existed trained without it; the paper
    // preset the config is laid over would turn it on.
    if let Some(fields) = config.as_object_mut() {
        fields.entry("vgg_weight").or_insert(serde_json::json!(0.0));
    }
    TrainConfig::from_json_over(&TrainConfig::paper(), &config.to_string())
        .map_err(|e| e.at(format!("{}: checkpoint config", path.display())))
}

/// The dataset directory a checkpoint was trained on (as given then).
pub fn checkpoint_data_dir(c: &Checkpoint) -> Option<PathBuf> {
    c.meta.get("dataset")?.get("dir")?.as_str().map(PathBuf::from)
}

/// Reads `RUN/checkpoint.bin` (falling back to its `.prev`, as [`crate::checkpoint::read_latest`]
/// does, with a [`Progress::note`] saying why).
pub fn read_run_checkpoint(run: &Path, progress: &mut dyn Progress) -> crate::Result<(Checkpoint, PathBuf)> {
    let (c, used, note) = crate::run::resume::latest_checkpoint(&crate::run::RunDir::new(run))?;
    if let Some(note) = note {
        progress.note(&note);
    }
    Ok((c, used))
}

/// A trainer in the state of the run directory's checkpoint, on the checkpoint's data (or
/// `data` when given), with that dataset.
pub fn trainer_from_run(
    ctx: &Context,
    run: &Path,
    data: Option<&Path>,
    progress: &mut dyn Progress,
) -> crate::Result<(Dataset, Trainer, PathBuf)> {
    let (c, path) = read_run_checkpoint(run, progress)?;
    let dir = match data {
        Some(d) => d.to_path_buf(),
        None => checkpoint_data_dir(&c).ok_or_else(|| {
            crate::Error::Input(format!("{}: the checkpoint does not name its dataset; pass --data", path.display()))
        })?,
    };
    let ds = crate::dataset::load(&dir)?;
    let cfg = checkpoint_config(&c, &path)?;
    let mut trainer = Trainer::new(ctx, &ds, &cfg)?;
    trainer.restore(ctx, &ds, &c, &path)?;
    Ok((ds, trainer, path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_from_before_the_perceptual_term_keeps_it_off() {
        let mut old: serde_json::Value = serde_json::from_str(&TrainConfig::small().to_json()).unwrap();
        old.as_object_mut().unwrap().remove("vgg_weight");
        old.as_object_mut().unwrap().remove("vgg_start");
        let c = Checkpoint { iteration: 3, meta: serde_json::json!({ "config": old }), arrays: Vec::new() };
        let cfg = checkpoint_config(&c, Path::new("old.bin")).unwrap();
        assert_eq!((cfg.vgg_weight, cfg.perceptual_from()), (0.0, None));
        assert_eq!(cfg, TrainConfig { vgg_weight: 0.0, ..TrainConfig::small() });
        // A checkpoint that has the field keeps its value.
        let paper: serde_json::Value = serde_json::from_str(&TrainConfig::paper().to_json()).unwrap();
        let c = Checkpoint { iteration: 3, meta: serde_json::json!({ "config": paper }), arrays: Vec::new() };
        assert_eq!(checkpoint_config(&c, Path::new("new.bin")).unwrap().vgg_weight, 0.01);
    }
}
