//! The kernel model xtask generates `engine/src/kernels/generated.rs` from: per `[[shader]]`, the
//! bindings (named and with the access their `readonly`/`writeonly` give), the push-constant block
//! and the specialization constants, read from the compiled SPIR-V with the engine's own
//! reflection (the `texavatars-reflect` crate), so the declaration is true by construction.
//!
//! Push-constant structs are named after the GLSL block's type name (or the entry's
//! `push_constants` in the manifest) and shared by every kernel whose block has the same name and
//! layout; one name with two layouts is an error naming both, because a silently invented second
//! name would make call sites guess which struct is which. Spec-constant structs are named after the source file (`gemm_conv.comp` →
//! `GemmConvSpec`) and shared the same way.

use std::collections::BTreeMap;

pub use reflect::Access;
use reflect::{DescriptorKind, SpecType};

use crate::manifest::Entry;

/// One member of a generated `#[repr(C)]` struct: name and Rust type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub ty: String,
}

/// A spec constant: name, Rust scalar type and `constant_id`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecField {
    pub name: String,
    pub ty: &'static str,
    pub id: u32,
}

/// A kernel using a spec-constant layout: `(kernel, source file stem)`.
type SpecUser = (String, String);

/// What one `[[shader]]` declares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Kernel {
    pub name: String,
    /// `(binding name, access)` in binding-number order.
    pub bindings: Vec<(String, Access)>,
    /// Name of the push-constant struct, if the shader has a block.
    pub push: Option<String>,
    /// Name of the spec-constant struct, if the shader has spec constants.
    pub spec: Option<String>,
}

/// Everything the generated module holds besides the flags.
#[derive(Debug, Default)]
pub struct Model {
    pub kernels: Vec<Kernel>,
    /// Struct name → (fields, kernels using it).
    pub push_structs: BTreeMap<String, (Vec<Field>, Vec<String>)>,
    pub spec_structs: BTreeMap<String, (Vec<SpecField>, Vec<String>)>,
}

