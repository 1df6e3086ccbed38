//! Buffers: RAII over a `VkBuffer` and its gpu-allocator allocation, typed by element
//! (`bytemuck::Pod`), with a debug name on both.
//!
//! Kinds: [`MemoryKind::DeviceLocal`] (fast, not mappable), [`MemoryKind::Upload`] (host-visible,
//! written by the host, read by the GPU) and [`MemoryKind::Readback`] (host-visible and cached,
//! written by the GPU, read by the host). Every buffer is usable as storage, transfer source and
//! destination, indirect-argument and uniform texel buffer (views made on first use, kept with it).
//!
//! A `Buffer<T>` is a shared handle: `clone` shares the GPU buffer. Recorders hold a handle
//! for every buffer they use, so destruction waits for the submission's fence. A zero-length
//! buffer is legal; it is backed by a few bytes so it can still be bound.

use std::marker::PhantomData;
use std::sync::{Arc, Mutex};

use ash::vk;
use bytemuck::Pod;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

use crate::context::{Context, Shared};
use crate::error::{Error, Result, VkContext};

/// Where a buffer's memory lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MemoryKind {
    /// Device-local; reached from the host only through staging copies.
    DeviceLocal,
    /// Host-visible, for data the host writes and the GPU reads.
    Upload,
    /// Host-visible and cached, for data the GPU writes and the host reads.
    Readback,
}

impl MemoryKind {
    /// Whether the host can map this memory.
    pub fn is_host_visible(self) -> bool {
        !matches!(self, MemoryKind::DeviceLocal)
    }
}

/// Smallest physical size, so empty buffers can be created and bound.
const MIN_BYTES: u64 = 16;

/// The element format a uniform texel-buffer view reads a buffer's words as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TexelFormat {
    /// One `float` per texel (`VK_FORMAT_R32_SFLOAT`).
    F32,
    /// Four `float`s per texel (`VK_FORMAT_R32G32B32A32_SFLOAT`).
    F32x4,
    /// One `uint` per texel (`VK_FORMAT_R32_UINT`, a `utextureBuffer`).
    U32,
}

impl TexelFormat {
    /// Bytes per texel.
    pub fn bytes(self) -> u64 {
        match self {
            TexelFormat::F32 | TexelFormat::U32 => 4,
            TexelFormat::F32x4 => 16,
        }
    }

    pub(crate) fn vk(self) -> vk::Format {
        match self {
            TexelFormat::F32 => vk::Format::R32_SFLOAT,
            TexelFormat::F32x4 => vk::Format::R32G32B32A32_SFLOAT,
            TexelFormat::U32 => vk::Format::R32_UINT,
        }
    }
}

/// A texel-buffer view: format, byte offset, byte range, handle.
type View = (TexelFormat, u64, u64, vk::BufferView);

pub(crate) struct BufferInner {
    pub shared: Arc<Shared>,
    pub handle: vk::Buffer,
    allocation: Option<Allocation>,
    pub bytes: u64,
    pub kind: MemoryKind,
    pub name: String,
    /// Views created on first use and kept for the buffer's life (a training loop binds the
    /// same tensors every iteration).
    views: Mutex<Vec<View>>,
}

impl Drop for BufferInner {
    fn drop(&mut self) {
        for &(_, _, _, view) in self.views.get_mut().unwrap_or_else(std::sync::PoisonError::into_inner).iter() {
            // SAFETY: as for the buffer below: no submission in flight still uses the view.
            unsafe { self.shared.device.destroy_buffer_view(view, None) };
        }
        if let Some(allocation) = self.allocation.take() {
            if let Some(allocator) = self.shared.allocator().as_mut() {
                let _ = allocator.free(allocation);
            }
        }
        // SAFETY: the last handle is gone; submissions that used the buffer hold handles until
        // their fence signalled, so the GPU no longer uses it.
        unsafe { self.shared.device.destroy_buffer(self.handle, None) };
    }
}

/// An untyped buffer handle; what recorders track.
#[derive(Clone)]
pub struct RawBuffer(pub(crate) Arc<BufferInner>);

impl std::fmt::Debug for RawBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RawBuffer(\"{}\", {} bytes, {:?})", self.0.name, self.0.bytes, self.0.kind)
    }
}

