//! The recorder: dispatches with the barriers they need, transfer copies, staged uploads and
//! readbacks, labelled GPU timestamp scopes — submitted with one fence, or recorded into a
//! command buffer a host engine owns and submits itself.
//!
//! Barriers: a global memory barrier at the start (orders against earlier submissions), one
//! before any command that conflicts with an earlier one in this recording (see
//! `vk::hazard`), and one at the end making GPU writes visible to the host.
//!
//! 1-D dispatches past 65,535 workgroups are tiled into a 2-D grid of
//! `(65535, ceil(groups / 65535))`; shaders recover the linear index with
//! `linear_workgroup_id()` (glsl/include/common.glsl) and bound their work by their own element
//! count, never by `gl_NumWorkGroups`, because the last row is padded.

mod host;

use std::collections::HashSet;
use std::sync::Arc;

use ash::vk;
use bytemuck::Pod;

use crate::buffer::{Buffer, BufferRange, MemoryKind, RawBuffer, TexelFormat};
use crate::context::{Context, Shared};
use crate::error::{Result, VkContext};
use crate::kernel::{BindingKind, Kernel, PushConstants};
use crate::profile::TimedScope;
use crate::vk::frame::{Frame, QUERIES_PER_POOL};
use crate::vk::hazard::{BufferAccess, GlobalBarrier, Hazards};
use crate::vk::submit::{InFlight, KeepAlive, PendingScope, Submission};

pub use host::{HostBuffer, HostImage, HOST_IMAGE_FORMATS};

/// Workgroups per row of a tiled 1-D dispatch (the portable `maxComputeWorkGroupCount[0]`).
pub const MAX_GROUPS_PER_ROW: u32 = 65_535;

/// A named binding for one dispatch.
#[derive(Debug, Clone, Copy)]
pub struct Bind<'a> {
    name: &'static str,
    range: BufferRange<'a>,
    texels: Option<TexelFormat>,
}

/// Binds `range` to the kernel's storage-buffer binding whose GLSL block is `name`.
pub fn bind<'a>(name: &'static str, range: impl Into<BufferRange<'a>>) -> Bind<'a> {
    Bind { name, range: range.into(), texels: None }
}

/// Binds `range`, read as `format` texels, to the kernel's uniform texel-buffer binding `name`
/// (the `textureBuffer` variable). The range's offset must be a multiple of the device's
/// `minTexelBufferOffsetAlignment` and its texels at most `maxTexelBufferElements`
/// ([`texels_fit`]); a range that is not a whole number of texels is cut to one.
pub fn bind_texels<'a>(name: &'static str, range: impl Into<BufferRange<'a>>, format: TexelFormat) -> Bind<'a> {
    Bind { name, range: range.into(), texels: Some(format) }
}

/// Whether `range` can be bound as `format` texels on `ctx`'s device ([`bind_texels`]).
pub fn texels_fit(ctx: &Context, range: BufferRange<'_>, format: TexelFormat) -> bool {
    let caps = &ctx.shared.caps;
    let bytes = if range.bytes == 0 { range.buffer.physical_bytes() - range.offset } else { range.bytes };
    range.offset.is_multiple_of(caps.texel_buffer_offset_alignment.max(1))
        && bytes / format.bytes() <= caps.max_texel_buffer_elements
}

/// One binding's descriptor for a dispatch.
enum Descriptor {
    Buffer(vk::DescriptorBufferInfo),
    Texels(vk::BufferView),
}

/// The grid for `groups` workgroups of a 1-D kernel.
pub fn tiled_grid(groups: u32) -> [u32; 3] {
    if groups <= MAX_GROUPS_PER_ROW {
        [groups, 1, 1]
    } else {
        [MAX_GROUPS_PER_ROW, groups.div_ceil(MAX_GROUPS_PER_ROW), 1]
    }
}

/// Records GPU work. See the module docs.
pub struct Recorder {
    shared: Arc<Shared>,
    frame: Option<Frame>,
    cmd: vk::CommandBuffer,
    external: bool,
    /// The command buffer was ended (a submission that then failed drops it ended).
    ended: bool,
    keep: Vec<KeepAlive>,
    kept: HashSet<usize>,
    scopes: Vec<PendingScope>,
    open_scopes: Vec<usize>,
    queries_used: u32,
    pools_reset: usize,
    hazards: Hazards,
    auto_barriers: bool,
    dispatches: u32,
    barriers: u32,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("dispatches", &self.dispatches)
            .field("barriers", &self.barriers)
            .field("external", &self.external)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    pub(crate) fn new(shared: &Arc<Shared>) -> Result<Self> {
        let frame = shared.frames.acquire(shared)?;
        let cmd = frame.command_buffer;
        let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        // SAFETY: the frame is idle and exclusively ours; its pool was reset on release.
        if let Err(e) = unsafe { shared.device.begin_command_buffer(cmd, &begin) } {
            shared.frames.release(shared, frame);
            return Err(crate::Error::vk("vkBeginCommandBuffer", e));
        }
        Ok(Self::with_frame(shared, frame, cmd, false))
    }

