//! The avatar file: one safetensors file (opens in Python's `safetensors`) holding a trained
//! avatar, written atomically ([`AvatarFile::write`]) and checked field by field when read
//! ([`AvatarFile::read`]).
//!
//! Tensors (little-endian, row-major):
//! - `decoder.<layer>.weight`: the weight-norm direction `v` — linear `[out, in]`, 3×3 conv
//!   `[out, in, 3, 3]`, 4×4 transposed conv `[in, out, 4, 4]` (PyTorch's layouts);
//!   `decoder.<layer>.gain` `[out]`; `decoder.<layer>.bias` `[out]`, or `[out, H, W]` for the
//!   transposed convs' untied biases. Layers as `avatar::presets` names them
//!   (`exp2code`, `geometry.*`, `appearance.*`, `view.*`); `w = g · v / ‖v‖` per output channel;
//! - `template.vertices` F32 `[V, 3]`, `template.faces` I32 `[F, 3]`, `template.uvs` F32
//!   `[U, 2]`, `template.face_uvs` I32 `[F, 3]` (per-corner indices into `uvs`);
//! - `uv.sample_points` F32 `[N, 2]`: the kept sample points of the `G` grid in `[−1, 1]`.
//!   The UV tables are rebuilt from the template when read, and must give exactly these
//!   points (bit for bit), so a file is never rendered with other tables than it trained with;
//! - `background` F32 `[3]`;
//! - optional, when the avatar's dataset had a FLAME identity (its meshes are FLAME fits):
//!   `flame.shape` F64 `[S]` and `flame.static_offset` F64 `[V, 3]` (only with the shape). These
//!   are the subject's own coefficients, not FLAME itself (the licence-gated model file stays
//!   the user's): with a model file they let FLAME parameters drive the avatar in its own shape.
//!
//! Metadata (strings): `format` = `texavatars-avatar`, `version` ([`FORMAT_VERSION`]),
//! `forward_config` (JSON [`ForwardConfig`]), `cameras` (JSON list of the training cameras at
//! the dataset's resolution, [`Camera`]), `downscale` (training resolution divisor),
//! `iteration`, `training_config` (the resolved training configuration, JSON, informational),
//! `filter_cameras` (only with `antialias = "mip"`: JSON list of the ids of the cameras the 3D
//! filter's sampling rates are taken over, the training split's; a `mip` file without it is
//! refused) and `data_crc32`: CRC-32 over every tensor's name and bytes in name order, so a damaged
//! payload is refused rather than rendered.
//!
//! Reading refuses, naming the tensor or field: a file that is not safetensors or is
//! truncated, another format or version, a checksum mismatch, a missing, unexpected or
//! misshapen tensor, a non-finite value, face indices out of range, a configuration the
//! decoders cannot be built from, or one past the caps on what the metadata (not covered by
//! the CRC) may size before the tensors are compared: `R`, `G` ≤ [`MAX_GRID_SIDE`], widths ≤
//! [`MAX_WIDTH`], ≤ [`MAX_LAYERS`] per list, decoder parameters no more than the file's bytes
//! hold, and cameras with finite intrinsics and sides in `downscale..=`[`MAX_IMAGE_SIDE`] (the renderer's).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use engine::kernels::nn::stack::StackSpec;

use crate::presets::TexAvatarsStacks;
use engine::kernels::nn::{LayerKind, LayerShape};
use engine::kernels::texel::uv_raster::{SampleGrid, UvRaster};
use safetensors::{Dtype, SafeTensors};

use data::flame::FlameIdentity;

use crate::camera::{project_camera, Camera};
use crate::error::{AvatarError, Result};
use crate::model::ForwardConfig;
use crate::template::{uv_tables, Template};
use crate::MAX_IMAGE_SIDE;

