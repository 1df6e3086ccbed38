//! Kernels from embedded SPIR-V with their interface declared in Rust and checked against the
//! SPIR-V when the pipeline is created.
//!
//! The GLSL source is the one place binding *numbers* live; a [`KernelDecl`] names each binding
//! by its block name (`layout(binding = N) readonly buffer Input { .. }` ↔ `BindingDecl { name:
//! "Input", access: Access::Read }`) and the recorder binds by that name. The push-constant
//! struct lives in Rust ([`push_constants!`]) and its member names and offsets must equal the
//! shader's block. Specialization constants are declared the same way ([`spec_constants!`]): every
//! `layout(constant_id = N) const uint NAME` of the shader is a member `NAME` with id `N` and the
//! same scalar type, set per pipeline by [`Kernel::specialized`] (a workgroup size taken from one,
//! `local_size_x_id`, is specialized with it). The engine's own declarations and structs are
//! generated from the SPIR-V by `cargo xtask shaders` ([`crate::kernels::generated`]), so they
//! agree by construction; the check still runs, for hand-built declarations and a stale `spirv/`.
//! A mismatch — a stale `spirv/`, a renamed member, a missing `readonly`, a spec constant Rust
//! does not set — is an [`Error::Kernel`] naming the binding or member.

use std::marker::PhantomData;
use std::sync::Arc;

use ash::vk;
use bytemuck::Pod;

use crate::context::{Context, Shared};
use crate::error::{Error, Result, VkContext};
use crate::pipelines::PipelineKey;
use crate::reflect::{self, DescriptorKind};

/// How a kernel uses a binding (one type with the xtask that generates the declarations).
pub use crate::reflect::Access;

/// One binding of a kernel, named by its GLSL block name (a storage buffer) or variable name (a
/// uniform texel buffer, `uniform textureBuffer Name;`, always [`Access::Read`]); the descriptor
/// type comes from the SPIR-V.
#[derive(Debug, Clone, Copy)]
pub struct BindingDecl {
    /// The GLSL block (type) name.
    pub name: &'static str,
    /// How the kernel uses it.
    pub access: Access,
}

/// A [`BindingDecl`], short enough for the `const` binding tables of kernel modules.
pub const fn binding(name: &'static str, access: Access) -> BindingDecl {
    BindingDecl { name, access }
}

/// A kernel's declaration: the single Rust-side statement of its interface.
#[derive(Debug)]
pub struct KernelDecl {
    /// Name used in errors, debug names and profiles.
    pub name: &'static str,
    /// SPIR-V bytes, embedded with [`include_spirv!`].
    pub spirv: &'static [u8],
    /// Every storage buffer the shader declares.
    pub bindings: &'static [BindingDecl],
}

/// A push-constant struct whose layout the engine can check against SPIR-V.
pub trait PushConstants: Pod {
    /// `(member name, byte offset)` in declaration order.
    const MEMBERS: &'static [(&'static str, u32)];
}

/// Kernels without push constants use `()`.
impl PushConstants for () {
    const MEMBERS: &'static [(&'static str, u32)] = &[];
}

/// The scalar type of a specialization constant (32 bits, as the Vulkan spec data is read).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecKind {
    /// `uint`.
    U32,
    /// `int`.
    I32,
    /// `float`.
    F32,
}

/// A Rust type that can carry a specialization constant.
pub trait SpecScalar: Pod {
    /// Its kind.
    const KIND: SpecKind;
}
impl SpecScalar for u32 {
    const KIND: SpecKind = SpecKind::U32;
}
impl SpecScalar for i32 {
    const KIND: SpecKind = SpecKind::I32;
}
impl SpecScalar for f32 {
    const KIND: SpecKind = SpecKind::F32;
}

/// One member of a [`SpecConstants`] struct.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpecMember {
    /// The GLSL constant's name.
    pub name: &'static str,
    /// Its `constant_id`.
    pub id: u32,
    /// Byte offset in the struct.
    pub offset: u32,
    /// Scalar type.
    pub kind: SpecKind,
}

/// A struct of specialization constants whose ids, names and types the engine checks against
/// SPIR-V ([`spec_constants!`]).
pub trait SpecConstants: Pod {
    /// The members in declaration order.
    const MEMBERS: &'static [SpecMember];
}

/// Kernels without specialization constants use `()`.
impl SpecConstants for () {
    const MEMBERS: &'static [SpecMember] = &[];
}

