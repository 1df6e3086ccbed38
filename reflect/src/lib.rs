//! Minimal SPIR-V reflection for compute shaders.
//!
//! Contract:
//! - [`reflect`] takes a whole SPIR-V module as host-order words (a byte-swapped
//!   module is accepted and swapped) and returns the interface of its first
//!   `GLCompute` entry point: name, workgroup size, descriptor bindings and the
//!   push-constant block.
//! - Workgroup size: `OpExecutionMode LocalSize`, or `OpExecutionModeId
//!   LocalSizeId` resolved through (spec) constants at their default values; a
//!   constant decorated `BuiltIn WorkgroupSize` overrides both, as the SPIR-V
//!   spec says it does. Spec constants report their default values.
//! - Bindings: every `OpVariable` carrying a `Binding` decoration
//!   (`DescriptorSet` defaults to 0, as in GLSL), whether or not the entry point
//!   uses it, sorted by `(set, binding)`. Arrays of descriptors are classified
//!   by their element type.
//! - `non_writable` / `non_readable`: the decoration on the variable, or on every
//!   member of the block struct (glslang decorates members). Uniform buffers
//!   are not marked `non_writable` unless decorated so.
//! - Push constants: the `PushConstant` variable (if a module has several, the
//!   one listed in the entry point's interface wins). Every member needs an
//!   `Offset`; size is the maximum of `offset + byte size`. Runtime arrays are
//!   an error. Pointers in `PhysicalStorageBuffer` count as 8 bytes.
//! - Never panics on any input: instruction bounds, operand counts, type
//!   nesting depth and size arithmetic are all checked and reported as
//!   [`ReflectError`].
//! - Specialization constants: every scalar `OpSpecConstant*` carrying a
//!   `SpecId` decoration, with its `OpName`, scalar type and default bits, sorted
//!   by id (constants sharing an id, as glslang emits for `local_size_x_id`, are
//!   one; of two types, an error). [`ShaderInterface::local_size_spec`]
//!   names, per workgroup dimension, the spec constant it comes from (if any),
//!   so a caller can compute the size a specialization gives
//!   ([`ShaderInterface::specialized_local_size`]).
//! - Not handled: `OpDecorationGroup`/`OpGroupDecorate` (obsolete, glslang and
//!   DXC no longer emit them), and `OpSpecConstantOp` results (reported as an
//!   error where a value is needed).

use std::borrow::Cow;
use std::collections::HashMap;

/// The SPIR-V magic number in host order.
pub const SPIRV_MAGIC: u32 = 0x0723_0203;
const HEADER_WORDS: usize = 5;
/// Well-formed SPIR-V nests types a handful of levels deep; the limit only
/// exists so that crafted self-referencing types cannot blow the stack.
const MAX_TYPE_DEPTH: u32 = 64;

mod op {
    pub const NAME: u32 = 5;
    pub const MEMBER_NAME: u32 = 6;
    pub const ENTRY_POINT: u32 = 15;
    pub const EXECUTION_MODE: u32 = 16;
    pub const TYPE_BOOL: u32 = 20;
    pub const TYPE_INT: u32 = 21;
    pub const TYPE_FLOAT: u32 = 22;
    pub const TYPE_VECTOR: u32 = 23;
    pub const TYPE_MATRIX: u32 = 24;
    pub const TYPE_IMAGE: u32 = 25;
    pub const TYPE_SAMPLER: u32 = 26;
    pub const TYPE_SAMPLED_IMAGE: u32 = 27;
    pub const TYPE_ARRAY: u32 = 28;
    pub const TYPE_RUNTIME_ARRAY: u32 = 29;
    pub const TYPE_STRUCT: u32 = 30;
    pub const TYPE_POINTER: u32 = 32;
    pub const CONSTANT_TRUE: u32 = 41;
    pub const CONSTANT_FALSE: u32 = 42;
    pub const CONSTANT: u32 = 43;
    pub const CONSTANT_COMPOSITE: u32 = 44;
    pub const SPEC_CONSTANT_TRUE: u32 = 48;
    pub const SPEC_CONSTANT_FALSE: u32 = 49;
    pub const SPEC_CONSTANT: u32 = 50;
    pub const SPEC_CONSTANT_COMPOSITE: u32 = 51;
    pub const VARIABLE: u32 = 59;
    pub const DECORATE: u32 = 71;
    pub const MEMBER_DECORATE: u32 = 72;
    pub const EXECUTION_MODE_ID: u32 = 331;
    pub const TYPE_ACCELERATION_STRUCTURE_KHR: u32 = 5341;
}

mod decoration {
    pub const SPEC_ID: u32 = 1;
    pub const BLOCK: u32 = 2;
    pub const BUFFER_BLOCK: u32 = 3;
    pub const ROW_MAJOR: u32 = 4;
    pub const ARRAY_STRIDE: u32 = 6;
    pub const MATRIX_STRIDE: u32 = 7;
    pub const BUILTIN: u32 = 11;
    pub const NON_WRITABLE: u32 = 24;
    pub const NON_READABLE: u32 = 25;
    pub const BINDING: u32 = 33;
    pub const DESCRIPTOR_SET: u32 = 34;
    pub const OFFSET: u32 = 35;
}

