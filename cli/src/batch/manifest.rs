//! The batch manifest (TOML) and its expansion into jobs.
//!
//! ```toml
//! name = "nersemble"                  # Slurm job name (default: the batch directory's name)
//! binary = "/opt/texavatars/bin/texavatars"   # on the nodes (default: the planning binary)
//!
//! [slurm]                             # every field optional
//! gpus = 1                            # --gres=gpu:N (default 1; 0: no GPU request)
//! cpus = 4                            # --cpus-per-task
//! mem = "32G"                         # --mem
//! time = "04:00:00"                   # --time
//! partition = "gpu"                   # --partition
//! max_parallel = 8                    # --array=0-(N-1)%8
//! signal_seconds = 120                # --signal=B:TERM@120: SIGTERM this long before the time limit
//! extra = ["--account=lab"]           # more #SBATCH lines
//!
//! [defaults]                          # job settings every entry below starts from
//! preset = "paper"                    # or "small"
//! iterations = 600000
//! config = { vgg_weight = 0.01 }      # laid over the preset (the fields of config.json)
//! eval = ["novel_view", "novel_expression"]   # splits evaluated after training
//! eval_views = 0                      # at most this many views per split (0: all)
//! lpips_views = 16                    # LPIPS on at most this many of them (default: all)
//! checkpoint_every = 500
//! log_every = 10
//!
//! [[job]]                             # one job
//! name = "subject-017"
//! data = "/data/nersemble/017"        # relative paths are from the manifest's folder
//! iterations = 300000                 # any job setting, over [defaults]
//!
//! [[subjects]]                        # one job per dataset folder under `root`
//! root = "/data/nersemble"            # each subfolder holding a dataset.json
//! prefix = "s"                        # job names: prefix + folder name
//!
//! [[sweep]]                           # the cross product of its axes, per dataset
//! name = "lr"
//! data = ["/data/017", "/data/018"]   # one dataset or several
//! axes = { lr_decoders = [3e-4, 6e-4], "model.r" = [256, 512] }   # config fields; dots for nested
//! ```
//!
//! Sweep jobs are named `NAME[-DATASET]-FIELD=VALUE-...` (the dataset's folder name only when
//! the sweep has several; axes in sorted order). Job settings are applied in this order: the
//! preset, `[defaults].config`, the entry's `config`, `iterations`, then a sweep's point.
//! Unknown fields anywhere are refused, naming the field; so are unknown presets and splits,
//! malformed `sbatch` values and job names outside `[A-Za-z0-9._=+-]`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use texavatars::model::config::TrainConfig;

use super::{BatchError, Result};

/// The splits a job may evaluate (`texavatars eval --split`).
pub use texavatars::train::eval::SPLITS;

/// The manifest as written (entries are checked by [`Manifest::expand`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Slurm job name.
    pub name: Option<String>,
    /// The `texavatars` binary the nodes run.
    pub binary: Option<PathBuf>,
    /// `sbatch` resources.
    #[serde(default)]
    pub slurm: SlurmSpec,
    #[serde(default)]
    defaults: toml::Table,
    #[serde(default)]
    job: Vec<toml::Table>,
    #[serde(default)]
    subjects: Vec<toml::Table>,
    #[serde(default)]
    sweep: Vec<toml::Table>,
}

/// What each array task asks Slurm for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmSpec {
    /// GPUs per task (`--gres=gpu:N`; 0: none).
    pub gpus: u32,
    /// `--cpus-per-task`.
    pub cpus: Option<u32>,
    /// `--mem`, e.g. `32G`.
    pub mem: Option<String>,
    /// `--time`, e.g. `04:00:00` or `1-12:00:00`.
    pub time: Option<String>,
    /// `--partition`.
    pub partition: Option<String>,
    /// At most this many tasks at once (`--array=...%N`).
    pub max_parallel: Option<u32>,
    /// `--signal=B:TERM@S`: seconds before the time limit the task is told to stop.
    pub signal_seconds: u32,
    /// More `#SBATCH` options, each starting with `--`.
    pub extra: Vec<String>,
}

impl Default for SlurmSpec {
    fn default() -> Self {
        Self {
            gpus: 1,
            cpus: None,
            mem: None,
            time: None,
            partition: None,
            max_parallel: None,
            signal_seconds: 120,
            extra: Vec::new(),
        }
    }
}