/// The `format` metadata value.
pub const FORMAT_NAME: &str = "texavatars-avatar";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// A trained avatar in memory (see the module docs for the file layout).
#[derive(Debug, Clone, PartialEq)]
pub struct AvatarFile {
    /// Decoder sizes, sample grid, bin capacity.
    pub config: ForwardConfig,
    /// The template mesh and UV layout.
    pub template: Template,
    /// Decoder parameters, flat in the stack's layout (`StackSpec::param_layout`).
    pub params: Vec<f32>,
    /// Background colour the avatar was trained over.
    pub background: [f32; 3],
    /// The training cameras, dataset order, at the dataset's resolution.
    pub cameras: Vec<Camera>,
    /// Training resolution divisor.
    pub downscale: u32,
    /// Adam steps the parameters took.
    pub iteration: u64,
    /// The resolved training configuration (informational).
    pub training_config: serde_json::Value,
    /// The subject's FLAME identity, when its dataset had one.
    pub flame: Option<FlameIdentity>,
    /// `antialias = "mip"` only: the ids of the training split's cameras, which the 3D filter's
    /// sampling rates are taken over (at training resolution).
    pub filter_cameras: Option<Vec<String>>,
}

/// The decoder stack of `config`.
pub fn stack_spec(config: &ForwardConfig) -> StackSpec {
    StackSpec::texavatars(&config.model_config(0.0, 0.0))
}

/// `(suffix, shape, offset within the layer's [v | g | b])` of each parameter tensor of a layer.
fn layer_tensors(shape: &LayerShape) -> [(&'static str, Vec<usize>, usize, usize); 3] {
    let (i, o, k) = (shape.in_channels, shape.out_channels, shape.ksize());
    let weight = match shape.kind {
        LayerKind::Linear => vec![o, i],
        LayerKind::Conv3x3 { .. } => vec![o, i, k, k],
        LayerKind::ConvTranspose4x4 => vec![i, o, k, k],
    };
    let bias = if shape.untied_bias() { vec![o, shape.out_height(), shape.out_width()] } else { vec![o] };
    [
        ("weight", weight, 0, shape.weight_len()),
        ("gain", vec![o], shape.gain_offset(), o),
        ("bias", bias, shape.bias_offset(), shape.bias_len()),
    ]
}

/// An owned tensor before serialization.
struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn f64_bytes(v: impl IntoIterator<Item = f64>) -> Vec<u8> {
    v.into_iter().flat_map(f64::to_le_bytes).collect()
}

fn i32_bytes(v: impl IntoIterator<Item = u32>) -> Vec<u8> {
    v.into_iter().flat_map(|x| (x as i32).to_le_bytes()).collect()
}

fn crc_of<'a>(tensors: impl Iterator<Item = (&'a str, &'a [u8])>) -> u32 {
    let mut crc = crc32fast::Hasher::new();
    for (name, bytes) in tensors {
        crc.update(name.as_bytes());
        crc.update(bytes);
    }
    crc.finalize()
}

impl AvatarFile {
    fn tensors(&self) -> BTreeMap<String, Owned> {
        let mut out = BTreeMap::new();
        let spec = stack_spec(&self.config);
        let (offsets, _, _) = spec.param_layout();
        for (layer, &base) in spec.layers.iter().zip(&offsets) {
            for (suffix, shape, at, len) in layer_tensors(&layer.shape) {
                let bytes = f32_bytes(self.params[base + at..base + at + len].iter().copied());
                out.insert(format!("decoder.{}.{suffix}", layer.name), Owned { dtype: Dtype::F32, shape, bytes });
            }
        }
        let t = &self.template;
        let mut put = |name: &str, dtype, shape: Vec<usize>, bytes| {
            out.insert(name.to_string(), Owned { dtype, shape, bytes });
        };
        put(
            "template.vertices",
            Dtype::F32,
            vec![t.positions.len(), 3],
            f32_bytes(t.positions.iter().flatten().copied()),
        );
        put("template.faces", Dtype::I32, vec![t.faces.len(), 3], i32_bytes(t.faces.iter().flatten().copied()));
        put("template.uvs", Dtype::F32, vec![t.uvs.len(), 2], f32_bytes(t.uvs.iter().flatten().copied()));
        put(
            "template.face_uvs",
            Dtype::I32,
            vec![t.face_uvs.len(), 3],
            i32_bytes(t.face_uvs.iter().flatten().copied()),
        );
        let (_, grid) = uv_tables(t, self.config.model.r, self.config.g, self.config.min_coverage);
        put(
            "uv.sample_points",
            Dtype::F32,
            vec![grid.points.len(), 2],
            f32_bytes(grid.points.iter().flatten().copied()),
        );
        put("background", Dtype::F32, vec![3], f32_bytes(self.background));
        if let Some(id) = &self.flame {
            put("flame.shape", Dtype::F64, vec![id.shape.len()], f64_bytes(id.shape.iter().copied()));
            if let Some(o) = &id.static_offset {
                put("flame.static_offset", Dtype::F64, vec![o.len(), 3], f64_bytes(o.iter().flatten().copied()));
            }
        }
        out
    }