mod storage_class {
    pub const UNIFORM_CONSTANT: u32 = 0;
    pub const UNIFORM: u32 = 2;
    pub const PUSH_CONSTANT: u32 = 9;
    pub const STORAGE_BUFFER: u32 = 12;
    pub const PHYSICAL_STORAGE_BUFFER: u32 = 5349;
}

const EXECUTION_MODEL_GL_COMPUTE: u32 = 5;
const EXECUTION_MODE_LOCAL_SIZE: u32 = 17;
const EXECUTION_MODE_LOCAL_SIZE_ID: u32 = 38;
const BUILTIN_WORKGROUP_SIZE: u32 = 25;
const IMAGE_DIM_BUFFER: u32 = 5;
const IMAGE_DIM_SUBPASS_DATA: u32 = 6;

/// What a compute shader expects from the pipeline layout and dispatch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShaderInterface {
    /// Name of the `GLCompute` entry point.
    pub entry_point: String,
    /// Workgroup size `[x, y, z]`.
    pub local_size: [u32; 3],
    /// Descriptor bindings sorted by `(set, binding)`.
    pub bindings: Vec<ReflectedBinding>,
    /// The push-constant block, if the module declares one.
    pub push_constants: Option<PushConstantBlock>,
    /// Specialization constants (those with a `SpecId`), sorted by id.
    pub spec_constants: Vec<SpecConstant>,
    /// Per workgroup dimension, the `SpecId` its size comes from, if any
    /// (`layout(local_size_x_id = N)`); `local_size` holds the defaults.
    pub local_size_spec: [Option<u32>; 3],
}

impl ShaderInterface {
    /// The workgroup size when the spec constants `(id, value)` in `values` are
    /// set (the others keep their defaults).
    pub fn specialized_local_size(&self, values: &[(u32, u32)]) -> [u32; 3] {
        let mut size = self.local_size;
        for (dim, spec) in self.local_size_spec.iter().enumerate() {
            if let Some(&(_, v)) = spec.and_then(|id| values.iter().find(|(i, _)| *i == id)) {
                size[dim] = v;
            }
        }
        size
    }
}

/// The scalar type of a specialization constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecType {
    /// `bool` (`OpSpecConstantTrue`/`False`).
    Bool,
    /// An integer of `width` bits.
    Int { width: u32, signed: bool },
    /// A float of `width` bits.
    Float { width: u32 },
}

/// One specialization constant: `layout(constant_id = id) const T name = default;`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecConstant {
    /// The `SpecId`.
    pub id: u32,
    /// `OpName` of the constant; empty when absent.
    pub name: String,
    /// Its scalar type.
    pub ty: SpecType,
    /// The default value's bits (low word first for 64-bit types; 0/1 for bool).
    pub default: u64,
}

/// One descriptor-decorated variable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReflectedBinding {
    pub set: u32,
    pub binding: u32,
    /// `OpName` of the variable; empty when anonymous.
    pub variable_name: String,
    /// `OpName` of the block struct type; empty for non-struct resources.
    pub block_name: String,
    pub kind: DescriptorKind,
    /// GLSL `readonly`.
    pub non_writable: bool,
    /// GLSL `writeonly`.
    pub non_readable: bool,
}

impl ReflectedBinding {
    /// How the shader uses the binding, by its decorations: `readonly` → [`Access::Read`],
    /// `writeonly` → [`Access::Write`], neither → [`Access::ReadWrite`].
    pub fn storage_access(&self) -> Access {
        match (self.non_writable, self.non_readable) {
            (true, _) => Access::Read,
            (false, true) => Access::Write,
            (false, false) => Access::ReadWrite,
        }
    }
}

/// How a kernel uses a binding; decides the barriers the engine's recorder inserts. One type for
/// the engine's declarations and the xtask that generates them from [`ReflectedBinding`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// `readonly` in the shader.
    Read,
    /// Written only (`writeonly`).
    Write,
    /// Read and written.
    ReadWrite,
}

impl Access {
    /// Whether the kernel may write the binding.
    pub fn writes(self) -> bool {
        !matches!(self, Access::Read)
    }

    /// The variant's name, as generated Rust spells it (`Access::<name>`).
    pub fn name(self) -> &'static str {
        match self {
            Access::Read => "Read",
            Access::Write => "Write",
            Access::ReadWrite => "ReadWrite",
        }
    }

    /// The inverse of [`Access::name`].
    pub fn from_name(word: &str) -> Option<Self> {
        [Access::Read, Access::Write, Access::ReadWrite].into_iter().find(|a| a.name() == word)
    }
}