/// One job, resolved: what `batch run` trains and evaluates (`DIR/jobs/NAME/job.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// The job's name (its directory under `DIR/jobs`).
    pub name: String,
    /// Where the job came from in the manifest (for messages).
    pub origin: String,
    /// The dataset directory (absolute once planned).
    pub data: PathBuf,
    /// The preset the configuration started from.
    pub preset: String,
    /// The resolved training configuration.
    pub config: TrainConfig,
    /// Splits evaluated after training, in order.
    pub eval: Vec<String>,
    /// `eval` was not given: the planner keeps those of [`DEFAULT_EVAL`] the dataset has.
    #[serde(skip)]
    pub eval_defaulted: bool,
    /// At most this many views per evaluated split (0: all).
    pub eval_views: usize,
    /// LPIPS on at most this many of them (`None`: all).
    pub lpips_views: Option<usize>,
    /// `train --checkpoint-every`.
    pub checkpoint_every: u32,
    /// `train --log-every`.
    pub log_every: u32,
}

/// The settings every entry may give (over `[defaults]`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct Settings {
    preset: Option<String>,
    iterations: Option<u32>,
    config: Option<toml::Table>,
    eval: Option<Vec<String>>,
    eval_views: Option<usize>,
    lpips_views: Option<usize>,
    checkpoint_every: Option<u32>,
    log_every: Option<u32>,
}

/// The defaults' settings with an entry's laid over them; `config` keeps both layers.
struct Layered {
    settings: Settings,
    config_layers: Vec<toml::Table>,
}

fn layer(defaults: &Settings, entry: Settings) -> Layered {
    let config_layers = defaults.config.iter().chain(entry.config.iter()).cloned().collect();
    let settings = Settings {
        preset: entry.preset.or_else(|| defaults.preset.clone()),
        iterations: entry.iterations.or(defaults.iterations),
        config: None,
        eval: entry.eval.or_else(|| defaults.eval.clone()),
        eval_views: entry.eval_views.or(defaults.eval_views),
        lpips_views: entry.lpips_views.or(defaults.lpips_views),
        checkpoint_every: entry.checkpoint_every.or(defaults.checkpoint_every),
        log_every: entry.log_every.or(defaults.log_every),
    };
    Layered { settings, config_layers }
}

/// The most jobs one `[[sweep]]` may expand to (its datasets times the values of each axis).
pub const MAX_SWEEP_JOBS: usize = 10_000;

/// Evaluated when `eval` is not given: those of these the dataset has views of (checked when
/// planned).
pub const DEFAULT_EVAL: [&str; 2] = ["novel_view", "novel_expression"];

impl Manifest {
    /// Reads and parses `path` (entries unchecked).
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| manifest_error(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses manifest text (`path` names it in errors; entries unchecked, as [`Manifest::read`]).
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let m: Manifest = toml::from_str(text).map_err(|e| manifest_error(path, e))?;
        m.slurm.check().map_err(|p| manifest_error(path, format!("[slurm]: {p}")))?;
        if let Some(name) = &m.name {
            check_name(name).map_err(|p| manifest_error(path, format!("name: {p}")))?;
        }
        Ok(m)
    }

