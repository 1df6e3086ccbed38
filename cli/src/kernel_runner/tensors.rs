//! The runner's file format: safetensors as in `tests/reference/` — float32 (int32 for integer
//! tensors; float64 for the CPU FLAME skinning) row-major, scalar parameters as JSON strings in `__metadata__`. Reading checks
//! names, dtypes, shapes and finiteness and names the offending tensor; writing goes through a
//! temporary file and a rename, so a failed run leaves no partial output.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use super::RunnerError;

/// A tensor read from a file.
#[derive(Debug, Clone, PartialEq)]
pub enum Data {
    /// float32 elements.
    F32(Vec<f32>),
    /// int32 elements.
    I32(Vec<i32>),
    /// float64 elements (only the CPU FLAME skinning reads and writes them).
    F64(Vec<f64>),
}

impl Data {
    /// The refusal of tensor `name`, of this dtype, where `expected` was asked for.
    fn not(&self, expected: &'static str, name: &str) -> RunnerError {
        let got = match self {
            Data::F32(_) => "float32",
            Data::I32(_) => "int32",
            Data::F64(_) => "float64",
        };
        RunnerError::WrongDtype { name: name.to_string(), expected, got }
    }
}

/// `values`, unless one is NaN or infinite: the first such is refused (its value as a float32).
fn finite<T: Copy + Into<f64>>(name: &str, values: &[T]) -> Result<Vec<T>, RunnerError> {
    match values.iter().position(|&x| !x.into().is_finite()) {
        Some(index) => {
            Err(RunnerError::NonFinite { name: name.to_string(), index, value: values[index].into() as f32 })
        }
        None => Ok(values.to_vec()),
    }
}

/// An input file: tensors by name, and metadata.
#[derive(Debug, Default)]
pub struct TensorFile {
    tensors: HashMap<String, (Vec<usize>, Data)>,
    metadata: HashMap<String, String>,
    bytes: Vec<u8>,
}

/// One axis of an expected shape: a fixed size, or a named size every tensor must agree on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// Exactly this size.
    Fixed(usize),
    /// A size named in the kernel's listing (`N`, `C`, `H`, ...), bound on first use.
    Named(&'static str),
}

/// Sizes bound so far, by name.
pub type Sizes = BTreeMap<&'static str, usize>;