/// The descriptor type a binding needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DescriptorKind {
    StorageBuffer,
    UniformBuffer,
    /// A sampled image of dimension `Buffer` (GLSL `textureBuffer`: a `samplerBuffer` without
    /// its sampler): `VK_DESCRIPTOR_TYPE_UNIFORM_TEXEL_BUFFER`.
    UniformTexelBuffer,
    /// Anything else (images, samplers, storage texel buffers, ...), described in words.
    Other(String),
}

/// The push-constant block's layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PushConstantBlock {
    /// `OpName` of the block struct type.
    pub block_name: String,
    /// Bytes the block spans from offset 0: max of `offset + size` over members.
    pub size: u32,
    /// Members in declaration order.
    pub members: Vec<PushConstantMember>,
}

/// One top-level member of the push-constant block.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PushConstantMember {
    /// `OpMemberName`; empty when absent.
    pub name: String,
    pub offset: u32,
    pub size: u32,
    /// The scalar type the member is built from (through vectors, matrices and arrays); `None`
    /// for structs, pointers and booleans.
    pub scalar: Option<SpecType>,
}

/// Why a module could not be reflected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReflectError {
    #[error("not SPIR-V: {0}")]
    NotSpirv(&'static str),
    #[error("SPIR-V truncated: the instruction at word {at_word} runs past the end of the module")]
    Truncated { at_word: usize },
    #[error("SPIR-V instruction at word {at_word} has a word count of 0")]
    ZeroWordCount { at_word: usize },
    #[error("SPIR-V module has no GLCompute entry point")]
    NoComputeEntryPoint,
    #[error("malformed SPIR-V: {0}")]
    Malformed(String),
}

fn malformed(msg: impl Into<String>) -> ReflectError {
    ReflectError::Malformed(msg.into())
}

/// Converts a SPIR-V file's bytes to words, accepting either byte order.
pub fn words_from_bytes(bytes: &[u8]) -> Result<Vec<u32>, ReflectError> {
    if !bytes.len().is_multiple_of(4) {
        return Err(ReflectError::NotSpirv("byte length is not a multiple of 4"));
    }
    if bytes.len() < HEADER_WORDS * 4 {
        return Err(ReflectError::NotSpirv("shorter than the 5-word header"));
    }
    let mut words: Vec<u32> = bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    match words.first().copied() {
        Some(SPIRV_MAGIC) => Ok(words),
        Some(w) if w.swap_bytes() == SPIRV_MAGIC => {
            for w in &mut words {
                *w = w.swap_bytes();
            }
            Ok(words)
        }
        _ => Err(ReflectError::NotSpirv("bad magic number")),
    }
}

/// Reflects the first `GLCompute` entry point of a SPIR-V module.
pub fn reflect(words: &[u32]) -> Result<ShaderInterface, ReflectError> {
    let words: Cow<[u32]> = match words.first().copied() {
        Some(SPIRV_MAGIC) => Cow::Borrowed(words),
        Some(w) if w.swap_bytes() == SPIRV_MAGIC => Cow::Owned(words.iter().map(|w| w.swap_bytes()).collect()),
        Some(_) => return Err(ReflectError::NotSpirv("bad magic number")),
        None => return Err(ReflectError::NotSpirv("empty input")),
    };
    if words.len() < HEADER_WORDS {
        return Err(ReflectError::NotSpirv("shorter than the 5-word header"));
    }
    let mut module = Module::default();
    for_each_instruction(&words, |opcode, operands| module.collect(opcode, operands))?;
    module.interface()
}

fn for_each_instruction(
    words: &[u32],
    mut f: impl FnMut(u32, &[u32]) -> Result<(), ReflectError>,
) -> Result<(), ReflectError> {
    let mut at = HEADER_WORDS;
    while let Some(&first) = words.get(at) {
        let count = (first >> 16) as usize;
        if count == 0 {
            return Err(ReflectError::ZeroWordCount { at_word: at });
        }
        let end = at + count;
        let operands = words.get(at + 1..end).ok_or(ReflectError::Truncated { at_word: at })?;
        f(first & 0xffff, operands)?;
        at = end;
    }
    Ok(())
}

fn operand(operands: &[u32], index: usize, what: &str) -> Result<u32, ReflectError> {
    operands.get(index).copied().ok_or_else(|| malformed(format!("{what}: missing operand {index}")))
}

/// Decodes a nul-terminated literal string; returns it and the words it used.
/// A missing terminator is tolerated because the name is only informational.
fn literal_string(operands: &[u32]) -> (String, usize) {
    let mut bytes = Vec::new();
    for (i, w) in operands.iter().enumerate() {
        for b in w.to_le_bytes() {
            if b == 0 {
                return (String::from_utf8_lossy(&bytes).into_owned(), i + 1);
            }
            bytes.push(b);
        }
    }
    (String::from_utf8_lossy(&bytes).into_owned(), operands.len())
}

