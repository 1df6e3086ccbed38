//! `batch plan`: check everything a batch needs, then write its directory (module docs of
//! [`super`]) in one rename, so a refused manifest leaves nothing behind and a failed write
//! leaves no half-planned batch.
//!
//! Checked before anything is written: the manifest (fields, presets, splits, configurations,
//! unique job names: [`super::manifest`]); every dataset loads (each image decoded once) and has
//! training views and views in each split the job evaluates (without an `eval` list, the
//! default splits the dataset has views of); the VGG16 weights are where the engine looks for
//! them when a job trains with the perceptual term or measures LPIPS; the batch directory does
//! not exist or is empty, and its path and the binary's can go into the script.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use texavatars::progress::Progress;

use super::manifest::{JobSpec, Manifest, SlurmSpec};
use super::{batch_error, job_dir, sbatch, write, BatchError, Result, BATCH_FILE, JOB_FILE, SBATCH_FILE};

/// Format of `batch.json`.
pub const BATCH_VERSION: u32 = 1;

/// `DIR/batch.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchFile {
    /// [`BATCH_VERSION`].
    pub version: u32,
    /// The Slurm job name.
    pub name: String,
    /// The binary the script runs.
    pub binary: PathBuf,
    /// Job names; array task `i` runs `jobs[i]`.
    pub jobs: Vec<String>,
    /// The resources asked for.
    pub slurm: SlurmSpec,
}

impl BatchFile {
    /// Reads `DIR/batch.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(BATCH_FILE);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| batch_error(&path, format!("{e} (not a batch planned by `texavatars batch plan`?)")))?;
        let b: BatchFile = serde_json::from_str(&text).map_err(|e| batch_error(&path, e))?;
        if b.version != BATCH_VERSION {
            return Err(batch_error(&path, format!("version {} (this build reads {BATCH_VERSION})", b.version)));
        }
        Ok(b)
    }
}

/// Reads `DIR/jobs/NAME/job.json`.
pub fn read_job(dir: &Path, name: &str) -> Result<JobSpec> {
    let path = job_dir(dir, name).join(JOB_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| batch_error(&path, e))?;
    let job: JobSpec = serde_json::from_str(&text).map_err(|e| batch_error(&path, e))?;
    if job.name != name {
        return Err(batch_error(&path, format!("names job {:?}, expected {name:?}", job.name)));
    }
    Ok(job)
}

/// What to plan.
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// The manifest.
    pub manifest: PathBuf,
    /// The batch directory to write.
    pub out: PathBuf,
    /// The binary the script runs when the manifest names none.
    pub default_binary: PathBuf,
}

/// A planned batch.
#[derive(Debug, Clone)]
pub struct Planned {
    /// The batch directory (absolute).
    pub dir: PathBuf,
    /// Its jobs, in array order.
    pub jobs: Vec<JobSpec>,
    /// The script to submit.
    pub script: PathBuf,
}

/// Plans (see the module docs). Reports one step per distinct dataset to `progress`.
pub fn plan(opts: &PlanOptions, progress: &mut dyn Progress) -> Result<Planned> {
    let dir = std::path::absolute(&opts.out).map_err(|e| batch_error(&opts.out, e))?;
    match std::fs::read_dir(&dir) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(batch_error(&dir, "exists and is not empty; plan into a new directory"));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(batch_error(&dir, e)),
    }
    if !sbatch::plain_path(&dir) {
        return Err(batch_error(&dir, "the batch directory's path must not hold whitespace, quotes, `%`, `$` or `\\`"));
    }
    let manifest_text = std::fs::read(&opts.manifest)
        .map_err(|e| BatchError::Manifest { path: opts.manifest.clone(), problem: e.to_string() })?;
    let manifest = Manifest::read(&opts.manifest)?;
    let base = std::path::absolute(&opts.manifest)
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."));
    let mut jobs = manifest.expand(&opts.manifest, &base)?;
    let binary = std::path::absolute(manifest.binary.as_ref().unwrap_or(&opts.default_binary))
        .map_err(|e| batch_error(&opts.default_binary, e))?;
    if !sbatch::plain_path(&binary) {
        return Err(BatchError::Manifest {
            path: opts.manifest.clone(),
            problem: format!(
                "binary {}: the path must not hold whitespace, quotes, `%`, `$` or `\\`",
                binary.display()
            ),
        });
    }
    check_datasets(&mut jobs, progress)?;
    check_vgg(&jobs)?;

    let name = manifest
        .name
        .clone()
        .unwrap_or_else(|| super::manifest::sanitize(&dir.file_name().map_or("batch".into(), |f| f.to_string_lossy())));
    let batch = BatchFile {
        version: BATCH_VERSION,
        name: name.clone(),
        binary: binary.clone(),
        jobs: jobs.iter().map(|j| j.name.clone()).collect(),
        slurm: manifest.slurm.clone(),
    };
    let parent = dir.parent().ok_or_else(|| batch_error(&dir, "has no parent directory"))?;
    std::fs::create_dir_all(parent).map_err(|e| batch_error(parent, e))?;
    let staging = parent.join(format!(
        ".{}.planning-{}",
        dir.file_name().map_or("batch".into(), |f| f.to_string_lossy()),
        std::process::id()
    ));
    let written = write_batch(&staging, &batch, &jobs, &manifest_text, &dir).and_then(|()| {
        // An empty directory may be replaced; `read_dir` above saw it empty.
        if dir.exists() {
            std::fs::remove_dir(&dir).map_err(|e| batch_error(&dir, e))?;
        }
        std::fs::rename(&staging, &dir).map_err(|e| batch_error(&dir, e))
    });
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e);
    }
    Ok(Planned { script: dir.join(SBATCH_FILE), dir, jobs })
}