    fn with_frame(shared: &Arc<Shared>, frame: Frame, cmd: vk::CommandBuffer, external: bool) -> Self {
        let mut rec = Self {
            shared: Arc::clone(shared),
            frame: Some(frame),
            cmd,
            external,
            ended: false,
            keep: Vec::new(),
            kept: HashSet::new(),
            scopes: Vec::new(),
            open_scopes: Vec::new(),
            queries_used: 0,
            pools_reset: 0,
            hazards: Hazards::default(),
            auto_barriers: true,
            dispatches: 0,
            barriers: 0,
        };
        rec.record_barrier(GlobalBarrier {
            src_stage: vk::PipelineStageFlags::ALL_COMMANDS,
            dst_stage: vk::PipelineStageFlags::ALL_COMMANDS,
            src_access: vk::AccessFlags::MEMORY_WRITE,
            dst_access: vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE,
        });
        rec
    }

    fn frame(&mut self) -> &mut Frame {
        self.frame.as_mut().expect("a recorder owns its frame until it is submitted")
    }

    fn keep_alive(&mut self, item: KeepAlive) {
        let key = Arc::as_ptr(&item).cast::<()>() as usize;
        if self.kept.insert(key) {
            self.keep.push(item);
        }
    }

    fn keep_buffer(&mut self, buffer: &RawBuffer) {
        self.keep_alive(buffer.0.clone());
    }

    fn record_barrier(&mut self, b: GlobalBarrier) {
        let barrier = vk::MemoryBarrier::default().src_access_mask(b.src_access).dst_access_mask(b.dst_access);
        let src = if b.src_stage.is_empty() { vk::PipelineStageFlags::TOP_OF_PIPE } else { b.src_stage };
        // SAFETY: the command buffer is in the recording state and owned by this recorder.
        unsafe {
            self.shared.device.cmd_pipeline_barrier(
                self.cmd,
                src,
                b.dst_stage,
                vk::DependencyFlags::empty(),
                &[barrier],
                &[],
                &[],
            );
        }
        self.barriers += 1;
    }

    fn track(&mut self, accesses: &[BufferAccess]) {
        if let Some(barrier) = self.hazards.access(accesses) {
            if self.auto_barriers {
                self.record_barrier(barrier);
            }
        }
    }

    /// Turns automatic barriers off or on. Off, the caller owns synchronization; the test suite
    /// uses this to prove synchronization validation catches a missing barrier.
    pub fn set_auto_barriers(&mut self, on: bool) {
        self.auto_barriers = on;
    }

    /// Dispatches recorded so far.
    pub fn dispatch_count(&self) -> u32 {
        self.dispatches
    }

    /// Barriers recorded so far (including the opening one).
    pub fn barrier_count(&self) -> u32 {
        self.barriers
    }