#[derive(Debug, Clone)]
enum Ty {
    Bool,
    Int { width: u32, signed: bool },
    Float { width: u32 },
    Vector { component: u32, count: u32 },
    Matrix { column: u32, columns: u32 },
    Image { dim: u32, sampled: u32 },
    Sampler,
    SampledImage,
    Array { element: u32, length: u32 },
    RuntimeArray { element: u32 },
    Struct { members: Vec<u32> },
    Pointer { storage: u32, pointee: u32 },
    AccelerationStructure,
}

#[derive(Debug, Clone)]
enum Constant {
    Scalar(u64),
    Composite(Vec<u32>),
}

#[derive(Debug, Default)]
struct Decorations {
    set: Option<u32>,
    binding: Option<u32>,
    block: bool,
    buffer_block: bool,
    non_writable: bool,
    non_readable: bool,
    array_stride: Option<u32>,
    builtin: Option<u32>,
    spec_id: Option<u32>,
}

#[derive(Debug, Default)]
struct MemberDecorations {
    offset: Option<u32>,
    matrix_stride: Option<u32>,
    row_major: bool,
    non_writable: bool,
    non_readable: bool,
}

#[derive(Debug)]
struct EntryPoint {
    model: u32,
    id: u32,
    name: String,
    interface: Vec<u32>,
}

#[derive(Debug)]
struct ExecutionMode {
    entry: u32,
    mode: u32,
    /// Literals for `OpExecutionMode`, ids for `OpExecutionModeId`.
    operands: Vec<u32>,
    by_id: bool,
}

#[derive(Debug)]
struct Variable {
    id: u32,
    type_id: u32,
    storage: u32,
}

/// Layout context a struct member passes down to its type: SPIR-V puts
/// `MatrixStride`/`RowMajor` on the member, not on the matrix type, and they
/// apply through arrays of matrices.
#[derive(Debug, Clone, Copy, Default)]
struct MatrixLayout {
    stride: Option<u32>,
    row_major: bool,
}

#[derive(Debug, Default)]
struct Module {
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    decorations: HashMap<u32, Decorations>,
    member_decorations: HashMap<(u32, u32), MemberDecorations>,
    entry_points: Vec<EntryPoint>,
    execution_modes: Vec<ExecutionMode>,
    types: HashMap<u32, Ty>,
    constants: HashMap<u32, Constant>,
    /// `(result id, type id)` of every scalar spec constant, in module order.
    spec_constants: Vec<(u32, u32)>,
    variables: Vec<Variable>,
}

