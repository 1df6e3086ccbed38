//! Kernel families. Each module's `//!` states its contract; each offers a plain-Rust CPU
//! reference beside the GPU kernel, records only into a caller's [`crate::Recorder`] and takes
//! caller-sized scratch.

pub mod copy;
pub mod dispatch_args;
pub mod fill;
pub mod flame;
// Written by `cargo xtask shaders`; its layout is the generator's, not rustfmt's.
#[rustfmt::skip]
pub mod generated;
pub mod loss;
pub mod model;
pub mod nn;
pub mod non_finite;
pub mod optim;
pub mod perceptual;
pub mod present;
pub mod probe;
pub mod radix_sort;
pub mod scan;
pub mod splat;
pub mod texel;

/// The generated declaration of the shader `name` (`glsl/shaders.toml`), for families that pick
/// a compiled variant by its name.
pub fn by_name(name: &str) -> Option<&'static crate::KernelDecl> {
    generated::ALL.iter().copied().find(|decl| decl.name == name)
}

/// Workgroup size of the 1-D element-wise kernels (fill, copy).
pub const ELEMENTWISE_WORKGROUP: u32 = 256;

/// An element count that an earlier dispatch wrote and the GPU reads, `min(count[0], capacity)`:
/// the indirect variants size their bindings and dispatches for `capacity`.
#[derive(Debug, Clone, Copy)]
pub struct GpuCount<'a> {
    /// One word, the count.
    pub count: crate::BufferRange<'a>,
    /// The most elements the work takes.
    pub capacity: usize,
}

impl<'a> GpuCount<'a> {
    /// `min(count[0], capacity)`.
    pub fn new(count: crate::BufferRange<'a>, capacity: usize) -> Self {
        Self { count, capacity }
    }
}

pub(crate) fn groups_for(n: usize, per_group: usize) -> u32 {
    u32::try_from(n.div_ceil(per_group)).expect("more workgroups than a u32 holds")
}

pub(crate) fn as_u32(n: usize, what: &str) -> u32 {
    u32::try_from(n).unwrap_or_else(|_| panic!("{what} = {n} does not fit the kernels' 32-bit indices"))
}

/// Plane `k` of `n` elements of the planar `buffer` as its own binding: the range from the
/// storage-aligned element at or before the plane's start (`alignment` bytes), and the plane's
/// offset in elements within it (for images whose planes together pass maxStorageBufferRange).
pub(crate) fn plane_binding<T: bytemuck::Pod>(
    buffer: &crate::Buffer<T>,
    k: usize,
    n: usize,
    alignment: u64,
) -> (crate::BufferRange<'_>, u32) {
    let align = (alignment as usize / size_of::<T>()).max(1);
    let start = k * n;
    let bound = start - start % align;
    (buffer.range(bound, start - bound + n), as_u32(start - bound, "plane offset"))
}

/// `binds` plus the `Count` binding of an indirect-count variant, when there is one.
pub(crate) fn with_count<'a>(
    mut binds: Vec<crate::Bind<'a>>,
    count: Option<crate::BufferRange<'a>>,
) -> Vec<crate::Bind<'a>> {
    binds.extend(count.map(|c| crate::bind("Count", c)));
    binds
}

/// Records `kernel` with one invocation per element of `n`, [`ELEMENTWISE_WORKGROUP`] a
/// workgroup; nothing when `n` is 0 (a zero-sized grid is not a valid dispatch).
pub(crate) fn dispatch_elementwise<P: crate::PushConstants>(
    rec: &mut crate::Recorder,
    kernel: &crate::Kernel<P>,
    binds: &[crate::Bind<'_>],
    params: &P,
    n: usize,
) {
    if n > 0 {
        rec.dispatch(kernel, binds, params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }
}

/// Panics unless `buffer[offset..offset + n]` lies inside `buffer`; `what` names the `n`
/// elements (`"words filled"`) for the message.
#[track_caller]
pub(crate) fn assert_span<T: bytemuck::Pod>(buffer: &crate::Buffer<T>, offset: usize, n: usize, what: &str) {
    buffer.assert_holds(offset.saturating_add(n), format_args!("{n} {what} at offset {offset}"));
}

/// The kernels of `decls`, in order, for families that keep several pipelines of one
/// push-constant type.
pub(crate) fn kernels<P: crate::PushConstants, const N: usize>(
    ctx: &crate::Context,
    decls: [&'static crate::KernelDecl; N],
) -> crate::Result<[crate::Kernel<P>; N]> {
    let built = decls.into_iter().map(|decl| crate::Kernel::new(ctx, decl)).collect::<crate::Result<Vec<_>>>()?;
    Ok(built.try_into().unwrap_or_else(|_| unreachable!("one kernel per declaration")))
}

/// The first `pixels` pixels of a planar float image: plane after plane from the buffer's
/// start, each `pixels` floats long (what the pack kernels read).
#[derive(Debug, Clone, Copy)]
pub struct PlanarImage<'a> {
    /// The planes.
    pub planes: &'a crate::Buffer<f32>,
    /// Pixels per plane.
    pub pixels: usize,
}

/// A kernel that binds each plane of a planar buffer on its own ([`plane_binding`]), with the
/// device's storage-buffer offset alignment those bindings start at.
#[derive(Debug, Clone)]
pub(crate) struct PlanarKernel<P: crate::PushConstants> {
    pub kernel: crate::Kernel<P>,
    alignment: u64,
}

impl<P: crate::PushConstants> PlanarKernel<P> {
    pub fn new(ctx: &crate::Context, decl: &crate::KernelDecl) -> crate::Result<Self> {
        Ok(Self { kernel: crate::Kernel::new(ctx, decl)?, alignment: ctx.caps().storage_buffer_offset_alignment })
    }

    /// The first `K` planes of `n` elements of `buffer`, each with its offset ([`plane_binding`]).
    pub fn planes<'a, T: bytemuck::Pod, const K: usize>(
        &self,
        buffer: &'a crate::Buffer<T>,
        n: usize,
    ) -> [(crate::BufferRange<'a>, u32); K] {
        std::array::from_fn(|k| plane_binding(buffer, k, n, self.alignment))
    }

    /// Records a pack kernel over the pixels of `image` (present, RGBA pack): its first `K`
    /// planes bound on their own as `Red`, `Green`, `Blue`, `Alpha` in turn, then `out`, the
    /// words it writes; `params` gets each plane's offset in its binding.
    pub fn record_pack<const K: usize>(
        &self,
        rec: &mut crate::Recorder,
        image: PlanarImage<'_>,
        out: crate::recorder::Bind<'_>,
        params: impl FnOnce([u32; K]) -> P,
    ) {
        let PlanarImage { planes, pixels } = image;
        planes.assert_holds(K * pixels, format_args!("the {K} planes of a pack of {pixels} pixels"));
        if pixels == 0 {
            return;
        }
        let planes: [_; K] = self.planes(planes, pixels);
        let names = ["Red", "Green", "Blue", "Alpha"];
        let mut binds: Vec<_> =
            planes.iter().zip(names).map(|(&(plane, _), name)| crate::recorder::bind(name, plane)).collect();
        binds.push(out);
        let params = params(planes.map(|(_, offset)| offset));
        dispatch_elementwise(rec, &self.kernel, &binds, &params, pixels);
    }
}