/// Declares a `#[repr(C)]` struct of specialization constants, each with its `constant_id`:
/// `pub struct TileSpec { pub tile: u32 = 0, pub scale: f32 = 1 }`.
#[macro_export]
macro_rules! spec_constants {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($(#[$field_meta:meta])* $field_vis:vis $field:ident : $ty:ty = $id:literal),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, ::bytemuck::Pod, ::bytemuck::Zeroable)]
        $vis struct $name { $($(#[$field_meta])* $field_vis $field: $ty),* }
        impl $crate::kernel::SpecConstants for $name {
            const MEMBERS: &'static [$crate::kernel::SpecMember] = &[$($crate::kernel::SpecMember {
                name: stringify!($field),
                id: $id,
                offset: ::core::mem::offset_of!($name, $field) as u32,
                kind: <$ty as $crate::kernel::SpecScalar>::KIND,
            }),*];
        }
    };
}

/// Declares a `#[repr(C)]` push-constant struct and its checked layout.
#[macro_export]
macro_rules! push_constants {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($(#[$field_meta:meta])* $field_vis:vis $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, ::bytemuck::Pod, ::bytemuck::Zeroable)]
        $vis struct $name { $($(#[$field_meta])* $field_vis $field: $ty),* }
        impl $crate::kernel::PushConstants for $name {
            const MEMBERS: &'static [(&'static str, u32)] =
                &[$((stringify!($field), ::core::mem::offset_of!($name, $field) as u32)),*];
        }
    };
}

/// Embeds `spirv/<name>.spv` (4-byte aligned) from the workspace's committed SPIR-V.
#[macro_export]
macro_rules! include_spirv {
    ($name:literal) => {{
        #[repr(C, align(4))]
        struct Aligned<B: ?Sized>(B);
        static ALIGNED: &Aligned<[u8]> =
            &Aligned(*include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../spirv/", $name, ".spv")));
        &ALIGNED.0
    }};
}

/// The descriptor type of a binding, as the SPIR-V declares it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BindingKind {
    /// A storage buffer (`buffer` block).
    Storage,
    /// A uniform texel buffer (`textureBuffer`), bound with [`crate::recorder::bind_texels`].
    UniformTexels,
}

impl BindingKind {
    pub(crate) fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
            BindingKind::UniformTexels => vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct ResolvedBinding {
    pub name: &'static str,
    pub binding: u32,
    pub access: Access,
    pub kind: BindingKind,
}

pub(crate) struct KernelInner {
    pub shared: Arc<Shared>,
    pub name: &'static str,
    pub pipeline: vk::Pipeline,
    pub layout: vk::PipelineLayout,
    pub set_layout: vk::DescriptorSetLayout,
    pub bindings: Vec<ResolvedBinding>,
    pub push_bytes: u32,
    pub local_size: [u32; 3],
}

impl Drop for KernelInner {
    fn drop(&mut self) {
        // SAFETY: the last handle is gone and recorders keep kernels alive until their fence
        // signalled, so no command buffer in flight uses these objects.
        unsafe {
            self.shared.device.destroy_pipeline(self.pipeline, None);
            self.shared.device.destroy_pipeline_layout(self.layout, None);
            self.shared.device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

/// A compute pipeline whose push constants are `P`.
pub struct Kernel<P: PushConstants = ()> {
    pub(crate) inner: Arc<KernelInner>,
    _push: PhantomData<fn(P)>,
}

impl<P: PushConstants> Clone for Kernel<P> {
    fn clone(&self) -> Self {
        Self { inner: Arc::clone(&self.inner), _push: PhantomData }
    }
}

impl<P: PushConstants> std::fmt::Debug for Kernel<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Kernel(\"{}\", local size {:?})", self.inner.name, self.inner.local_size)
    }
}

impl<P: PushConstants> Kernel<P> {
    /// Creates the pipeline after checking `decl` and `P` against the SPIR-V (which must declare
    /// no specialization constants: see [`Kernel::specialized`]); one already built on this
    /// context for the same declaration is shared (`pipelines`' module docs).
    pub fn new(ctx: &Context, decl: &KernelDecl) -> Result<Self> {
        Self::specialized(ctx, decl, &())
    }

    /// Creates the pipeline with the specialization constants `spec`, after checking `decl`,
    /// `P` and `S` against the SPIR-V.
    pub fn specialized<S: SpecConstants>(ctx: &Context, decl: &KernelDecl, spec: &S) -> Result<Self> {
        Self::specialized_on(&ctx.shared, decl, spec)
    }

    /// [`Kernel::specialized`] for kernel families that keep the device, not a context.
    pub(crate) fn specialized_on<S: SpecConstants>(shared: &Arc<Shared>, decl: &KernelDecl, spec: &S) -> Result<Self> {
        // Checked every time (no device work), so a wrong `P` or `S` is refused even when the
        // pipeline is already built.
        let checked = check_interface_specialized::<P, S>(decl, spec)?;
        let push_bytes = size_of::<P>() as u32;
        let key = PipelineKey::new(decl, bytemuck::bytes_of(spec), push_bytes);
        if let Some(inner) = shared.pipelines.get(&key) {
            return Ok(Self { inner, _push: PhantomData });
        }
        let inner = Arc::new(create_pipeline(shared, decl, checked, push_bytes, bytemuck::bytes_of(spec), S::MEMBERS)?);
        shared.pipelines.insert(key, &inner);
        Ok(Self { inner, _push: PhantomData })
    }

    /// The declared name.
    pub fn name(&self) -> &'static str {
        self.inner.name
    }

    /// Whether `other` runs the same pipeline object (built once on this context and shared).
    pub fn shares_pipeline_with<Q: PushConstants>(&self, other: &Kernel<Q>) -> bool {
        Arc::ptr_eq(&self.inner, &other.inner)
    }

    /// Workgroup size from the SPIR-V.
    pub fn local_size(&self) -> [u32; 3] {
        self.inner.local_size
    }

    /// Invocations per workgroup.
    pub fn invocations(&self) -> u32 {
        self.inner.local_size.iter().product()
    }
}

fn problem(decl: &KernelDecl, text: String) -> Error {
    Error::Kernel { kernel: decl.name.into(), problem: text }
}

struct Checked {
    bindings: Vec<ResolvedBinding>,
    local_size: [u32; 3],
    entry_point: std::ffi::CString,
    iface: reflect::ShaderInterface,
}

/// The check itself, separate from pipeline creation so it can be tested without a device.
/// Returns the workgroup size.
pub fn check_declaration<P: PushConstants>(decl: &KernelDecl) -> Result<[u32; 3]> {
    check_interface_specialized::<P, ()>(decl, &()).map(|c| c.local_size)
}

/// [`check_declaration`] for a specialized kernel: returns the workgroup size `spec` gives.
pub fn check_specialized_declaration<P: PushConstants, S: SpecConstants>(
    decl: &KernelDecl,
    spec: &S,
) -> Result<[u32; 3]> {
    check_interface_specialized::<P, S>(decl, spec).map(|c| c.local_size)
}

fn check_interface_specialized<P: PushConstants, S: SpecConstants>(decl: &KernelDecl, spec: &S) -> Result<Checked> {
    let stale = "(is spirv/ stale? run `cargo xtask shaders`)";
    let mut checked = check_interface::<P>(decl)?;
    let iface = &checked.iface;
    for member in S::MEMBERS {
        let Some(found) = iface.spec_constants.iter().find(|c| c.id == member.id) else {
            return Err(problem(
                decl,
                format!(
                    "specialization constant \"{}\" (constant_id {}) is declared in Rust but not in the shader {stale}",
                    member.name, member.id
                ),
            ));
        };
        if found.name != member.name {
            return Err(problem(
                decl,
                format!(
                    "constant_id {} is \"{}\" in Rust but \"{}\" in the shader {stale}",
                    member.id, member.name, found.name
                ),
            ));
        }
        let want = match member.kind {
            SpecKind::U32 => reflect::SpecType::Int { width: 32, signed: false },
            SpecKind::I32 => reflect::SpecType::Int { width: 32, signed: true },
            SpecKind::F32 => reflect::SpecType::Float { width: 32 },
        };
        if found.ty != want {
            return Err(problem(
                decl,
                format!(
                    "specialization constant \"{}\" is {:?} in Rust but {:?} in the shader",
                    member.name, member.kind, found.ty
                ),
            ));
        }
    }
    if let Some(missing) = iface.spec_constants.iter().find(|c| !S::MEMBERS.iter().any(|m| m.id == c.id)) {
        return Err(problem(
            decl,
            format!(
                "the shader's specialization constant \"{}\" (constant_id {}) is not declared in Rust {stale}",
                missing.name, missing.id
            ),
        ));
    }
    let bytes = bytemuck::bytes_of(spec);
    let values: Vec<(u32, u32)> = S::MEMBERS
        .iter()
        .map(|m| {
            let at = m.offset as usize;
            (m.id, u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]))
        })
        .collect();
    checked.local_size = iface.specialized_local_size(&values);
    if checked.local_size.contains(&0) {
        return Err(problem(decl, format!("specialization gives a workgroup size {:?}", checked.local_size)));
    }
    Ok(checked)
}

fn check_interface<P: PushConstants>(decl: &KernelDecl) -> Result<Checked> {
    let stale = "(is spirv/ stale? run `cargo xtask shaders`)";
    let words = reflect::words_from_bytes(decl.spirv).map_err(|e| problem(decl, format!("corrupt SPIR-V: {e}")))?;
    let iface = reflect::reflect(&words).map_err(|e| problem(decl, format!("corrupt SPIR-V: {e}")))?;
    let mut resolved = Vec::new();
    for wanted in decl.bindings {
        let found = iface
            .bindings
            .iter()
            .find(|b| b.block_name == wanted.name || (b.block_name.is_empty() && b.variable_name == wanted.name));
        let Some(found) = found else {
            return Err(problem(
                decl,
                format!("binding \"{}\" is declared in Rust but not in the shader {stale}", wanted.name),
            ));
        };
        if found.set != 0 {
            return Err(problem(
                decl,
                format!("binding \"{}\" is in descriptor set {}; kernels use set 0 only", wanted.name, found.set),
            ));
        }
        let kind = match found.kind {
            DescriptorKind::StorageBuffer => BindingKind::Storage,
            // Texel buffers are sampled: read-only whatever the shader says.
            DescriptorKind::UniformTexelBuffer if wanted.access == Access::Read => BindingKind::UniformTexels,
            DescriptorKind::UniformTexelBuffer => {
                return Err(problem(
                    decl,
                    format!("binding \"{}\" is a uniform texel buffer, so it must be declared Read", wanted.name),
                ));
            }
            _ => {
                return Err(problem(
                    decl,
                    format!(
                        "binding \"{}\" is a {:?}, not a storage buffer or uniform texel buffer",
                        wanted.name, found.kind
                    ),
                ));
            }
        };
        match wanted.access {
            _ if kind == BindingKind::UniformTexels => {}
            Access::Read if !found.non_writable => {
                return Err(problem(
                    decl,
                    format!(
                        "binding \"{}\" is declared Read but the shader does not mark it readonly {stale}",
                        wanted.name
                    ),
                ));
            }
            Access::Write | Access::ReadWrite if found.non_writable => {
                return Err(problem(
                    decl,
                    format!(
                        "binding \"{}\" is declared {:?} but the shader marks it readonly {stale}",
                        wanted.name, wanted.access
                    ),
                ));
            }
            Access::ReadWrite if found.non_readable => {
                return Err(problem(
                    decl,
                    format!("binding \"{}\" is declared ReadWrite but the shader marks it writeonly", wanted.name),
                ));
            }
            _ => {}
        }
        if resolved.iter().any(|r: &ResolvedBinding| r.name == wanted.name) {
            return Err(problem(decl, format!("binding \"{}\" is declared twice", wanted.name)));
        }
        resolved.push(ResolvedBinding { name: wanted.name, binding: found.binding, access: wanted.access, kind });
    }
    for shader_binding in &iface.bindings {
        if !resolved.iter().any(|r| r.binding == shader_binding.binding && shader_binding.set == 0) {
            return Err(problem(
                decl,
                format!(
                    "the shader's binding {} (\"{}\") is not declared in Rust {stale}",
                    shader_binding.binding, shader_binding.block_name
                ),
            ));
        }
    }
    let rust_size = size_of::<P>() as u32;
    match (&iface.push_constants, rust_size) {
        (None, 0) => {}
        (None, _) => {
            return Err(problem(
                decl,
                format!("Rust declares {rust_size} bytes of push constants; the shader has none {stale}"),
            ))
        }
        (Some(block), 0) => {
            return Err(problem(
                decl,
                format!("the shader has push constants \"{}\"; Rust declares none", block.block_name),
            ))
        }
        (Some(block), _) => {
            if block.members.len() != P::MEMBERS.len() {
                return Err(problem(
                    decl,
                    format!(
                        "push constants: the shader has {} members, Rust {} {stale}",
                        block.members.len(),
                        P::MEMBERS.len()
                    ),
                ));
            }
            for (member, &(name, offset)) in block.members.iter().zip(P::MEMBERS) {
                if member.name != name || member.offset != offset {
                    return Err(problem(decl, format!(
                        "push constant \"{name}\" at offset {offset} in Rust, but the shader has \"{}\" at offset {} {stale}",
                        member.name, member.offset
                    )));
                }
            }
            if block.size != rust_size {
                return Err(problem(
                    decl,
                    format!("push constants are {} bytes in the shader and {rust_size} in Rust", block.size),
                ));
            }
        }
    }
    let entry_point = std::ffi::CString::new(iface.entry_point.clone())
        .map_err(|_| problem(decl, "entry point name contains NUL".into()))?;
    Ok(Checked { bindings: resolved, local_size: iface.local_size, entry_point, iface })
}

fn create_pipeline(
    shared: &Arc<Shared>,
    decl: &KernelDecl,
    checked: Checked,
    push_bytes: u32,
    spec_data: &[u8],
    spec_members: &[SpecMember],
) -> Result<KernelInner> {
    let Checked { bindings, local_size, entry_point, .. } = checked;
    let device = &shared.device;
    let invocations: u64 = local_size.iter().map(|&s| u64::from(s)).product();
    if invocations > u64::from(crate::vk::device::REQUIRED_WORKGROUP_INVOCATIONS) {
        return Err(problem(
            decl,
            format!(
                "workgroup of {invocations} invocations exceeds the {} the engine checks devices for",
                crate::vk::device::REQUIRED_WORKGROUP_INVOCATIONS
            ),
        ));
    }
    let words = reflect::words_from_bytes(decl.spirv).map_err(|e| problem(decl, e.to_string()))?;
    let module_info = vk::ShaderModuleCreateInfo::default().code(&words);
    // SAFETY: the words were checked to be SPIR-V by the reflection pass.
    let module = unsafe { device.create_shader_module(&module_info, None) }
        .vk_context(|| format!("vkCreateShaderModule(\"{}\")", decl.name))?;
    let layout_bindings: Vec<_> = bindings
        .iter()
        .map(|b| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(b.binding)
                .descriptor_type(b.kind.descriptor_type())
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
        })
        .collect();
    let destroy_module = || {
        // SAFETY: the module is used only during pipeline creation.
        unsafe { device.destroy_shader_module(module, None) }
    };
    let set_info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings);
    // SAFETY: valid create info.
    let set_layout = match unsafe { device.create_descriptor_set_layout(&set_info, None) } {
        Ok(l) => l,
        Err(e) => {
            destroy_module();
            return Err(Error::vk(format!("vkCreateDescriptorSetLayout(\"{}\")", decl.name), e));
        }
    };
    let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: push_bytes }];
    let set_layouts = [set_layout];
    let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
    if push_bytes > 0 {
        layout_info = layout_info.push_constant_ranges(&ranges);
    }
    // SAFETY: valid create info.
    let layout = match unsafe { device.create_pipeline_layout(&layout_info, None) } {
        Ok(l) => l,
        Err(e) => {
            destroy_module();
            // SAFETY: unused.
            unsafe { device.destroy_descriptor_set_layout(set_layout, None) };
            return Err(Error::vk(format!("vkCreatePipelineLayout(\"{}\")", decl.name), e));
        }
    };
    let map_entries: Vec<vk::SpecializationMapEntry> = spec_members
        .iter()
        .map(|m| vk::SpecializationMapEntry { constant_id: m.id, offset: m.offset, size: 4 })
        .collect();
    let spec_info = vk::SpecializationInfo::default().map_entries(&map_entries).data(spec_data);
    let mut stage = vk::PipelineShaderStageCreateInfo::default()
        .stage(vk::ShaderStageFlags::COMPUTE)
        .module(module)
        .name(&entry_point);
    if !map_entries.is_empty() {
        stage = stage.specialization_info(&spec_info);
    }
    let info = vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout);
    let created = {
        let _shared_cache = shared.pipelines.reading();
        // SAFETY: module and layout are alive; the interface was checked against the layout; the
        // cache is not being merged into (read guard).
        unsafe { device.create_compute_pipelines(shared.pipelines.cache, &[info], None) }
    };
    destroy_module();
    let pipeline = match created {
        Ok(p) => p[0],
        Err((_, e)) => {
            // SAFETY: unused.
            unsafe {
                device.destroy_pipeline_layout(layout, None);
                device.destroy_descriptor_set_layout(set_layout, None);
            }
            return Err(Error::vk(format!("vkCreateComputePipelines(\"{}\")", decl.name), e));
        }
    };
    shared.set_name(pipeline, decl.name);
    shared.set_name(layout, decl.name);
    shared.set_name(set_layout, decl.name);
    Ok(KernelInner {
        shared: Arc::clone(shared),
        name: decl.name,
        pipeline,
        layout,
        set_layout,
        bindings,
        push_bytes,
        local_size,
    })
}