impl Module {
    /// First pass: remember what later resolution needs. Forward references
    /// (execution modes naming constants, decorations naming types) are legal,
    /// so nothing is resolved here.
    fn collect(&mut self, opcode: u32, ops: &[u32]) -> Result<(), ReflectError> {
        let arg = |i: usize| operand(ops, i, opname(opcode));
        match opcode {
            op::NAME => {
                let (name, _) = literal_string(ops.get(1..).unwrap_or_default());
                self.names.insert(arg(0)?, name);
            }
            op::MEMBER_NAME => {
                let (name, _) = literal_string(ops.get(2..).unwrap_or_default());
                self.member_names.insert((arg(0)?, arg(1)?), name);
            }
            op::ENTRY_POINT => {
                let (name, used) = literal_string(ops.get(2..).unwrap_or_default());
                let interface = ops.get(2 + used..).unwrap_or_default().to_vec();
                self.entry_points.push(EntryPoint { model: arg(0)?, id: arg(1)?, name, interface });
            }
            op::EXECUTION_MODE | op::EXECUTION_MODE_ID => {
                self.execution_modes.push(ExecutionMode {
                    entry: arg(0)?,
                    mode: arg(1)?,
                    operands: ops.get(2..).unwrap_or_default().to_vec(),
                    by_id: opcode == op::EXECUTION_MODE_ID,
                });
            }
            op::DECORATE => {
                let d = self.decorations.entry(arg(0)?).or_default();
                match arg(1)? {
                    decoration::DESCRIPTOR_SET => d.set = Some(arg(2)?),
                    decoration::BINDING => d.binding = Some(arg(2)?),
                    decoration::BLOCK => d.block = true,
                    decoration::BUFFER_BLOCK => d.buffer_block = true,
                    decoration::NON_WRITABLE => d.non_writable = true,
                    decoration::NON_READABLE => d.non_readable = true,
                    decoration::ARRAY_STRIDE => d.array_stride = Some(arg(2)?),
                    decoration::BUILTIN => d.builtin = Some(arg(2)?),
                    decoration::SPEC_ID => d.spec_id = Some(arg(2)?),
                    _ => {}
                }
            }
            op::MEMBER_DECORATE => {
                let d = self.member_decorations.entry((arg(0)?, arg(1)?)).or_default();
                match arg(2)? {
                    decoration::OFFSET => d.offset = Some(arg(3)?),
                    decoration::MATRIX_STRIDE => d.matrix_stride = Some(arg(3)?),
                    decoration::ROW_MAJOR => d.row_major = true,
                    decoration::NON_WRITABLE => d.non_writable = true,
                    decoration::NON_READABLE => d.non_readable = true,
                    _ => {}
                }
            }
            op::TYPE_BOOL => {
                self.types.insert(arg(0)?, Ty::Bool);
            }
            op::TYPE_INT => {
                self.types.insert(arg(0)?, Ty::Int { width: arg(1)?, signed: arg(2)? != 0 });
            }
            op::TYPE_FLOAT => {
                self.types.insert(arg(0)?, Ty::Float { width: arg(1)? });
            }
            op::TYPE_VECTOR => {
                let ty = Ty::Vector { component: arg(1)?, count: arg(2)? };
                self.types.insert(arg(0)?, ty);
            }
            op::TYPE_MATRIX => {
                let ty = Ty::Matrix { column: arg(1)?, columns: arg(2)? };
                self.types.insert(arg(0)?, ty);
            }
            op::TYPE_IMAGE => {
                let ty = Ty::Image { dim: arg(2)?, sampled: arg(6)? };
                self.types.insert(arg(0)?, ty);
            }
            op::TYPE_SAMPLER => {
                self.types.insert(arg(0)?, Ty::Sampler);
            }
            op::TYPE_SAMPLED_IMAGE => {
                self.types.insert(arg(0)?, Ty::SampledImage);
            }
            op::TYPE_ACCELERATION_STRUCTURE_KHR => {
                self.types.insert(arg(0)?, Ty::AccelerationStructure);
            }
            op::TYPE_ARRAY => {
                let ty = Ty::Array { element: arg(1)?, length: arg(2)? };
                self.types.insert(arg(0)?, ty);
            }
            op::TYPE_RUNTIME_ARRAY => {
                self.types.insert(arg(0)?, Ty::RuntimeArray { element: arg(1)? });
            }
            op::TYPE_STRUCT => {
                let members = ops.get(1..).unwrap_or_default().to_vec();
                self.types.insert(arg(0)?, Ty::Struct { members });
            }
            op::TYPE_POINTER => {
                let ty = Ty::Pointer { storage: arg(1)?, pointee: arg(2)? };
                self.types.insert(arg(0)?, ty);
            }
            op::CONSTANT | op::SPEC_CONSTANT => {
                let low = u64::from(arg(2)?);
                let high = u64::from(ops.get(3).copied().unwrap_or(0));
                self.constants.insert(arg(1)?, Constant::Scalar(low | (high << 32)));
                if opcode == op::SPEC_CONSTANT {
                    self.spec_constants.push((arg(1)?, arg(0)?));
                }
            }
            op::CONSTANT_TRUE | op::CONSTANT_FALSE | op::SPEC_CONSTANT_TRUE | op::SPEC_CONSTANT_FALSE => {
                let value = u64::from(opcode == op::CONSTANT_TRUE || opcode == op::SPEC_CONSTANT_TRUE);
                self.constants.insert(arg(1)?, Constant::Scalar(value));
                if opcode == op::SPEC_CONSTANT_TRUE || opcode == op::SPEC_CONSTANT_FALSE {
                    self.spec_constants.push((arg(1)?, arg(0)?));
                }
            }
            op::CONSTANT_COMPOSITE | op::SPEC_CONSTANT_COMPOSITE => {
                let parts = ops.get(2..).unwrap_or_default().to_vec();
                self.constants.insert(arg(1)?, Constant::Composite(parts));
            }
            op::VARIABLE => self.variables.push(Variable { type_id: arg(0)?, id: arg(1)?, storage: arg(2)? }),
            _ => {}
        }
        Ok(())
    }

    fn interface(&self) -> Result<ShaderInterface, ReflectError> {
        let entry = self
            .entry_points
            .iter()
            .find(|e| e.model == EXECUTION_MODEL_GL_COMPUTE)
            .ok_or(ReflectError::NoComputeEntryPoint)?;
        let local_size = self.local_size(entry)?;

        let mut bindings = Vec::new();
        for var in &self.variables {
            let Some(dec) = self.decorations.get(&var.id) else {
                continue;
            };
            let Some(binding) = dec.binding else {
                continue;
            };
            bindings.push(self.binding(var, dec, binding)?);
        }
        bindings.sort_by_key(|b| (b.set, b.binding));

        Ok(ShaderInterface {
            entry_point: entry.name.clone(),
            local_size,
            bindings,
            push_constants: self.push_constants(entry)?,
            spec_constants: self.spec_constant_list()?,
            local_size_spec: self.local_size_spec(entry),
        })
    }