    /// The file's bytes. Panics (caller bug) when `params` does not have the stack's length.
    pub fn to_bytes(&self) -> Vec<u8> {
        let spec = stack_spec(&self.config);
        assert_eq!(self.params.len(), spec.param_layout().2, "parameter vector of the avatar's decoder stack");
        let tensors = self.tensors();
        let crc = crc_of(tensors.iter().map(|(n, t)| (n.as_str(), &t.bytes[..])));
        let mut metadata: BTreeMap<&str, String> = [
            ("format", FORMAT_NAME.to_string()),
            ("version", FORMAT_VERSION.to_string()),
            ("forward_config", to_json(&self.config)),
            ("cameras", to_json(&self.cameras)),
            ("downscale", self.downscale.to_string()),
            ("iteration", self.iteration.to_string()),
            ("training_config", self.training_config.to_string()),
            ("data_crc32", format!("{crc:08x}")),
        ]
        .into_iter()
        .collect();
        if let Some(ids) = &self.filter_cameras {
            metadata.insert("filter_cameras", to_json(ids));
        }
        serialize(&tensors, &metadata)
    }

    /// The 3D filter's cameras at training resolution (`antialias = "mip"`; empty otherwise).
    pub fn filter_project_cameras(&self) -> Vec<engine::kernels::splat::ProjectCamera> {
        let ids = self.filter_cameras.iter().flatten();
        ids.filter_map(|id| self.cameras.iter().find(|c| &c.id == id))
            .map(|c| project_camera(c, self.downscale))
            .collect()
    }

    /// The training camera `id` at the training resolution (the dataset's over
    /// [`AvatarFile::downscale`]), as a renderer of [`AvatarFile::training_size`] takes it.
    pub fn training_camera(&self, id: &str) -> Option<Camera> {
        let c = self.cameras.iter().find(|c| c.id == id)?;
        let p = project_camera(c, self.downscale);
        Some(Camera { width: p.width, height: p.height, fx: p.fx, fy: p.fy, cx: p.cx, cy: p.cy, ..c.clone() })
    }

    /// The training image size `(width, height)` (of the first training camera).
    pub fn training_size(&self) -> Option<(u32, u32)> {
        let c = self.cameras.first()?;
        Some((c.width / self.downscale, c.height / self.downscale))
    }

    /// Writes the file atomically (a temporary sibling, then a rename): an existing file of
    /// that name is replaced only by a complete one.
    pub fn write(&self, path: &Path) -> Result<()> {
        crate::write_atomic(path, &self.to_bytes())
            .map_err(|source| AvatarError::Io { path: path.display().to_string(), source })
    }

    /// Reads and checks a file (module docs).
    pub fn read(path: &Path) -> Result<Self> {
        Ok(Self::read_with_tables(path)?.0)
    }

    /// [`AvatarFile::read`], with the UV tables the check rebuilt.
    pub(crate) fn read_with_tables(path: &Path) -> Result<(Self, UvRaster, SampleGrid)> {
        let bytes =
            std::fs::read(path).map_err(|source| AvatarError::Io { path: path.display().to_string(), source })?;
        Self::decode(&bytes, path)
    }