    /// Every job of the manifest, resolved and checked (except the datasets themselves, which
    /// [`super::plan`] loads): names unique, settings known, configurations that build. Relative
    /// dataset paths are taken from `base` (the manifest's folder).
    pub fn expand(&self, path: &Path, base: &Path) -> Result<Vec<JobSpec>> {
        let defaults = settings(self.defaults.clone()).map_err(|p| manifest_error(path, format!("[defaults]: {p}")))?;
        let mut jobs = Vec::new();
        for (i, entry) in self.job.iter().enumerate() {
            let at = format!("[[job]] {}", i + 1);
            let mut entry = entry.clone();
            let name = take_string(&mut entry, "name").map_err(|p| manifest_error(path, format!("{at}: {p}")))?;
            let data = take_string(&mut entry, "data").map_err(|p| manifest_error(path, format!("{at}: {p}")))?;
            let s = settings(entry).map_err(|p| manifest_error(path, format!("{at} ({name:?}): {p}")))?;
            jobs.push(resolve(&name, &at, base.join(data), &layer(&defaults, s), &[])?);
        }
        for (i, entry) in self.subjects.iter().enumerate() {
            let at = format!("[[subjects]] {}", i + 1);
            let err = |p: String| manifest_error(path, format!("{at}: {p}"));
            let mut entry = entry.clone();
            let root = base.join(take_string(&mut entry, "root").map_err(err)?);
            let prefix = match entry.remove("prefix") {
                Some(toml::Value::String(s)) => s,
                Some(other) => return Err(err(format!("prefix: expected a string, found {}", other.type_str()))),
                None => String::new(),
            };
            let layered = layer(&defaults, settings(entry).map_err(err)?);
            let subjects = dataset_folders(&root).map_err(err)?;
            if subjects.is_empty() {
                return Err(err(format!("{}: no dataset folders (with a dataset.json) in it", root.display())));
            }
            for (folder, data) in subjects {
                jobs.push(resolve(&format!("{prefix}{folder}"), &at, data, &layered, &[])?);
            }
        }
        for (i, entry) in self.sweep.iter().enumerate() {
            let at = format!("[[sweep]] {}", i + 1);
            let err = |p: String| manifest_error(path, format!("{at}: {p}"));
            let mut entry = entry.clone();
            let name = take_string(&mut entry, "name").map_err(err)?;
            let data = match entry.remove("data") {
                Some(toml::Value::String(s)) => vec![s],
                Some(toml::Value::Array(a)) if !a.is_empty() => a
                    .into_iter()
                    .map(|v| v.as_str().map(str::to_string).ok_or("data: expected strings".to_string()))
                    .collect::<std::result::Result<_, _>>()
                    .map_err(err)?,
                Some(_) => return Err(err("data: expected a path or a non-empty list of paths".into())),
                None => return Err(err("missing field `data`".into())),
            };
            let axes = match entry.remove("axes") {
                Some(toml::Value::Table(t)) if !t.is_empty() => t,
                Some(_) => return Err(err("axes: expected a table of `field = [values]`".into())),
                None => return Err(err("missing field `axes`".into())),
            };
            let mut points: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
            // The product is counted before it is built: a few short axes can ask for more jobs
            // than memory holds.
            let mut product = data.len();
            for (field, values) in &axes {
                let toml::Value::Array(values) = values else {
                    return Err(err(format!("axes.{field}: expected a list of values")));
                };
                if values.is_empty() {
                    return Err(err(format!("axes.{field}: no values")));
                }
                product = product.saturating_mul(values.len());
                if product > MAX_SWEEP_JOBS {
                    return Err(err(format!(
                        "axes: the datasets times the values of every axis give over {MAX_SWEEP_JOBS} jobs"
                    )));
                }
                points = points
                    .into_iter()
                    .flat_map(|p| {
                        values.iter().map(move |v| {
                            let mut p = p.clone();
                            p.push((field.clone(), v.clone()));
                            p
                        })
                    })
                    .collect();
            }
            let layered = layer(&defaults, settings(entry).map_err(err)?);
            let several = data.len() > 1;
            for d in &data {
                let data = base.join(d);
                let folder = data.file_name().map_or_else(|| d.clone(), |f| f.to_string_lossy().into_owned());
                for point in &points {
                    let mut job = name.clone();
                    if several {
                        job += &format!("-{folder}");
                    }
                    for (field, value) in point {
                        job += &format!("-{field}={}", value_text(value));
                    }
                    jobs.push(resolve(&sanitize(&job), &format!("{at} ({name:?})"), data.clone(), &layered, point)?);
                }
            }
        }
        if jobs.is_empty() {
            return Err(manifest_error(path, "no jobs: give [[job]], [[subjects]] or [[sweep]] entries"));
        }
        let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
        for j in &jobs {
            if let Some(first) = seen.insert(&j.name, &j.origin) {
                return Err(BatchError::Job {
                    job: j.name.clone(),
                    problem: format!("the name is used twice ({first} and {}); job names must be unique", j.origin),
                });
            }
        }
        Ok(jobs)
    }
}

fn manifest_error(path: &Path, problem: impl std::fmt::Display) -> BatchError {
    BatchError::Manifest { path: path.to_path_buf(), problem: problem.to_string().trim_end().to_string() }
}

fn settings(table: toml::Table) -> std::result::Result<Settings, String> {
    Settings::deserialize(toml::Value::Table(table)).map_err(|e| e.message().trim_end().to_string())
}