    fn spec_constant_list(&self) -> Result<Vec<SpecConstant>, ReflectError> {
        let mut out: Vec<SpecConstant> = Vec::new();
        for &(id, type_id) in &self.spec_constants {
            let Some(spec_id) = self.decorations.get(&id).and_then(|d| d.spec_id) else {
                continue;
            };
            let ty = match self.ty(type_id)? {
                Ty::Bool => SpecType::Bool,
                Ty::Int { width, signed } => SpecType::Int { width: *width, signed: *signed },
                Ty::Float { width } => SpecType::Float { width: *width },
                _ => return Err(malformed(format!("spec constant %{id} is not a scalar"))),
            };
            let default = match self.constants.get(&id) {
                Some(Constant::Scalar(v)) => *v,
                _ => return Err(malformed(format!("spec constant %{id} has no value"))),
            };
            let name = self.names.get(&id).cloned().unwrap_or_default();
            // glslang gives `local_size_x_id = N` its own constant with the SpecId of the named
            // `constant_id = N` one: one constant, set once, as long as the types agree.
            if let Some(seen) = out.iter_mut().find(|c| c.id == spec_id) {
                if seen.ty != ty {
                    return Err(malformed(format!("SpecId {spec_id} is decorated on constants of two types")));
                }
                if seen.name.is_empty() {
                    seen.name = name;
                    seen.default = default;
                }
                continue;
            }
            out.push(SpecConstant { id: spec_id, name, ty, default });
        }
        out.sort_by_key(|c| c.id);
        Ok(out)
    }

    /// Which spec constant each workgroup dimension comes from: the components of
    /// the `WorkgroupSize` built-in, else of `LocalSizeId`.
    fn local_size_spec(&self, entry: &EntryPoint) -> [Option<u32>; 3] {
        let spec_of = |id: &u32| self.decorations.get(id).and_then(|d| d.spec_id);
        let builtin =
            self.decorations.iter().find_map(|(id, d)| (d.builtin == Some(BUILTIN_WORKGROUP_SIZE)).then_some(*id));
        let parts: Option<Vec<u32>> = match builtin.and_then(|id| self.constants.get(&id)) {
            Some(Constant::Composite(parts)) => Some(parts.clone()),
            _ => self
                .execution_modes
                .iter()
                .find(|m| m.entry == entry.id && m.mode == EXECUTION_MODE_LOCAL_SIZE_ID && m.by_id)
                .map(|m| m.operands.clone()),
        };
        let mut out = [None; 3];
        if let Some(parts) = parts {
            for (dim, id) in parts.iter().take(3).enumerate() {
                out[dim] = spec_of(id);
            }
        }
        out
    }

    fn local_size(&self, entry: &EntryPoint) -> Result<[u32; 3], ReflectError> {
        // The built-in wins over the execution mode, per the SPIR-V spec.
        let builtin =
            self.decorations.iter().find_map(|(id, d)| (d.builtin == Some(BUILTIN_WORKGROUP_SIZE)).then_some(*id));
        if let Some(id) = builtin {
            if let Some(Constant::Composite(parts)) = self.constants.get(&id) {
                return self.three_constants(parts, "WorkgroupSize");
            }
        }
        for mode in self.execution_modes.iter().filter(|m| m.entry == entry.id) {
            match (mode.mode, mode.by_id) {
                (EXECUTION_MODE_LOCAL_SIZE, false) => match mode.operands[..] {
                    [x, y, z, ..] => return Ok([x, y, z]),
                    _ => return Err(malformed("LocalSize needs 3 operands")),
                },
                (EXECUTION_MODE_LOCAL_SIZE_ID, true) => {
                    return self.three_constants(&mode.operands, "LocalSizeId");
                }
                _ => {}
            }
        }
        Err(malformed(format!("entry point \"{}\" has no LocalSize or LocalSizeId", entry.name)))
    }

    fn three_constants(&self, ids: &[u32], what: &str) -> Result<[u32; 3], ReflectError> {
        match ids {
            [x, y, z, ..] => Ok([self.constant_u32(*x)?, self.constant_u32(*y)?, self.constant_u32(*z)?]),
            _ => Err(malformed(format!("{what} needs 3 components"))),
        }
    }

    fn constant_u32(&self, id: u32) -> Result<u32, ReflectError> {
        match self.constants.get(&id) {
            Some(Constant::Scalar(v)) => {
                u32::try_from(*v).map_err(|_| malformed(format!("constant %{id} does not fit in 32 bits")))
            }
            _ => Err(malformed(format!("%{id} is not a scalar constant"))),
        }
    }

    fn ty(&self, id: u32) -> Result<&Ty, ReflectError> {
        self.types.get(&id).ok_or_else(|| malformed(format!("%{id} is not a known type")))
    }

    fn pointee(&self, var: &Variable) -> Result<u32, ReflectError> {
        match self.ty(var.type_id)? {
            Ty::Pointer { pointee, .. } => Ok(*pointee),
            _ => Err(malformed(format!("variable %{} is not a pointer", var.id))),
        }
    }