    /// Checks and decodes `bytes`; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        Ok(Self::decode(bytes, path)?.0)
    }

    fn decode(bytes: &[u8], path: &Path) -> Result<(Self, UvRaster, SampleGrid)> {
        let p = path.display().to_string();
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| AvatarError::Malformed { path: p.clone(), message: format!("{e:?}") })?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| AvatarError::Malformed { path: p.clone(), message: format!("{e:?}") })?;
        let empty = HashMap::new();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let reader = Reader { path: &p, st: &st, meta };
        if reader.field("format")? != FORMAT_NAME {
            return Err(reader.field_error("format", format!("is {:?}, not {FORMAT_NAME:?}", meta["format"])));
        }
        let version = reader.field("version")?;
        if version != FORMAT_VERSION.to_string() {
            return Err(AvatarError::Version {
                path: p.clone(),
                found: version.to_string(),
                supported: FORMAT_VERSION,
            });
        }
        let mut names: Vec<String> = st.names().into_iter().cloned().collect();
        names.sort();
        let crc = crc_of(names.iter().map(|n| (n.as_str(), st.tensor(n).expect("listed").data())));
        let stored = reader.field("data_crc32")?;
        if stored != format!("{crc:08x}") {
            return Err(AvatarError::Malformed {
                path: p.clone(),
                message: format!("corrupt tensor data: CRC-32 {crc:08x}, the file says {stored}"),
            });
        }
        let config: ForwardConfig = reader.json("forward_config")?;
        config.check().map_err(|e| reader.field_error("forward_config", e.0))?;
        check_caps(&config).map_err(|e| reader.field_error("forward_config", e))?;
        let cameras: Vec<Camera> = reader.json("cameras")?;
        let number = |field: &str| {
            reader
                .field(field)?
                .parse::<u64>()
                .map_err(|e| reader.field_error(field, format!("not a whole number: {e}")))
        };
        let downscale = u32::try_from(number("downscale")?).unwrap_or(0);
        if downscale == 0 {
            return Err(reader.field_error("downscale", "must be a whole number ≥ 1".into()));
        }
        for (k, c) in cameras.iter().enumerate() {
            check_camera(c, downscale)
                .map_err(|e| reader.field_error("cameras", format!("camera {k} ({:?}): {e}", c.id)))?;
        }
        let iteration = number("iteration")?;
        let training_config: serde_json::Value = reader.json("training_config")?;
        let filter_cameras = reader.filter_cameras(&config, &cameras)?;

        let spec = stack_spec(&config);
        let (offsets, _, total) = spec.param_layout();
        // The decoders' floats must all be in the file: sized by the (unchecksummed) metadata, the
        // vector is refused before it is allocated.
        if total.checked_mul(4).is_none_or(|b| b > bytes.len()) {
            return Err(reader.field_error(
                "forward_config",
                format!("its decoders have {total} parameters, more than the file's {} bytes hold", bytes.len()),
            ));
        }
        let mut expected: Vec<String> = Vec::new();
        let mut params = vec![0.0f32; total];
        for (layer, &base) in spec.layers.iter().zip(&offsets) {
            for (suffix, shape, at, len) in layer_tensors(&layer.shape) {
                let name = format!("decoder.{}.{suffix}", layer.name);
                params[base + at..base + at + len].copy_from_slice(&reader.f32s(&name, &shape)?);
                expected.push(name);
            }
        }
        let vertices = reader.f32s("template.vertices", &[usize::MAX, 3])?;
        let v = vertices.len() / 3;
        let faces = reader.indices("template.faces", v)?;
        let uvs = reader.f32s("template.uvs", &[usize::MAX, 2])?;
        let face_uvs = reader.indices("template.face_uvs", uvs.len() / 2)?;
        if face_uvs.len() != faces.len() {
            return Err(reader.tensor_error(
                "template.face_uvs",
                format!("{} faces; template.faces has {}", face_uvs.len() / 3, faces.len() / 3),
            ));
        }
        let points = reader.f32s("uv.sample_points", &[usize::MAX, 2])?;
        let background = reader.f32s("background", &[3])?;
        expected.extend(
            [
                "template.vertices",
                "template.faces",
                "template.uvs",
                "template.face_uvs",
                "uv.sample_points",
                "background",
            ]
            .map(String::from),
        );
        let flame = reader.flame_identity(v, &mut expected)?;
        if let Some(extra) = names.iter().find(|n| !expected.contains(n)) {
            return Err(
                reader.tensor_error(extra, "is not part of this avatar's format (another model's decoder?)".into())
            );
        }
        let triples = |x: &[u32]| x.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
        let template = Template {
            positions: vertices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            uvs: uvs.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            faces: triples(&faces),
            face_uvs: triples(&face_uvs),
        };
        let (raster, grid) = uv_tables(&template, config.model.r, config.g, config.min_coverage);
        let rebuilt: Vec<f32> = grid.points.iter().flatten().copied().collect();
        if rebuilt.iter().map(|x| x.to_bits()).ne(points.iter().map(|x| x.to_bits())) {
            return Err(reader.tensor_error(
                "uv.sample_points",
                format!(
                    "the template's UV layout gives {} kept samples here, not the file's {} (or other ones): the file was written by a build whose UV tables differ",
                    rebuilt.len() / 2,
                    points.len() / 2
                ),
            ));
        }
        if rebuilt.is_empty() {
            return Err(reader.tensor_error(
                "uv.sample_points",
                format!(
                    "no sample of the {}² grid has coverage ≥ {} in the template's UV layout: nothing to render",
                    config.g, config.min_coverage
                ),
            ));
        }
        let file = Self {
            config,
            template,
            params,
            background: [background[0], background[1], background[2]],
            cameras,
            downscale,
            iteration,
            training_config,
            flame,
            filter_cameras,
        };
        Ok((file, raster, grid))
    }
}