fn take_string(entry: &mut toml::Table, key: &str) -> std::result::Result<String, String> {
    match entry.remove(key) {
        Some(toml::Value::String(s)) => Ok(s),
        Some(other) => Err(format!("{key}: expected a string, found {}", other.type_str())),
        None => Err(format!("missing field `{key}`")),
    }
}

/// `(folder name, path)` of every subfolder of `root` holding a dataset manifest, by name.
fn dataset_folders(root: &Path) -> std::result::Result<Vec<(String, PathBuf)>, String> {
    let entries = std::fs::read_dir(root).map_err(|e| format!("{}: {e}", root.display()))?;
    let mut out = Vec::new();
    for e in entries {
        let e = e.map_err(|e| format!("{}: {e}", root.display()))?;
        if e.path().join(data::dataset::MANIFEST).is_file() {
            out.push((e.file_name().to_string_lossy().into_owned(), e.path()));
        }
    }
    out.sort();
    Ok(out)
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Characters a job name may hold: it names a directory and appears in Slurm's logs.
fn allowed(c: char) -> bool {
    c.is_ascii_alphanumeric() || "._=+-".contains(c)
}

pub(super) fn sanitize(name: &str) -> String {
    name.chars().map(|c| if allowed(c) { c } else { '_' }).collect()
}

fn check_name(name: &str) -> std::result::Result<(), String> {
    if name.is_empty() || name.len() > 128 {
        return Err(format!("{name:?}: a name has 1 to 128 characters"));
    }
    if name.starts_with('.') || !name.chars().all(allowed) {
        return Err(format!("{name:?}: a name uses only A-Z a-z 0-9 . _ = + - and does not start with '.'"));
    }
    Ok(())
}

/// One job from its layered settings and sweep point.
fn resolve(
    name: &str,
    origin: &str,
    data: PathBuf,
    layered: &Layered,
    point: &[(String, toml::Value)],
) -> Result<JobSpec> {
    let job_error = |problem: String| BatchError::Job { job: name.to_string(), problem };
    check_name(name).map_err(job_error)?;
    let s = &layered.settings;
    let preset = s.preset.clone().unwrap_or_else(|| "paper".into());
    let mut config = TrainConfig::preset(&preset)
        .ok_or_else(|| job_error(format!("preset: unknown preset {preset:?} (paper, small)")))?;
    for table in &layered.config_layers {
        config = over(&config, &serde_json::to_value(table).map_err(|e| job_error(e.to_string()))?)
            .map_err(|e| job_error(format!("config: {e}")))?;
    }
    if let Some(n) = s.iterations {
        config.iterations = n;
    }
    if !point.is_empty() {
        let mut patch = serde_json::Value::Object(Default::default());
        for (field, value) in point {
            let value = serde_json::to_value(value).map_err(|e| job_error(e.to_string()))?;
            nest(&mut patch, field, value);
        }
        config = over(&config, &patch).map_err(|e| job_error(format!("sweep point: {e}")))?;
    }
    if config.iterations == 0 {
        return Err(job_error("iterations: must be at least 1".into()));
    }
    let eval = match &s.eval {
        Some(splits) => {
            for (i, split) in splits.iter().enumerate() {
                if !SPLITS.contains(&split.as_str()) {
                    return Err(job_error(format!("eval: unknown split {split:?} (one of {})", SPLITS.join(", "))));
                }
                if splits[..i].contains(split) {
                    return Err(job_error(format!("eval: {split:?} is listed twice")));
                }
            }
            splits.clone()
        }
        None => DEFAULT_EVAL.iter().map(|s| s.to_string()).collect(),
    };
    Ok(JobSpec {
        name: name.to_string(),
        origin: origin.to_string(),
        data,
        preset,
        config,
        eval,
        eval_defaulted: s.eval.is_none(),
        eval_views: s.eval_views.unwrap_or(0),
        lpips_views: s.lpips_views,
        checkpoint_every: s.checkpoint_every.unwrap_or(500),
        log_every: s.log_every.unwrap_or(10).max(1),
    })
}

fn over(base: &TrainConfig, patch: &serde_json::Value) -> texavatars::Result<TrainConfig> {
    TrainConfig::from_json_over(base, &patch.to_string())
}

/// Sets `a.b.c = value` in a JSON object.
fn nest(object: &mut serde_json::Value, dotted: &str, value: serde_json::Value) {
    let mut at = object;
    let mut parts = dotted.split('.').peekable();
    while let Some(part) = parts.next() {
        let map = at.as_object_mut().expect("built from objects only");
        if parts.peek().is_none() {
            map.insert(part.to_string(), value);
            return;
        }
        at = map.entry(part.to_string()).or_insert_with(|| serde_json::Value::Object(Default::default()));
        if !at.is_object() {
            *at = serde_json::Value::Object(Default::default());
        }
    }
}

impl SlurmSpec {
    /// Refuses values `sbatch` would reject or that would break the script's lines.
    pub(crate) fn check(&self) -> std::result::Result<(), String> {
        let plain = |field: &str, v: &str, ok: &dyn Fn(char) -> bool, what: &str| {
            if v.is_empty() || !v.chars().all(ok) {
                Err(format!("{field} = {v:?}: expected {what}"))
            } else {
                Ok(())
            }
        };
        if let Some(mem) = &self.mem {
            let digits = mem.trim_end_matches(['K', 'M', 'G', 'T']);
            plain("mem", mem, &|c| c.is_ascii_alphanumeric(), "a size such as 32G")?;
            if digits.is_empty() || !digits.chars().all(|c| c.is_ascii_digit()) || mem.len() - digits.len() > 1 {
                return Err(format!("mem = {mem:?}: expected a size such as 32G (digits, then K, M, G or T)"));
            }
        }
        if let Some(time) = &self.time {
            plain(
                "time",
                time,
                &|c| c.is_ascii_digit() || c == ':' || c == '-',
                "a Slurm time such as 04:00:00 or 1-12:00:00",
            )?;
        }
        if let Some(p) = &self.partition {
            plain("partition", p, &|c| c.is_ascii_alphanumeric() || "._-,".contains(c), "a partition name")?;
        }
        if self.cpus == Some(0) || self.max_parallel == Some(0) {
            return Err("cpus and max_parallel must be at least 1".into());
        }
        if self.signal_seconds > 65535 {
            return Err(format!("signal_seconds = {}: Slurm takes at most 65535", self.signal_seconds));
        }
        for e in &self.extra {
            if !e.starts_with("--") || e.contains(['\n', '\r']) {
                return Err(format!("extra: {e:?}: each is one sbatch option, starting with --"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn expand(text: &str) -> Result<Vec<JobSpec>> {
        let m: Manifest = toml::from_str(text).map_err(|e| manifest_error(Path::new("m.toml"), e.message()))?;
        m.expand(Path::new("m.toml"), Path::new("/base"))
    }

    #[test]
    fn sweeps_expand_to_the_cross_product_with_named_points() {
        let jobs = expand(
            r#"
            [defaults]
            preset = "small"
            iterations = 7
            [[sweep]]
            name = "lr"
            data = ["a", "b"]
            axes = { lr_decoders = [0.001, 0.002], "init.seed" = [1, 2] }
            "#,
        )
        .unwrap();
        let names: Vec<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "lr-a-init.seed=1-lr_decoders=0.001",
                "lr-a-init.seed=1-lr_decoders=0.002",
                "lr-a-init.seed=2-lr_decoders=0.001",
                "lr-a-init.seed=2-lr_decoders=0.002",
                "lr-b-init.seed=1-lr_decoders=0.001",
                "lr-b-init.seed=1-lr_decoders=0.002",
                "lr-b-init.seed=2-lr_decoders=0.001",
                "lr-b-init.seed=2-lr_decoders=0.002",
            ]
        );
        let last = jobs.last().unwrap();
        assert_eq!((last.config.lr_decoders, last.config.init.seed, last.config.iterations), (0.002, 2, 7));
        assert_eq!(last.data, Path::new("/base/b"));
        assert_eq!(last.config.g, TrainConfig::small().g, "the rest stays the preset's");
    }

    #[test]
    fn an_ablation_study_is_a_sweep_of_the_switches() {
        let jobs = expand(
            r#"
            [[sweep]]
            name = "ablation"
            data = "subject"
            preset = "small"
            axes = { sampling = ["global_uv", "local_uv"], emotion_code = [true, false] }
            "#,
        )
        .unwrap();
        let names: Vec<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "ablation-emotion_code=true-sampling=global_uv",
                "ablation-emotion_code=true-sampling=local_uv",
                "ablation-emotion_code=false-sampling=global_uv",
                "ablation-emotion_code=false-sampling=local_uv",
            ]
        );
        use texavatars::model::config::Sampling;
        assert_eq!((jobs[1].config.sampling, jobs[2].config.emotion_code), (Sampling::LocalUv, false));
        refused(
            "[[sweep]]\nname = \"s\"\ndata = \"x\"\naxes = { sampling = [\"uv\"] }",
            &["unknown variant `uv`", "global_uv", "local_uv"],
        );
    }

    #[test]
    fn entry_settings_lie_over_the_defaults_and_configs_merge() {
        let jobs = expand(
            r#"
            [defaults]
            preset = "small"
            iterations = 5
            config = { vgg_weight = 0.5, g = 32 }
            eval = ["novel_view"]
            [[job]]
            name = "one"
            data = "/d/one"
            config = { g = 16 }
            eval = ["train", "novel_expression"]
            lpips_views = 0
            [[job]]
            name = "two"
            data = "two"
            iterations = 9
            "#,
        )
        .unwrap();
        let (one, two) = (&jobs[0], &jobs[1]);
        assert_eq!((one.config.g, one.config.vgg_weight, one.config.iterations), (16, 0.5, 5));
        assert_eq!(one.eval, ["train", "novel_expression"]);
        assert_eq!(one.lpips_views, Some(0));
        assert_eq!((two.config.g, two.config.iterations, two.lpips_views), (32, 9, None));
        assert_eq!(two.eval, ["novel_view"]);
        assert_eq!(two.data, Path::new("/base/two"));
        assert_eq!((two.checkpoint_every, two.log_every, two.eval_views), (500, 10, 0));
    }

    fn refused(text: &str, words: &[&str]) {
        let e = expand(text).expect_err("refused").to_string();
        assert!(words.iter().all(|w| e.contains(w)), "{e}");
    }

    #[test]
    fn bad_manifests_are_refused_naming_the_problem() {
        refused("[[job]]\nname = \"a\"\ndata = \"x\"\nconfig = { gg = 3 }", &["job \"a\"", "gg"]);
        refused("[[job]]\nname = \"a\"\ndata = \"x\"\nitrations = 3", &["[[job]] 1", "itrations"]);
        refused("[[job]]\nname = \"a\"\ndata = \"x\"\npreset = \"big\"", &["big", "paper, small"]);
        refused("[[job]]\nname = \"a\"\ndata = \"x\"\neval = [\"test\"]", &["test", "novel_view"]);
        refused(
            "[[job]]\nname = \"a\"\ndata = \"x\"\n[[job]]\nname = \"a\"\ndata = \"y\"",
            &["job \"a\"", "twice", "[[job]] 1", "[[job]] 2"],
        );
        refused("[[job]]\nname = \"a b\"\ndata = \"x\"", &["a b", "A-Z"]);
        refused("[[job]]\ndata = \"x\"", &["[[job]] 1", "name"]);
        refused("[[sweep]]\nname = \"s\"\ndata = \"x\"\naxes = { g = [] }", &["axes.g", "no values"]);
        refused("[[sweep]]\nname = \"s\"\ndata = \"x\"\naxes = { gee = [1] }", &["gee"]);
        refused("", &["no jobs"]);
        refused("[[job]]\nname = \"a\"\ndata = \"x\"\niterations = 0", &["iterations"]);
    }

    #[test]
    fn slurm_values_are_checked() {
        let bad = [
            SlurmSpec { mem: Some("32 G".into()), ..Default::default() },
            SlurmSpec { mem: Some("G".into()), ..Default::default() },
            SlurmSpec { time: Some("4h".into()), ..Default::default() },
            SlurmSpec { extra: vec!["-A lab".into()], ..Default::default() },
            SlurmSpec { extra: vec!["--a\n#SBATCH --b".into()], ..Default::default() },
            SlurmSpec { cpus: Some(0), ..Default::default() },
            SlurmSpec { signal_seconds: 70000, ..Default::default() },
        ];
        for s in bad {
            assert!(s.check().is_err(), "{s:?}");
        }
        let good =
            SlurmSpec { mem: Some("32G".into()), time: Some("1-12:00:00".into()), cpus: Some(4), ..Default::default() };
        good.check().unwrap();
    }
}