impl RawBuffer {
    fn new(ctx_shared: &Arc<Shared>, bytes: u64, kind: MemoryKind, name: &str) -> Result<Self> {
        let shared = Arc::clone(ctx_shared);
        let physical = bytes.max(MIN_BYTES).next_multiple_of(4);
        let info = vk::BufferCreateInfo::default()
            .size(physical)
            .usage(
                vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_SRC
                    | vk::BufferUsageFlags::TRANSFER_DST
                    | vk::BufferUsageFlags::INDIRECT_BUFFER
                    | vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info; the buffer is destroyed in `BufferInner::drop`.
        let handle = unsafe { shared.device.create_buffer(&info, None) }
            .vk_context(|| format!("vkCreateBuffer(\"{name}\", {bytes} bytes)"))?;
        shared.set_name(handle, name);
        // SAFETY: `handle` was just created on this device.
        let requirements = unsafe { shared.device.get_buffer_memory_requirements(handle) };
        let location = match kind {
            MemoryKind::DeviceLocal => MemoryLocation::GpuOnly,
            MemoryKind::Upload => MemoryLocation::CpuToGpu,
            MemoryKind::Readback => MemoryLocation::GpuToCpu,
        };
        // An injected fault fails as an exhausted heap does (`crate::fault`).
        let allocated = if shared.faults.alloc_fails() {
            Err(gpu_allocator::AllocationError::OutOfMemory)
        } else {
            shared.allocator().as_mut().expect("allocator alive while the context is").allocate(&AllocationCreateDesc {
                name,
                requirements,
                location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            })
        };
        let destroy = || {
            // SAFETY: the buffer has no memory bound and no other user.
            unsafe { shared.device.destroy_buffer(handle, None) }
        };
        let allocation = match allocated {
            Ok(a) => a,
            Err(e) => {
                destroy();
                return Err(Error::Allocation { name: name.into(), size: bytes, reason: e.to_string() });
            }
        };
        if kind.is_host_visible() && !allocation.memory_properties().contains(vk::MemoryPropertyFlags::HOST_COHERENT) {
            let _ = shared.allocator().as_mut().map(|a| a.free(allocation));
            destroy();
            return Err(Error::Allocation {
                name: name.into(),
                size: bytes,
                reason: "host-visible memory is not host-coherent; the engine maps only coherent memory".into(),
            });
        }
        // SAFETY: the allocation satisfies the buffer's requirements and is bound once.
        let bound = unsafe { shared.device.bind_buffer_memory(handle, allocation.memory(), allocation.offset()) };
        if let Err(e) = bound {
            let _ = shared.allocator().as_mut().map(|a| a.free(allocation));
            destroy();
            return Err(Error::vk(format!("vkBindBufferMemory(\"{name}\")"), e));
        }
        let raw = RawBuffer(Arc::new(BufferInner {
            shared,
            handle,
            allocation: Some(allocation),
            bytes,
            kind,
            name: name.into(),
            views: Mutex::default(),
        }));
        if raw.0.shared.options.noise_fill {
            raw.fill_with_noise()?;
        }
        Ok(raw)
    }

    /// The Vulkan handle (for hosts that record their own commands).
    pub fn handle(&self) -> vk::Buffer {
        self.0.handle
    }

    /// Logical size in bytes.
    pub fn size_bytes(&self) -> u64 {
        self.0.bytes
    }

    /// Memory kind.
    pub fn kind(&self) -> MemoryKind {
        self.0.kind
    }

    /// Debug name.
    pub fn name(&self) -> &str {
        &self.0.name
    }

    /// The view reading `bytes` from byte `offset` as `format` texels, created on first use.
    pub(crate) fn texel_view(&self, format: TexelFormat, offset: u64, bytes: u64) -> Result<vk::BufferView> {
        let mut views = self.0.views.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(&(.., view)) = views.iter().find(|v| (v.0, v.1, v.2) == (format, offset, bytes)) {
            return Ok(view);
        }
        let info =
            vk::BufferViewCreateInfo::default().buffer(self.0.handle).format(format.vk()).offset(offset).range(bytes);
        // SAFETY: the caller checked offset alignment, range and texel count against the device's
        // limits; the buffer has UNIFORM_TEXEL_BUFFER usage; the view is destroyed with it.
        let view = unsafe { self.0.shared.device.create_buffer_view(&info, None) }
            .vk_context(|| format!("vkCreateBufferView(\"{}\", {format:?})", self.0.name))?;
        views.push((format, offset, bytes, view));
        Ok(view)
    }

    pub(crate) fn physical_bytes(&self) -> u64 {
        self.0.bytes.max(MIN_BYTES).next_multiple_of(4)
    }

    fn mapped_ptr(&self) -> *mut u8 {
        assert!(self.0.kind.is_host_visible(), "buffer \"{}\" is device-local and cannot be mapped", self.0.name);
        let allocation = self.0.allocation.as_ref().expect("allocation lives as long as the buffer");
        allocation.mapped_ptr().expect("gpu-allocator maps host-visible memory persistently").as_ptr().cast()
    }

    /// Copies `data` into the mapping at byte `offset`. No reference into mapped memory is ever
    /// handed out, so concurrent host copies cannot alias Rust references.
    pub(crate) fn write_mapped(&self, offset: usize, data: &[u8]) {
        assert!(offset + data.len() <= self.0.bytes as usize, "write past the end of \"{}\"", self.0.name);
        // SAFETY: the mapping covers the buffer's bytes for its lifetime; the range was checked;
        // the source is a distinct host allocation.
        unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), self.mapped_ptr().add(offset), data.len()) };
    }

    /// Copies the mapping's first `out.len()` bytes into `out`.
    pub(crate) fn read_mapped(&self, out: &mut [u8]) {
        assert!(out.len() <= self.0.bytes as usize, "read past the end of \"{}\"", self.0.name);
        // SAFETY: as in `write_mapped`; GPU writes were ordered before this by a fence wait.
        unsafe { std::ptr::copy_nonoverlapping(self.mapped_ptr(), out.as_mut_ptr(), out.len()) };
    }

    fn fill_with_noise(&self) -> Result<()> {
        let mut rng = crate::SplitMix64::new(self.0.shared.next_noise_seed().wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut next = || rng.next_u64();
        if self.0.kind.is_host_visible() {
            let noise: Vec<u8> = (0..self.0.bytes.div_ceil(8)).flat_map(|_| next().to_le_bytes()).collect();
            self.write_mapped(0, &noise[..self.0.bytes as usize]);
            return Ok(());
        }
        let pattern = next() as u32;
        let mut rec = crate::Recorder::new(&self.0.shared)?;
        rec.fill_words(self, 0, self.physical_bytes(), pattern);
        crate::recorder::submit(rec)?.wait().map(drop)
    }
}