/// The largest texel map side `R` and sample grid side `G` a file may ask for (the paper's
/// are 512): the UV tables are rebuilt at these sizes before anything else is compared.
pub const MAX_GRID_SIDE: usize = 2048;
/// The largest decoder channel width, and the most layers in one of the width lists.
pub const MAX_WIDTH: usize = 1 << 16;
/// See [`MAX_WIDTH`].
pub const MAX_LAYERS: usize = 16;
/// The caps on sizes that the metadata (which the CRC does not cover) sets and that size work
/// and memory before any tensor is compared.
fn check_caps(c: &ForwardConfig) -> std::result::Result<(), String> {
    let m = &c.model;
    if m.r > MAX_GRID_SIDE || c.g > MAX_GRID_SIDE {
        return Err(format!("model.r = {} and g = {} must be at most {MAX_GRID_SIDE}", m.r, c.g));
    }
    let lists = [
        ("model.geometry_widths", &m.geometry_widths),
        ("model.appearance_up", &m.appearance_up),
        ("model.appearance_convs", &m.appearance_convs),
        ("model.appearance_top", &m.appearance_top),
    ];
    if let Some((name, l)) = lists.iter().find(|(_, l)| l.len() > MAX_LAYERS) {
        return Err(format!("{name} has {} layers; at most {MAX_LAYERS}", l.len()));
    }
    let mut widths = lists.iter().flat_map(|(_, l)| l.iter()).chain(&m.view_widths).chain([&m.feature_channels]);
    if let Some(w) = widths.find(|&&w| w > MAX_WIDTH) {
        return Err(format!("a channel width of {w}; at most {MAX_WIDTH}"));
    }
    Ok(())
}