/// Reads every compiled module; errors name the shader.
pub fn model(modules: &[(&Entry, Vec<u8>)]) -> Result<Model, String> {
    let mut out = Model::default();
    // Spec-constant layouts with their users `(kernel, source stem)`; named once all are known.
    let mut spec_layouts: Vec<(Vec<SpecField>, Vec<SpecUser>)> = Vec::new();
    let mut kernel_spec = Vec::new();
    for (entry, bytes) in modules {
        let at = |e: String| format!("shader `{}`: {e}", entry.name);
        let words = reflect::words_from_bytes(bytes).map_err(|e| at(e.to_string()))?;
        let iface = reflect::reflect(&words).map_err(|e| at(e.to_string()))?;
        let mut bindings = Vec::new();
        for b in &iface.bindings {
            if b.set != 0 {
                return Err(at(format!(
                    "binding {} is in descriptor set {}; kernels use set 0 only",
                    b.binding, b.set
                )));
            }
            let (name, access) = match b.kind {
                DescriptorKind::StorageBuffer => (b.block_name.clone(), b.storage_access()),
                // Texel buffers are sampled: read-only whatever the shader says.
                DescriptorKind::UniformTexelBuffer => (b.variable_name.clone(), Access::Read),
                ref other => return Err(at(format!("binding {} is a {other:?}, which kernels do not use", b.binding))),
            };
            if name.is_empty() {
                return Err(at(format!("binding {} has no name", b.binding)));
            }
            bindings.push((name, access));
        }
        let push = match &iface.push_constants {
            None => None,
            Some(block) => {
                let fields = push_fields(block).map_err(at)?;
                let name = match (&entry.push_constants, block.block_name.is_empty()) {
                    (Some(name), _) => name.clone(),
                    (None, true) => format!("{}Push", camel(&entry.name)),
                    (None, false) => block.block_name.clone(),
                };
                let slot = out.push_structs.entry(name.clone()).or_insert_with(|| (fields.clone(), Vec::new()));
                if slot.0 != fields {
                    return Err(at(format!(
                        "push-constant block `{name}` has a different layout than in {} (name one of them with `push_constants = \"…\"` in glsl/shaders.toml)",
                        slot.1.join(", ")
                    )));
                }
                slot.1.push(entry.name.clone());
                Some(name)
            }
        };
        let spec = if iface.spec_constants.is_empty() {
            None
        } else {
            let fields = iface
                .spec_constants
                .iter()
                .map(|c| {
                    let ty = scalar(c.ty).ok_or_else(|| at(format!("spec constant `{}` is {:?}", c.name, c.ty)))?;
                    if c.name.is_empty() {
                        return Err(at(format!("spec constant {} has no name", c.id)));
                    }
                    Ok(SpecField { name: c.name.clone(), ty, id: c.id })
                })
                .collect::<Result<Vec<_>, String>>()?;
            let stem = entry.source.rsplit('/').next().unwrap_or(&entry.source);
            let stem = stem.split('.').next().unwrap_or(stem).to_owned();
            let slot = match spec_layouts.iter().position(|(f, _)| *f == fields) {
                Some(i) => i,
                None => {
                    spec_layouts.push((fields, Vec::new()));
                    spec_layouts.len() - 1
                }
            };
            spec_layouts[slot].1.push((entry.name.clone(), stem));
            Some(slot)
        };
        kernel_spec.push(spec);
        out.kernels.push(Kernel { name: entry.name.clone(), bindings, push, spec: None });
    }
    // The shortest source file name among a layout's users names it (`gemm_wgrad.comp` over
    // `gemm_wgrad_texel.comp`), so the name does not depend on manifest order; a clash takes the
    // first kernel's name.
    let mut names = Vec::new();
    for (fields, users) in spec_layouts {
        let stem =
            users.iter().map(|(_, stem)| stem).min_by_key(|s| (s.len(), s.as_str())).cloned().unwrap_or_default();
        let mut name = format!("{}Spec", camel(&stem));
        if out.spec_structs.contains_key(&name) {
            name = format!("{}Spec", camel(&users[0].0));
        }
        out.spec_structs.insert(name.clone(), (fields, users.into_iter().map(|(kernel, _)| kernel).collect()));
        names.push(name);
    }
    for (kernel, slot) in out.kernels.iter_mut().zip(kernel_spec) {
        kernel.spec = slot.map(|i: usize| names[i].clone());
    }
    Ok(out)
}

fn scalar(ty: SpecType) -> Option<&'static str> {
    match ty {
        SpecType::Int { width: 32, signed: false } => Some("u32"),
        SpecType::Int { width: 32, signed: true } => Some("i32"),
        SpecType::Float { width: 32 } => Some("f32"),
        _ => None,
    }
}

/// Rust fields for a push-constant block: 32-bit scalars, or arrays of them for vectors and
/// arrays. `#[repr(C)]` packs 4-byte members back to back, so a gap in the GLSL layout (a vec4
/// after a float) is refused rather than silently misplaced.
fn push_fields(block: &reflect::PushConstantBlock) -> Result<Vec<Field>, String> {
    let mut fields = Vec::new();
    let mut at = 0;
    for m in &block.members {
        let ty = m.scalar.and_then(scalar).ok_or_else(|| {
            format!("push constant `{}` is not made of 32-bit scalars (vectors and arrays of them are)", m.name)
        })?;
        if m.offset != at {
            return Err(format!(
                "push constant `{}` is at offset {} after {at} bytes of members: add an explicit pad member",
                m.name, m.offset
            ));
        }
        let count = m.size / 4;
        let ty = if count == 1 { ty.to_owned() } else { format!("[{ty}; {count}]") };
        fields.push(Field { name: m.name.clone(), ty });
        at += m.size;
    }
    if block.size != at {
        return Err(format!("push-constant block `{}` has trailing padding", block.block_name));
    }
    Ok(fields)
}

/// `scan_reduce` → `ScanReduce`.
pub fn camel(snake: &str) -> String {
    snake
        .split('_')
        .map(|part| {
            let mut chars = part.chars();
            chars.next().map_or_else(String::new, |c| c.to_ascii_uppercase().to_string() + chars.as_str())
        })
        .collect()
}