    fn binding(&self, var: &Variable, dec: &Decorations, binding: u32) -> Result<ReflectedBinding, ReflectError> {
        // Descriptor arrays (`buf[4]`, `buf[]`) take the kind of their element.
        let mut ty_id = self.pointee(var)?;
        let mut depth = 0;
        let ty = loop {
            match self.ty(ty_id)? {
                Ty::Array { element, .. } | Ty::RuntimeArray { element } => ty_id = *element,
                ty => break ty,
            }
            depth += 1;
            if depth > MAX_TYPE_DEPTH {
                return Err(malformed("descriptor array nesting too deep"));
            }
        };

        let struct_dec = self.decorations.get(&ty_id);
        let has = |f: fn(&Decorations) -> bool| struct_dec.is_some_and(f);
        let kind = match (var.storage, ty) {
            (storage_class::STORAGE_BUFFER, Ty::Struct { .. }) => DescriptorKind::StorageBuffer,
            (storage_class::UNIFORM, Ty::Struct { .. }) if has(|d| d.buffer_block) => DescriptorKind::StorageBuffer,
            (storage_class::UNIFORM, Ty::Struct { .. }) if has(|d| d.block) => DescriptorKind::UniformBuffer,
            (storage_class::UNIFORM_CONSTANT, Ty::Image { dim: IMAGE_DIM_BUFFER, sampled }) if *sampled != 2 => {
                DescriptorKind::UniformTexelBuffer
            }
            (storage_class::UNIFORM_CONSTANT, ty) => DescriptorKind::Other(describe_opaque(ty)),
            (storage, _) => DescriptorKind::Other(format!("storage class {storage}, type %{ty_id}")),
        };

        let (all_non_writable, all_non_readable) = match ty {
            Ty::Struct { members } if !members.is_empty() => {
                let member = |i: usize| self.member_decorations.get(&(ty_id, i as u32));
                (
                    (0..members.len()).all(|i| member(i).is_some_and(|m| m.non_writable)),
                    (0..members.len()).all(|i| member(i).is_some_and(|m| m.non_readable)),
                )
            }
            _ => (false, false),
        };
        let block_name = match ty {
            Ty::Struct { .. } => self.names.get(&ty_id).cloned().unwrap_or_default(),
            _ => String::new(),
        };

        Ok(ReflectedBinding {
            set: dec.set.unwrap_or(0),
            binding,
            variable_name: self.names.get(&var.id).cloned().unwrap_or_default(),
            block_name,
            kind,
            non_writable: dec.non_writable || all_non_writable,
            non_readable: dec.non_readable || all_non_readable,
        })
    }

    fn push_constants(&self, entry: &EntryPoint) -> Result<Option<PushConstantBlock>, ReflectError> {
        let candidates: Vec<&Variable> =
            self.variables.iter().filter(|v| v.storage == storage_class::PUSH_CONSTANT).collect();
        // Only SPIR-V >= 1.4 lists push constants in the interface, so the
        // interface can pick between several but cannot be required.
        let var = candidates.iter().find(|v| entry.interface.contains(&v.id)).or(candidates.first());
        let Some(var) = var else {
            return Ok(None);
        };

        let struct_id = self.pointee(var)?;
        let Ty::Struct { members } = self.ty(struct_id)? else {
            return Err(malformed("push-constant variable does not point to a struct"));
        };
        let mut out = Vec::with_capacity(members.len());
        for (index, &member_ty) in members.iter().enumerate() {
            let (offset, size) = self.member_extent(struct_id, index, member_ty, 0)?;
            out.push(PushConstantMember {
                name: self.member_names.get(&(struct_id, index as u32)).cloned().unwrap_or_default(),
                offset: to_u32(offset)?,
                size: to_u32(size)?,
                scalar: self.scalar_of(member_ty, 0),
            });
        }
        let size = out.iter().map(|m| u64::from(m.offset) + u64::from(m.size)).max().unwrap_or(0);
        Ok(Some(PushConstantBlock {
            block_name: self.names.get(&struct_id).cloned().unwrap_or_default(),
            size: to_u32(size)?,
            members: out,
        }))
    }

    /// The scalar a numeric type is made of, looking through vectors, matrices and arrays.
    fn scalar_of(&self, id: u32, depth: u32) -> Option<SpecType> {
        if depth > MAX_TYPE_DEPTH {
            return None;
        }
        match self.types.get(&id)? {
            Ty::Int { width, signed } => Some(SpecType::Int { width: *width, signed: *signed }),
            Ty::Float { width } => Some(SpecType::Float { width: *width }),
            Ty::Vector { component: inner, .. }
            | Ty::Matrix { column: inner, .. }
            | Ty::Array { element: inner, .. } => self.scalar_of(*inner, depth + 1),
            _ => None,
        }
    }

    /// `(offset, byte size)` of member `index` of struct `struct_id`.
    fn member_extent(
        &self,
        struct_id: u32,
        index: usize,
        member_ty: u32,
        depth: u32,
    ) -> Result<(u64, u64), ReflectError> {
        let dec = self.member_decorations.get(&(struct_id, index as u32));
        let offset = dec
            .and_then(|d| d.offset)
            .ok_or_else(|| malformed(format!("member {index} of struct %{struct_id} has no Offset")))?;
        let layout =
            MatrixLayout { stride: dec.and_then(|d| d.matrix_stride), row_major: dec.is_some_and(|d| d.row_major) };
        let size = self.byte_size(member_ty, layout, depth + 1)?;
        Ok((u64::from(offset), size))
    }