/// A typed buffer of `len` elements of `T`.
pub struct Buffer<T: Pod> {
    raw: RawBuffer,
    len: usize,
    _element: PhantomData<fn() -> T>,
}

impl<T: Pod> Clone for Buffer<T> {
    fn clone(&self) -> Self {
        Self { raw: self.raw.clone(), len: self.len, _element: PhantomData }
    }
}

impl<T: Pod> std::fmt::Debug for Buffer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Buffer<{}>(\"{}\", len {}, {:?})",
            std::any::type_name::<T>(),
            self.raw.name(),
            self.len,
            self.raw.kind()
        )
    }
}

impl<T: Pod> Buffer<T> {
    /// A buffer of `len` elements; contents are unspecified (noise under test options).
    pub fn new(ctx: &Context, len: usize, kind: MemoryKind, name: &str) -> Result<Self> {
        Self::new_in(&ctx.shared, len, kind, name)
    }

    pub(crate) fn new_in(shared: &Arc<Shared>, len: usize, kind: MemoryKind, name: &str) -> Result<Self> {
        let bytes = (len as u64).checked_mul(size_of::<T>() as u64).expect("buffer size overflows u64");
        Ok(Self { raw: RawBuffer::new(shared, bytes, kind, name)?, len, _element: PhantomData })
    }

    /// A buffer holding `data` (staged through an upload buffer when device-local).
    pub fn from_slice(ctx: &Context, data: &[T], kind: MemoryKind, name: &str) -> Result<Self> {
        let buffer = Self::new(ctx, data.len(), kind, name)?;
        ctx.upload(&buffer, 0, data)?;
        Ok(buffer)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the buffer holds no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The untyped handle.
    pub fn raw(&self) -> &RawBuffer {
        &self.raw
    }

    /// Memory kind.
    pub fn kind(&self) -> MemoryKind {
        self.raw.kind()
    }

    /// Debug name.
    pub fn name(&self) -> &str {
        self.raw.name()
    }

    /// The whole buffer as a binding range.
    pub fn whole(&self) -> BufferRange<'_> {
        BufferRange { buffer: &self.raw, offset: 0, bytes: self.raw.size_bytes() }
    }