/// A training camera the renderer can be sized from at `downscale`.
fn check_camera(c: &Camera, downscale: u32) -> std::result::Result<(), String> {
    let mut values = [c.fx, c.fy, c.cx, c.cy].into_iter().chain(c.world_to_camera.iter().flatten().copied());
    if values.any(|v| !v.is_finite()) {
        return Err("intrinsics and world_to_camera must be finite".into());
    }
    if c.fx <= 0.0 || c.fy <= 0.0 {
        return Err(format!("focal lengths {} and {} must be positive", c.fx, c.fy));
    }
    let sides = 1..=MAX_IMAGE_SIDE;
    if !sides.contains(&c.width) || !sides.contains(&c.height) {
        return Err(format!("image size {}×{} must lie in 1..={MAX_IMAGE_SIDE} per side", c.width, c.height));
    }
    if c.width < downscale || c.height < downscale {
        return Err(format!("image size {}×{} is smaller than the downscale {downscale}", c.width, c.height));
    }
    Ok(())
}

/// Typed, checked access to a deserialized file.
struct Reader<'a> {
    path: &'a str,
    st: &'a SafeTensors<'a>,
    meta: &'a HashMap<String, String>,
}

impl Reader<'_> {
    fn field_error(&self, field: &str, message: String) -> AvatarError {
        AvatarError::Field { path: self.path.to_string(), field: field.to_string(), message }
    }

    fn tensor_error(&self, name: &str, message: String) -> AvatarError {
        AvatarError::Tensor { path: self.path.to_string(), name: name.to_string(), message }
    }

    fn field(&self, field: &str) -> Result<&str> {
        self.meta.get(field).map(String::as_str).ok_or_else(|| self.field_error(field, "missing".into()))
    }

    fn json<T: serde::de::DeserializeOwned>(&self, field: &str) -> Result<T> {
        serde_json::from_str(self.field(field)?).map_err(|e| self.field_error(field, e.to_string()))
    }

    /// The tensor's bytes after checking its dtype and shape (`usize::MAX`: any extent).
    fn bytes(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&[u8]> {
        let t = self.st.tensor(name).map_err(|_| self.tensor_error(name, "missing".into()))?;
        if t.dtype() != dtype {
            return Err(self.tensor_error(name, format!("dtype {:?}; the format stores {dtype:?}", t.dtype())));
        }
        let fits =
            t.shape().len() == shape.len() && t.shape().iter().zip(shape).all(|(&a, &b)| b == usize::MAX || a == b);
        if !fits {
            let want: Vec<String> =
                shape.iter().map(|&s| if s == usize::MAX { "any".into() } else { s.to_string() }).collect();
            return Err(self.tensor_error(name, format!("shape {:?}; expected [{}]", t.shape(), want.join(", "))));
        }
        Ok(t.data())
    }

    fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let data = self.bytes(name, Dtype::F32, shape)?;
        let values: Vec<f32> = data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(k) = values.iter().position(|x| !x.is_finite()) {
            return Err(self.tensor_error(name, format!("element {k} is {} (values must be finite)", values[k])));
        }
        Ok(values)
    }

    fn f64s(&self, name: &str, shape: &[usize]) -> Result<Vec<f64>> {
        let data = self.bytes(name, Dtype::F64, shape)?;
        let values: Vec<f64> =
            data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))).collect();
        if let Some(k) = values.iter().position(|x| !x.is_finite()) {
            return Err(self.tensor_error(name, format!("element {k} is {} (values must be finite)", values[k])));
        }
        Ok(values)
    }

    /// The optional FLAME identity of a `vertices`-vertex template; adds its tensors' names to
    /// `expected`.
    /// `filter_cameras`: required by the 3D filter (`antialias = "mip"`), refused without it;
    /// each id one of `cameras`, none twice.
    fn filter_cameras(&self, config: &ForwardConfig, cameras: &[Camera]) -> Result<Option<Vec<String>>> {
        const FIELD: &str = "filter_cameras";
        if !config.antialias.filter3d() {
            if self.meta.contains_key(FIELD) {
                return Err(self.field_error(FIELD, "is present, but antialias is not \"mip\"".into()));
            }
            return Ok(None);
        }
        if !self.meta.contains_key(FIELD) {
            return Err(self.field_error(
                FIELD,
                "missing: antialias = \"mip\" needs the training cameras its 3D filter's sampling rates are taken over"
                    .into(),
            ));
        }
        let ids: Vec<String> = self.json(FIELD)?;
        if ids.is_empty() {
            return Err(self.field_error(FIELD, "is empty: the 3D filter needs at least one camera".into()));
        }
        // Sets, so that a hostile list costs its length, not its square.
        let known: std::collections::HashSet<&str> = cameras.iter().map(|c| c.id.as_str()).collect();
        let mut seen = std::collections::HashSet::new();
        for id in &ids {
            if !known.contains(id.as_str()) {
                return Err(self.field_error(FIELD, format!("names camera {id:?}, which `cameras` does not have")));
            }
            if !seen.insert(id.as_str()) {
                return Err(self.field_error(FIELD, format!("names camera {id:?} twice")));
            }
        }
        Ok(Some(ids))
    }

    fn flame_identity(&self, vertices: usize, expected: &mut Vec<String>) -> Result<Option<FlameIdentity>> {
        let has = |name: &str| self.st.names().iter().any(|n| *n == name);
        if !has("flame.shape") {
            if has("flame.static_offset") {
                return Err(self.tensor_error("flame.static_offset", "is present without flame.shape".into()));
            }
            return Ok(None);
        }
        let shape = self.f64s("flame.shape", &[usize::MAX])?;
        expected.push("flame.shape".into());
        let static_offset = if has("flame.static_offset") {
            expected.push("flame.static_offset".into());
            let rows = self.f64s("flame.static_offset", &[vertices, 3])?;
            Some(rows.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        } else {
            None
        };
        Ok(Some(FlameIdentity { shape, static_offset }))
    }

    /// An I32 `[F, 3]` index tensor, every index in `0..bound`.
    fn indices(&self, name: &str, bound: usize) -> Result<Vec<u32>> {
        let data = self.bytes(name, Dtype::I32, &[usize::MAX, 3])?;
        let values: Vec<i32> = data.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(k) = values.iter().position(|&x| x < 0 || x as usize >= bound) {
            return Err(self.tensor_error(name, format!("element {k} is {}, outside 0..{bound}", values[k])));
        }
        Ok(values.into_iter().map(|x| x as u32).collect())
    }
}