    fn byte_size(&self, id: u32, layout: MatrixLayout, depth: u32) -> Result<u64, ReflectError> {
        if depth > MAX_TYPE_DEPTH {
            return Err(malformed("type nesting too deep"));
        }
        let overflow = || malformed(format!("byte size of type %{id} overflows"));
        match self.ty(id)? {
            Ty::Bool => Ok(4),
            Ty::Int { width, .. } | Ty::Float { width } => {
                if *width == 0 || width % 8 != 0 {
                    return Err(malformed(format!("type %{id} has bit width {width}")));
                }
                Ok(u64::from(width / 8))
            }
            Ty::Vector { component, count } => {
                self.byte_size(*component, layout, depth + 1)?.checked_mul(u64::from(*count)).ok_or_else(overflow)
            }
            Ty::Matrix { column, columns } => {
                let rows = match self.ty(*column)? {
                    Ty::Vector { count, .. } => *count,
                    _ => return Err(malformed(format!("matrix %{id} column is not a vector"))),
                };
                match layout.stride {
                    // Each stride step holds one column (column-major) or one row.
                    Some(stride) => {
                        let steps = if layout.row_major { rows } else { *columns };
                        Ok(u64::from(stride) * u64::from(steps))
                    }
                    None => self
                        .byte_size(*column, layout, depth + 1)?
                        .checked_mul(u64::from(*columns))
                        .ok_or_else(overflow),
                }
            }
            Ty::Array { element, length } => {
                let length = match self.constants.get(length) {
                    Some(Constant::Scalar(v)) => *v,
                    _ => return Err(malformed(format!("array %{id} length is not a constant"))),
                };
                let stride = match self.decorations.get(&id).and_then(|d| d.array_stride) {
                    Some(stride) => u64::from(stride),
                    None => self.byte_size(*element, layout, depth + 1)?,
                };
                stride.checked_mul(length).ok_or_else(overflow)
            }
            Ty::RuntimeArray { .. } => {
                Err(malformed(format!("runtime array %{id} has no static size (not allowed in push constants)")))
            }
            Ty::Struct { members } => {
                let mut size = 0u64;
                for (index, &member_ty) in members.iter().enumerate() {
                    let (offset, member_size) = self.member_extent(id, index, member_ty, depth)?;
                    size = size.max(offset.checked_add(member_size).ok_or_else(overflow)?);
                }
                Ok(size)
            }
            // Buffer device addresses: 64-bit pointers, common in push constants.
            Ty::Pointer { storage: storage_class::PHYSICAL_STORAGE_BUFFER, .. } => Ok(8),
            _ => Err(malformed(format!("type %{id} has no byte size"))),
        }
    }
}

fn to_u32(v: u64) -> Result<u32, ReflectError> {
    u32::try_from(v).map_err(|_| malformed(format!("size or offset {v} does not fit in 32 bits")))
}

fn describe_opaque(ty: &Ty) -> String {
    match ty {
        Ty::Sampler => "sampler".into(),
        Ty::SampledImage => "combined image sampler".into(),
        Ty::AccelerationStructure => "acceleration structure".into(),
        Ty::Image { dim, sampled } => match (*dim, *sampled) {
            (IMAGE_DIM_BUFFER, 2) => "storage texel buffer".into(),
            (IMAGE_DIM_BUFFER, _) => "uniform texel buffer".into(),
            (IMAGE_DIM_SUBPASS_DATA, _) => "input attachment".into(),
            (_, 2) => "storage image".into(),
            _ => "sampled image".into(),
        },
        other => format!("uniform constant {other:?}"),
    }
}

fn opname(opcode: u32) -> &'static str {
    match opcode {
        op::NAME => "OpName",
        op::MEMBER_NAME => "OpMemberName",
        op::ENTRY_POINT => "OpEntryPoint",
        op::EXECUTION_MODE => "OpExecutionMode",
        op::EXECUTION_MODE_ID => "OpExecutionModeId",
        op::DECORATE => "OpDecorate",
        op::MEMBER_DECORATE => "OpMemberDecorate",
        op::CONSTANT | op::SPEC_CONSTANT => "OpConstant",
        op::CONSTANT_TRUE | op::CONSTANT_FALSE | op::SPEC_CONSTANT_TRUE | op::SPEC_CONSTANT_FALSE => {
            "OpConstantTrue/False"
        }
        op::CONSTANT_COMPOSITE | op::SPEC_CONSTANT_COMPOSITE => "OpConstantComposite",
        op::VARIABLE => "OpVariable",
        _ => "type declaration",
    }
}