    /// Dispatches `groups` workgroups of a 1-D kernel, tiled past 65,535.
    pub fn dispatch<P: PushConstants>(&mut self, kernel: &Kernel<P>, bindings: &[Bind<'_>], push: &P, groups: u32) {
        self.dispatch_grid(kernel, bindings, push, tiled_grid(groups));
    }

    /// Dispatches an explicit grid; each dimension must be within the device limit.
    pub fn dispatch_grid<P: PushConstants>(
        &mut self,
        kernel: &Kernel<P>,
        bindings: &[Bind<'_>],
        push: &P,
        grid: [u32; 3],
    ) {
        let limit = self.shared.caps.max_workgroup_count;
        assert!(
            grid.iter().zip(limit).all(|(&g, l)| g <= l),
            "kernel \"{}\": grid {grid:?} exceeds the device limit {limit:?}",
            kernel.name()
        );
        if grid.contains(&0) {
            return;
        }
        self.prepare(kernel, bindings, push, None);
        // SAFETY: pipeline, descriptors and push constants were bound by `prepare`.
        unsafe { self.shared.device.cmd_dispatch(self.cmd, grid[0], grid[1], grid[2]) };
        self.dispatches += 1;
    }

    /// Dispatches with the grid read from `args` (a `VkDispatchIndirectCommand`: three u32).
    pub fn dispatch_indirect<P: PushConstants>(
        &mut self,
        kernel: &Kernel<P>,
        bindings: &[Bind<'_>],
        push: &P,
        args: BufferRange<'_>,
    ) {
        assert!(
            args.bytes >= 12 && args.offset.is_multiple_of(4),
            "indirect arguments need 12 bytes at a 4-byte-aligned offset"
        );
        self.prepare(kernel, bindings, push, Some(args));
        // SAFETY: as in `dispatch_grid`; the argument buffer has INDIRECT usage and is kept alive.
        unsafe { self.shared.device.cmd_dispatch_indirect(self.cmd, args.buffer.handle(), args.offset) };
        self.dispatches += 1;
    }

    fn prepare<P: PushConstants>(
        &mut self,
        kernel: &Kernel<P>,
        bindings: &[Bind<'_>],
        push: &P,
        indirect: Option<BufferRange<'_>>,
    ) {
        let inner = Arc::clone(&kernel.inner);
        for b in bindings {
            assert!(
                inner.bindings.iter().any(|r| r.name == b.name),
                "kernel \"{}\" has no binding \"{}\" (it has: {:?})",
                inner.name,
                b.name,
                inner.bindings.iter().map(|r| r.name).collect::<Vec<_>>()
            );
        }
        let shared = Arc::clone(&self.shared);
        let caps = &shared.caps;
        let storage_alignment = caps.storage_buffer_offset_alignment.max(1);
        let texel_alignment = caps.texel_buffer_offset_alignment.max(1);
        let max_range = self.shared.caps.max_storage_buffer_range;
        let mut infos = Vec::with_capacity(inner.bindings.len());
        let mut accesses = Vec::with_capacity(inner.bindings.len() + 1);
        for declared in &inner.bindings {
            let mut matching = bindings.iter().filter(|b| b.name == declared.name);
            let bound = matching
                .next()
                .unwrap_or_else(|| panic!("kernel \"{}\": binding \"{}\" was not given", inner.name, declared.name));
            assert!(matching.next().is_none(), "kernel \"{}\": binding \"{}\" given twice", inner.name, declared.name);
            let range = bound.range;
            // An empty range cannot be bound; bind the buffer's padding so the shader sees a
            // valid (if unused) descriptor.
            let size =
                if range.bytes == 0 { (range.buffer.physical_bytes() - range.offset).max(4) } else { range.bytes };
            assert!(
                range.offset + size <= range.buffer.physical_bytes(),
                "kernel \"{}\": binding \"{}\" range past the end of \"{}\"",
                inner.name,
                declared.name,
                range.buffer.name()
            );
            let alignment = match declared.kind {
                BindingKind::Storage => storage_alignment,
                BindingKind::UniformTexels => texel_alignment,
            };
            assert!(
                range.offset % alignment == 0,
                "kernel \"{}\": binding \"{}\" offset {} is not a multiple of {alignment}",
                inner.name,
                declared.name,
                range.offset
            );
            match (declared.kind, bound.texels) {
                (BindingKind::Storage, None) => {
                    assert!(
                        size <= max_range,
                        "kernel \"{}\": binding \"{}\" is {size} bytes, over maxStorageBufferRange {max_range}",
                        inner.name,
                        declared.name
                    );
                    infos.push(Descriptor::Buffer(vk::DescriptorBufferInfo {
                        buffer: range.buffer.handle(),
                        offset: range.offset,
                        range: size,
                    }));
                }
                (BindingKind::UniformTexels, Some(format)) => {
                    let texels = size / format.bytes();
                    assert!(
                        (1..=caps.max_texel_buffer_elements).contains(&texels),
                        "kernel \"{}\": texel binding \"{}\" is {texels} texels, not 1 to maxTexelBufferElements {}",
                        inner.name,
                        declared.name,
                        caps.max_texel_buffer_elements
                    );
                    let view = range
                        .buffer
                        .texel_view(format, range.offset, texels * format.bytes())
                        .unwrap_or_else(|e| panic!("texel view for \"{}\" failed: {e}", inner.name));
                    infos.push(Descriptor::Texels(view));
                }
                (BindingKind::Storage, Some(_)) => {
                    panic!(
                        "kernel \"{}\": binding \"{}\" is a storage buffer; bind it with bind()",
                        inner.name, declared.name
                    )
                }
                (BindingKind::UniformTexels, None) => panic!(
                    "kernel \"{}\": binding \"{}\" is a texel buffer; bind it with bind_texels()",
                    inner.name, declared.name
                ),
            }
            accesses.push(BufferAccess {
                buffer: range.buffer.handle(),
                write: declared.access.writes(),
                stage: vk::PipelineStageFlags::COMPUTE_SHADER,
                access: match declared.access {
                    crate::Access::Read => vk::AccessFlags::SHADER_READ,
                    crate::Access::Write => vk::AccessFlags::SHADER_WRITE,
                    crate::Access::ReadWrite => vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
                },
            });
            self.keep_buffer(range.buffer);
        }
        if let Some(args) = indirect {
            accesses.push(BufferAccess {
                buffer: args.buffer.handle(),
                write: false,
                stage: vk::PipelineStageFlags::DRAW_INDIRECT,
                access: vk::AccessFlags::INDIRECT_COMMAND_READ,
            });
            self.keep_buffer(args.buffer);
        }
        self.track(&accesses);
        let texels = infos.iter().filter(|d| matches!(d, Descriptor::Texels(_))).count() as u32;
        let storage = infos.len() as u32 - texels;
        let set = self
            .frame()
            .allocate_set(&shared, inner.set_layout, storage, texels)
            .unwrap_or_else(|e| panic!("descriptor allocation for \"{}\" failed: {e}", inner.name));
        let writes: Vec<_> = inner
            .bindings
            .iter()
            .zip(&infos)
            .map(|(declared, info)| {
                let write = vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(declared.binding)
                    .descriptor_type(declared.kind.descriptor_type());
                match info {
                    Descriptor::Buffer(info) => write.buffer_info(std::slice::from_ref(info)),
                    Descriptor::Texels(view) => write.texel_buffer_view(std::slice::from_ref(view)),
                }
            })
            .collect();
        let device = &self.shared.device;
        // SAFETY: the set is fresh and unused by any pending command; buffers are alive (kept);
        // the pipeline and layout belong to the kernel, which is kept alive until the fence.
        unsafe {
            device.update_descriptor_sets(&writes, &[]);
            device.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, inner.pipeline);
            device.cmd_bind_descriptor_sets(self.cmd, vk::PipelineBindPoint::COMPUTE, inner.layout, 0, &[set], &[]);
            if inner.push_bytes > 0 {
                device.cmd_push_constants(
                    self.cmd,
                    inner.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    bytemuck::bytes_of(push),
                );
            }
        }
        self.keep_alive(inner);
    }

    /// Copies `src` into `dst` (equal sizes, 4-byte aligned offsets and sizes not required).
    pub fn copy_buffer(&mut self, src: BufferRange<'_>, dst: BufferRange<'_>) {
        assert_eq!(
            src.bytes,
            dst.bytes,
            "copy from \"{}\" to \"{}\": sizes differ",
            src.buffer.name(),
            dst.buffer.name()
        );
        if src.bytes == 0 {
            return;
        }
        self.track(&[
            BufferAccess {
                buffer: src.buffer.handle(),
                write: false,
                stage: vk::PipelineStageFlags::TRANSFER,
                access: vk::AccessFlags::TRANSFER_READ,
            },
            BufferAccess {
                buffer: dst.buffer.handle(),
                write: true,
                stage: vk::PipelineStageFlags::TRANSFER,
                access: vk::AccessFlags::TRANSFER_WRITE,
            },
        ]);
        self.keep_buffer(src.buffer);
        self.keep_buffer(dst.buffer);
        let region = vk::BufferCopy { src_offset: src.offset, dst_offset: dst.offset, size: src.bytes };
        // SAFETY: both buffers are alive (kept) with TRANSFER usage; ranges were checked on creation.
        unsafe { self.shared.device.cmd_copy_buffer(self.cmd, src.buffer.handle(), dst.buffer.handle(), &[region]) };
    }

    pub(crate) fn fill_words(&mut self, buffer: &RawBuffer, offset: u64, bytes: u64, pattern: u32) {
        self.track(&[BufferAccess {
            buffer: buffer.handle(),
            write: true,
            stage: vk::PipelineStageFlags::TRANSFER,
            access: vk::AccessFlags::TRANSFER_WRITE,
        }]);
        self.keep_buffer(buffer);
        // SAFETY: the buffer has TRANSFER_DST usage; offset and size are multiples of 4 within it.
        unsafe { self.shared.device.cmd_fill_buffer(self.cmd, buffer.handle(), offset, bytes, pattern) };
    }

    /// Stages `data` and records its copy into `buffer` at element `start`.
    pub fn upload<T: Pod>(&mut self, buffer: &Buffer<T>, start: usize, data: &[T]) -> Result<()> {
        if data.is_empty() {
            return Ok(());
        }
        let ctx_shared = Arc::clone(&self.shared);
        let staging =
            Buffer::<T>::new_in(&ctx_shared, data.len(), MemoryKind::Upload, &format!("{} (upload)", buffer.name()))?;
        staging.write(0, data);
        self.copy_buffer(staging.whole(), buffer.range(start, data.len()));
        Ok(())
    }

    /// Records a copy of `buffer` into a host-readable buffer, readable after the wait.
    pub fn download<T: Pod>(&mut self, buffer: &Buffer<T>) -> Result<Readback<T>> {
        let ctx_shared = Arc::clone(&self.shared);
        let target = Buffer::<T>::new_in(
            &ctx_shared,
            buffer.len(),
            MemoryKind::Readback,
            &format!("{} (readback)", buffer.name()),
        )?;
        self.copy_buffer(buffer.whole(), target.whole());
        Ok(Readback { buffer: target })
    }

    /// Opens a labelled timestamp scope; scopes nest and must be closed before submission.
    pub fn begin_scope(&mut self, label: impl Into<Arc<str>>) {
        let query = self.write_timestamp();
        self.open_scopes.push(self.scopes.len());
        self.scopes.push(PendingScope {
            label: label.into(),
            begin_query: query,
            end_query: query,
            depth: self.open_scopes.len() as u32 - 1,
        });
    }

    /// Closes the innermost scope.
    pub fn end_scope(&mut self) {
        let index = self.open_scopes.pop().expect("end_scope without a matching begin_scope");
        let query = self.write_timestamp();
        self.scopes[index].end_query = query;
    }

    /// Records `body` inside a labelled scope.
    pub fn scope<R>(&mut self, label: impl Into<Arc<str>>, body: impl FnOnce(&mut Self) -> R) -> R {
        self.begin_scope(label);
        let result = body(self);
        self.end_scope();
        result
    }

    fn write_timestamp(&mut self) -> u32 {
        let index = self.queries_used;
        self.queries_used += 1;
        let shared = Arc::clone(&self.shared);
        let pool = self.frame().query_pool_for(&shared, index).unwrap_or_else(|e| panic!("timestamp pool: {e}"));
        let pool_index = (index / QUERIES_PER_POOL) as usize;
        let cmd = self.cmd;
        if pool_index >= self.pools_reset {
            // SAFETY: the pool is not used by any pending submission (its frame is ours).
            unsafe { self.shared.device.cmd_reset_query_pool(cmd, pool, 0, QUERIES_PER_POOL) };
            self.pools_reset = pool_index + 1;
        }
        // SAFETY: the query was reset above in this command buffer and is written once.
        unsafe {
            self.shared.device.cmd_write_timestamp(
                cmd,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                pool,
                index % QUERIES_PER_POOL,
            )
        };
        index
    }

    fn close(&mut self) {
        assert!(self.open_scopes.is_empty(), "{} timestamp scope(s) left open at submission", self.open_scopes.len());
        if let Some(barrier) = self.hazards.finish(vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ) {
            self.record_barrier(barrier);
        }
    }

    fn into_in_flight(mut self, id: u64, result: crate::vk::submit::ResultSlot) -> InFlight {
        InFlight {
            id,
            frame: self.frame.take().expect("frame present"),
            keep: std::mem::take(&mut self.keep),
            scopes: std::mem::take(&mut self.scopes),
            queries_used: self.queries_used,
            result,
        }
    }

    /// Ends recording into a host-owned command buffer. The host submits it and, after its
    /// fence signalled, calls [`HostRecording::completed`].
    pub fn finish_external(mut self) -> HostRecording {
        assert!(self.external, "finish_external on a recorder the engine submits; use Context::submit");
        self.close();
        let shared = Arc::clone(&self.shared);
        let (_, slot) = Submission::new(Arc::clone(&shared), 0);
        HostRecording { shared, item: Some(self.into_in_flight(0, slot)) }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // A recorder dropped unsubmitted never reached the GPU; its frame can be reused.
        if let Some(frame) = self.frame.take() {
            if !self.external && !self.ended {
                // SAFETY: the command buffer is ours; ending it leaves the pool resettable.
                let _ = unsafe { self.shared.device.end_command_buffer(self.cmd) };
            }
            self.shared.frames.release(&self.shared, frame);
        }
    }
}

/// Submits a recorder (crate-internal; see [`Context::submit`]).
pub(crate) fn submit(mut rec: Recorder) -> Result<Submission> {
    assert!(!rec.external, "a recorder for a host command buffer is submitted by the host (finish_external)");
    rec.close();
    let shared = Arc::clone(&rec.shared);
    // SAFETY: recording state, owned by this recorder.
    unsafe { shared.device.end_command_buffer(rec.cmd) }.vk_context(|| "vkEndCommandBuffer".into())?;
    rec.ended = true;
    shared.in_flight.retire_completed(&shared)?;
    let id = shared.in_flight.next_id();
    let (submission, slot) = Submission::new(Arc::clone(&shared), id);
    let (cmd, fence) = {
        let frame = rec.frame.as_ref().expect("frame present");
        (frame.command_buffer, frame.fence)
    };
    shared.queue_submit(cmd, fence)?;
    shared.in_flight.push(rec.into_in_flight(id, slot));
    Ok(submission)
}

/// A host-visible copy recorded by [`Recorder::download`]; read it after waiting.
#[derive(Debug)]
pub struct Readback<T: Pod> {
    buffer: Buffer<T>,
}

impl<T: Pod> Readback<T> {
    /// The copied elements. Call only after the submission's wait.
    pub fn read(&self) -> Vec<T> {
        self.buffer.read()
    }
}

/// Work recorded into a host's command buffer, with the resources it keeps alive.
pub struct HostRecording {
    shared: Arc<Shared>,
    item: Option<InFlight>,
}

impl std::fmt::Debug for HostRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostRecording").finish_non_exhaustive()
    }
}

impl HostRecording {
    /// Releases the resources and returns the timestamp scopes.
    ///
    /// # Safety
    /// The host's submission containing this recording must have completed (its fence waited).
    pub unsafe fn completed(mut self) -> Result<Vec<TimedScope>> {
        let item = self.item.take().expect("completed once");
        let slot = Arc::clone(&item.result);
        crate::vk::submit::retire_now(&self.shared, item);
        let taken = slot.lock().unwrap_or_else(|e| e.into_inner()).take();
        taken.unwrap_or(Ok(Vec::new())).map_err(|m| crate::Error::Vk {
            what: format!("reading timestamps: {m}"),
            result: vk::Result::ERROR_UNKNOWN,
        })
    }
}

impl Drop for HostRecording {
    fn drop(&mut self) {
        if let Some(item) = self.item.take() {
            // Not told the work completed: the GPU may still use these resources, and waiting
            // for the device would race with the host's own queue use, so they are leaked.
            eprintln!("texavatars-engine: a HostRecording was dropped without completed(); its resources are leaked");
            std::mem::forget(item);
        }
    }
}

impl Context {
    /// A recorder that the engine submits with [`Context::submit`].
    pub fn recorder(&self) -> Result<Recorder> {
        Recorder::new(&self.shared)
    }

    /// A recorder writing into `cmd`, a command buffer the host began (and will end and submit).
    ///
    /// # Safety
    /// `cmd` must be a primary command buffer of this device's queue family, in the recording
    /// state, not used by another thread until [`Recorder::finish_external`] returns.
    pub unsafe fn recorder_for_host(&self, cmd: vk::CommandBuffer) -> Result<Recorder> {
        let frame = self.shared.frames.acquire(&self.shared)?;
        Ok(Recorder::with_frame(&self.shared, frame, cmd, true))
    }

    /// Submits with one fence; the returned handle waits and yields the timings.
    pub fn submit(&self, rec: Recorder) -> Result<Submission> {
        assert!(Arc::ptr_eq(&rec.shared, &self.shared), "recorder belongs to another context");
        submit(rec)
    }

    /// Records with `body`, submits, waits; returns `body`'s value and the timings.
    pub fn run<R>(&self, body: impl FnOnce(&mut Recorder) -> R) -> Result<(R, Vec<TimedScope>)> {
        let mut rec = self.recorder()?;
        let value = body(&mut rec);
        let scopes = self.submit(rec)?.wait()?;
        Ok((value, scopes))
    }
}