/// The safetensors layout, written here rather than by `safetensors::serialize` so that the
/// same avatar always gives the same bytes (that one orders the metadata by a `HashMap`): an
/// 8-byte little-endian header length, the JSON header (keys in sorted order, metadata under
/// `__metadata__`, each tensor's dtype, shape and `[begin, end)` data offsets), padded with
/// spaces to a multiple of 8 bytes, then the tensors' bytes back to back in name order.
fn serialize(tensors: &BTreeMap<String, Owned>, metadata: &BTreeMap<&str, String>) -> Vec<u8> {
    let mut header = format!("{{\"__metadata__\":{}", to_json(metadata));
    let mut offset = 0;
    for (name, t) in tensors {
        let dtype = match t.dtype {
            Dtype::F32 => "F32",
            Dtype::I32 => "I32",
            Dtype::F64 => "F64",
            other => unreachable!("the format stores F32, F64 and I32 only, not {other:?}"),
        };
        let end = offset + t.bytes.len();
        header += &format!(
            ",{}:{{\"dtype\":\"{dtype}\",\"shape\":{},\"data_offsets\":[{offset},{end}]}}",
            to_json(name),
            to_json(&t.shape)
        );
        offset = end;
    }
    header.push('}');
    while header.len() % 8 != 0 {
        header.push(' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + offset);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for t in tensors.values() {
        out.extend_from_slice(&t.bytes);
    }
    out
}

/// A metadata value: plain structs of numbers, strings and lists, which serde cannot fail on.
fn to_json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("plain data serializes")
}