    /// Elements `[start, start + count)` as a binding range.
    pub fn range(&self, start: usize, count: usize) -> BufferRange<'_> {
        assert!(
            start.checked_add(count).is_some_and(|end| end <= self.len),
            "range {start}+{count} past the end of \"{}\" (len {})",
            self.name(),
            self.len
        );
        let size = size_of::<T>() as u64;
        BufferRange { buffer: &self.raw, offset: start as u64 * size, bytes: count as u64 * size }
    }

    /// Writes `data` at element `start` of a host-visible buffer.
    pub fn write(&self, start: usize, data: &[T]) {
        assert!(
            start.checked_add(data.len()).is_some_and(|end| end <= self.len),
            "write of {} elements at {start} overflows \"{}\" (len {})",
            data.len(),
            self.name(),
            self.len
        );
        self.raw.write_mapped(start * size_of::<T>(), bytemuck::cast_slice(data));
    }

    /// Reads the whole of a host-visible buffer. The caller waits for GPU writes first.
    pub fn read(&self) -> Vec<T> {
        let mut out = vec![T::zeroed(); self.len];
        self.raw.read_mapped(bytemuck::cast_slice_mut(&mut out));
        out
    }

    /// Panics unless the buffer holds at least `needed` elements, naming the buffer, its length
    /// and what needs them (`"3 × 5 Gaussians"`): a record call's size contract is the caller's
    /// to keep, and a short buffer would otherwise be read past on the GPU.
    #[track_caller]
    pub fn assert_holds(&self, needed: usize, what: impl std::fmt::Display) {
        assert!(self.len >= needed, "\"{}\" holds {} elements, too small: {what} need {needed}", self.name(), self.len);
    }

    /// The same GPU buffer seen as elements of `U` (sizes must divide evenly).
    pub fn cast<U: Pod>(&self) -> Buffer<U> {
        let bytes = self.raw.size_bytes() as usize;
        let size = size_of::<U>();
        assert!(
            size > 0 && bytes.is_multiple_of(size),
            "\"{}\" ({bytes} bytes) cannot be viewed as {}",
            self.name(),
            std::any::type_name::<U>()
        );
        Buffer { raw: self.raw.clone(), len: bytes / size, _element: PhantomData }
    }
}

/// A byte range of a buffer, as bound to a kernel or used by a copy.
#[derive(Debug, Clone, Copy)]
pub struct BufferRange<'a> {
    pub(crate) buffer: &'a RawBuffer,
    pub(crate) offset: u64,
    pub(crate) bytes: u64,
}

impl<'a> BufferRange<'a> {
    /// The buffer.
    pub fn buffer(&self) -> &'a RawBuffer {
        self.buffer
    }

    /// Byte offset.
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Byte length.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The sub-range `[offset, offset + bytes)` of this range.
    pub fn sub(&self, offset: u64, bytes: u64) -> BufferRange<'a> {
        assert!(
            offset.checked_add(bytes).is_some_and(|end| end <= self.bytes),
            "sub-range {offset}+{bytes} past a {}-byte range of \"{}\"",
            self.bytes,
            self.buffer.name()
        );
        BufferRange { buffer: self.buffer, offset: self.offset + offset, bytes }
    }
}

impl<'a, T: Pod> From<&'a Buffer<T>> for BufferRange<'a> {
    fn from(buffer: &'a Buffer<T>) -> Self {
        buffer.whole()
    }
}

impl Context {
    /// Writes `data` into `buffer` at element `start` and waits (staging when device-local).
    pub fn upload<T: Pod>(&self, buffer: &Buffer<T>, start: usize, data: &[T]) -> Result<()> {
        if buffer.kind().is_host_visible() {
            buffer.write(start, data);
            return Ok(());
        }
        if data.is_empty() {
            return Ok(());
        }
        let mut rec = self.recorder()?;
        rec.upload(buffer, start, data)?;
        self.submit(rec)?.wait().map(drop)
    }

    /// Reads all of `buffer` and waits (staging when device-local).
    pub fn download<T: Pod>(&self, buffer: &Buffer<T>) -> Result<Vec<T>> {
        if buffer.kind().is_host_visible() {
            self.wait_idle()?;
            return Ok(buffer.read());
        }
        let mut rec = self.recorder()?;
        let readback = rec.download(buffer)?;
        self.submit(rec)?.wait()?;
        Ok(readback.read())
    }
}