/// `[N, 3]`-style text of a shape pattern.
pub fn shape_text(dims: &[Dim]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => n.to_string(),
            Dim::Named(s) => (*s).to_string(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

impl TensorFile {
    /// Reads and parses `path`.
    pub fn read(path: &Path) -> Result<Self, RunnerError> {
        let bytes = std::fs::read(path)
            .map_err(|e| RunnerError::File { path: path.display().to_string(), reason: e.to_string() })?;
        Self::parse(&bytes).map_err(|reason| RunnerError::File { path: path.display().to_string(), reason })
    }

    /// Parses safetensors bytes (float32 and int32 tensors only).
    pub fn parse(bytes: &[u8]) -> Result<Self, String> {
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
        let file = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
        let mut tensors = HashMap::new();
        for (name, view) in file.tensors() {
            let data = match view.dtype() {
                Dtype::F32 => Data::F32(
                    view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
                ),
                Dtype::I32 => Data::I32(
                    view.data().chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
                ),
                Dtype::F64 => Data::F64(
                    view.data().chunks_exact(8).map(|b| f64::from_le_bytes(std::array::from_fn(|i| b[i]))).collect(),
                ),
                other => {
                    return Err(format!(
                        "tensor \"{name}\" is {other:?}; the runner reads float32, int32 and float64 tensors"
                    ))
                }
            };
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        Ok(Self { tensors, metadata: meta.metadata().clone().unwrap_or_default(), bytes: bytes.to_vec() })
    }

    /// The file's bytes (for readers that take a whole safetensors file).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Whether the file holds a tensor of this name.
    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The suffixes of a file of several cases: `""` when it holds `first` itself, else `_0`,
    /// `_1`, … as long as `first_k` is there; none at all is refused, naming `first`'s `shape`.
    pub fn suffixes(&self, first: &str, shape: &str) -> Result<Vec<String>, RunnerError> {
        let suffixes: Vec<String> = if self.has(first) {
            vec![String::new()]
        } else {
            (0..).map(|k| format!("_{k}")).take_while(|sfx| self.has(&format!("{first}{sfx}"))).collect()
        };
        if suffixes.is_empty() {
            return Err(RunnerError::MissingTensor {
                name: format!("{first} (or {first}_0, {first}_1, ...)"),
                shape: shape.into(),
            });
        }
        Ok(suffixes)
    }

    /// Adds a float32 tensor (for callers building inputs in memory).
    pub fn insert_f32(&mut self, name: &str, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.insert(name.to_string(), (shape, Data::F32(data)));
    }

    /// Sets a metadata entry.
    pub fn insert_metadata(&mut self, key: &str, value: &str) {
        self.metadata.insert(key.to_string(), value.to_string());
    }

    fn shaped(&self, name: &str, dims: &[Dim], sizes: &mut Sizes) -> Result<&(Vec<usize>, Data), RunnerError> {
        let entry = self
            .tensors
            .get(name)
            .ok_or_else(|| RunnerError::MissingTensor { name: name.to_string(), shape: shape_text(dims) })?;
        let shape = &entry.0;
        let wrong = || RunnerError::WrongShape {
            name: name.to_string(),
            expected: shape_text(dims),
            got: format!("{shape:?}"),
        };
        if shape.len() != dims.len() {
            return Err(wrong());
        }
        for (dim, &got) in dims.iter().zip(shape) {
            match dim {
                Dim::Fixed(n) if *n != got => return Err(wrong()),
                Dim::Named(s) => match sizes.get(s) {
                    Some(&bound) if bound != got => {
                        return Err(RunnerError::WrongShape {
                            name: name.to_string(),
                            expected: format!("{} with {s} = {bound} (from an earlier tensor)", shape_text(dims)),
                            got: format!("{shape:?}"),
                        })
                    }
                    _ => {
                        sizes.insert(s, got);
                    }
                },
                Dim::Fixed(_) => {}
            }
        }
        Ok(entry)
    }

    /// A float32 tensor of the given shape pattern; non-finite elements are refused.
    pub fn f32(&self, name: &str, dims: &[Dim], sizes: &mut Sizes) -> Result<Vec<f32>, RunnerError> {
        match &self.shaped(name, dims, sizes)?.1 {
            Data::F32(v) => finite(name, v),
            other => Err(other.not("float32", name)),
        }
    }

    /// A float64 tensor of the given shape pattern; non-finite elements are refused.
    pub fn f64(&self, name: &str, dims: &[Dim], sizes: &mut Sizes) -> Result<Vec<f64>, RunnerError> {
        match &self.shaped(name, dims, sizes)?.1 {
            Data::F64(v) => finite(name, v),
            other => Err(other.not("float64", name)),
        }
    }

    /// An int32 tensor of the given shape pattern.
    pub fn i32(&self, name: &str, dims: &[Dim], sizes: &mut Sizes) -> Result<Vec<i32>, RunnerError> {
        match &self.shaped(name, dims, sizes)?.1 {
            Data::I32(v) => Ok(v.clone()),
            other => Err(other.not("int32", name)),
        }
    }

    /// Whether the metadata holds this parameter.
    pub fn has_param(&self, key: &str) -> bool {
        self.metadata.contains_key(key)
    }

    /// A scalar parameter from the metadata: `default` when absent (`None`: required).
    pub fn param(&self, key: &str, default: Option<f64>) -> Result<f64, RunnerError> {
        match self.metadata.get(key) {
            None => default.ok_or_else(|| RunnerError::BadParam {
                name: key.to_string(),
                reason: "missing from the metadata".into(),
            }),
            Some(text) => {
                // Values are JSON strings of numbers (e.g. "72" or "0.3").
                let value: f64 = text.trim().trim_matches('"').parse().map_err(|_| RunnerError::BadParam {
                    name: key.to_string(),
                    reason: format!("{text:?} is not a number"),
                })?;
                if value.is_finite() {
                    Ok(value)
                } else {
                    Err(RunnerError::BadParam { name: key.to_string(), reason: format!("{text:?} is not finite") })
                }
            }
        }
    }

    /// A positive integer parameter.
    pub fn size_param(&self, key: &str, default: Option<f64>) -> Result<u32, RunnerError> {
        let value = self.param(key, default)?;
        if value >= 1.0 && value.fract() == 0.0 && value <= f64::from(u32::MAX) {
            Ok(value as u32)
        } else {
            Err(RunnerError::BadParam { name: key.to_string(), reason: format!("{value} is not a positive integer") })
        }
    }
}

/// Tensors to write, in order.
#[derive(Debug, Default)]
pub struct Outputs {
    tensors: Vec<(String, Vec<usize>, Data)>,
}

impl Outputs {
    /// Adds a float32 tensor.
    pub fn f32(&mut self, name: &str, shape: Vec<usize>, data: Vec<f32>) {
        self.push(name, shape, data.len(), Data::F32(data));
    }

    /// Adds an int32 tensor.
    pub fn i32(&mut self, name: &str, shape: Vec<usize>, data: Vec<i32>) {
        self.push(name, shape, data.len(), Data::I32(data));
    }

    /// Adds a float64 tensor.
    pub fn f64(&mut self, name: &str, shape: Vec<usize>, data: Vec<f64>) {
        self.push(name, shape, data.len(), Data::F64(data));
    }

    /// Adds a tensor of `len` elements, which its shape must hold: an adapter's own bug otherwise.
    fn push(&mut self, name: &str, shape: Vec<usize>, len: usize, data: Data) {
        assert_eq!(shape.iter().product::<usize>(), len, "output {name}: shape {shape:?} for {len} elements");
        self.tensors.push((name.to_string(), shape, data));
    }

    /// Names written so far.
    pub fn names(&self) -> Vec<&str> {
        self.tensors.iter().map(|t| t.0.as_str()).collect()
    }

    /// A written tensor's data.
    pub fn get(&self, name: &str) -> Option<&Data> {
        self.tensors.iter().find(|t| t.0 == name).map(|t| &t.2)
    }

    /// Serializes to safetensors bytes.
    pub fn to_bytes(&self, metadata: HashMap<String, String>) -> Result<Vec<u8>, RunnerError> {
        let raw: Vec<(String, Vec<usize>, Dtype, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(name, shape, data)| match data {
                Data::F32(v) => {
                    (name.clone(), shape.clone(), Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
                Data::I32(v) => {
                    (name.clone(), shape.clone(), Dtype::I32, v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
                Data::F64(v) => {
                    (name.clone(), shape.clone(), Dtype::F64, v.iter().flat_map(|x| x.to_le_bytes()).collect())
                }
            })
            .collect();
        let views = raw
            .iter()
            .map(|(name, shape, dtype, bytes)| TensorView::new(*dtype, shape.clone(), bytes).map(|v| (name.clone(), v)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| RunnerError::Output(e.to_string()))?;
        safetensors::serialize(views, &Some(metadata)).map_err(|e| RunnerError::Output(e.to_string()))
    }

    /// Writes to `path` atomically.
    pub fn write(&self, path: &Path, metadata: HashMap<String, String>) -> Result<(), RunnerError> {
        let bytes = self.to_bytes(metadata)?;
        texavatars::write_atomic(path, &bytes)
            .map_err(|e| RunnerError::File { path: path.display().to_string(), reason: e.to_string() })
    }
}

/// Row-major `[N][K]` → planar `[K][N]`.
pub fn planar(rows: &[f32], k: usize) -> Vec<f32> {
    let n = rows.len() / k.max(1);
    (0..k).flat_map(|c| (0..n).map(move |i| rows[i * k + c])).collect()
}

/// Planar `[K][N]` → row-major `[N][K]`.
pub fn interleaved(planes: &[f32], k: usize) -> Vec<f32> {
    let n = planes.len() / k.max(1);
    (0..n).flat_map(|i| (0..k).map(move |c| planes[c * n + i])).collect()
}