fn write_batch(staging: &Path, batch: &BatchFile, jobs: &[JobSpec], manifest: &[u8], dir: &Path) -> Result<()> {
    std::fs::create_dir_all(staging.join("logs")).map_err(|e| batch_error(staging, e))?;
    write(&staging.join(BATCH_FILE), pretty(batch).as_bytes())?;
    write(&staging.join("manifest.toml"), manifest)?;
    for job in jobs {
        write(&job_dir(staging, &job.name).join(JOB_FILE), pretty(job).as_bytes())?;
    }
    let script = sbatch::script(&batch.name, jobs.len(), &batch.slurm, dir, &batch.binary);
    write(&staging.join(SBATCH_FILE), script.as_bytes())
}

fn pretty<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("batch files always serialize") + "\n"
}

/// Loads each distinct dataset once, makes the jobs' paths absolute, and checks the splits.
fn check_datasets(jobs: &mut [JobSpec], progress: &mut dyn Progress) -> Result<()> {
    let mut loaded: BTreeMap<PathBuf, std::result::Result<(PathBuf, [usize; 3]), String>> = BTreeMap::new();
    let distinct: std::collections::BTreeSet<PathBuf> = jobs.iter().map(|j| j.data.clone()).collect();
    progress.start(distinct.len() as u64);
    for data in distinct {
        progress.stage(&format!("checking {}", data.display()));
        let checked = (|| {
            let canonical = data.canonicalize().map_err(|e| format!("dataset {}: {e}", data.display()))?;
            let options = texavatars::dataset::LoadOptions { keep_images: false, threads: 0 };
            let ds = texavatars::dataset::load_with(&canonical, &options).map_err(|e| e.to_string())?;
            let s = &ds.splits;
            let counts =
                [s.train.clone(), s.novel_view.clone(), s.novel_expression.clone()].map(|sp| ds.views(&sp).len());
            Ok((canonical, counts))
        })();
        loaded.insert(data, checked);
        progress.advance(1);
    }
    for job in jobs.iter_mut() {
        let job_error = |problem: String| BatchError::Job { job: job.name.clone(), problem };
        let (canonical, [train, novel_view, novel_expression]) = loaded[&job.data].clone().map_err(job_error)?;
        if train == 0 {
            return Err(job_error(format!("dataset {}: the train split has no views", canonical.display())));
        }
        let views = |split: &str| match split {
            "train" => train,
            "novel_view" => novel_view,
            _ => novel_expression,
        };
        if job.eval_defaulted {
            job.eval.retain(|s| views(s) > 0);
        }
        if let Some(split) = job.eval.iter().find(|s| views(s) == 0) {
            return Err(job_error(format!("eval: dataset {} has no {split} views", canonical.display())));
        }
        job.data = canonical;
    }
    Ok(())
}

/// The weights the perceptual term and LPIPS load, looked up where the engine will look.
fn check_vgg(jobs: &[JobSpec]) -> Result<()> {
    let path = engine::kernels::perceptual::weights::VggWeights::default_path();
    if path.is_file() {
        return Ok(());
    }
    let needs = |j: &JobSpec| j.config.vgg_weight > 0.0 || (!j.eval.is_empty() && j.lpips_views != Some(0));
    match jobs.iter().find(|j| needs(j)) {
        Some(j) => Err(BatchError::Job {
            job: j.name.clone(),
            problem: format!(
                "needs the VGG16 weights (perceptual term or LPIPS), not found at {} (scripts/provision_vgg16.sh \
                 writes them; TEXAVATARS_VGG16 names another file); or set lpips_views = 0 and vgg_weight = 0",
                path.display()
            ),
        }),
        None => Ok(()),
    }
}
