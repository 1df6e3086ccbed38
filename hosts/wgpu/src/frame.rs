//! One frame: wgpu draws its scene with a depth buffer, the engine renders the avatar behind
//! that depth into wgpu's command encoder, and a wgpu pass composites the avatar's premultiplied
//! RGBA over wgpu's colour. Three command encoders in one `Queue::submit` (wgpu 31 refuses to
//! mix its own commands and raw ones in one encoder):
//!
//! 1. `scene` (wgpu): the render pass (colour `Rgba32Float`, depth `Depth32Float`, cleared to 1),
//!    then `copy_texture_to_buffer` of the depth into `depth_copy`, a wgpu buffer — wgpu keeps the
//!    depth texture's layout to itself, so the engine reads a buffer instead of the image.
//! 2. `engine` (raw, `CommandEncoder::as_hal_mut`): `Context::recorder_for_host` on wgpu's
//!    `VkCommandBuffer`. The recording's first barrier (all commands, memory writes → reads and
//!    writes) orders encoder 1's copy before the engine's copy of `depth_copy` into
//!    `Renderer::host_depth`; the renderer's frame; a copy of `Renderer::rgba` into
//!    `avatar_rgba`, a wgpu storage buffer; `Recorder::finish_external`; then our barrier: the
//!    engine's transfer writes → fragment-shader reads and transfers (wgpu does not know the
//!    engine wrote `avatar_rgba`: the barriers its tracking records for it order wgpu's own uses).
//! 3. `composite` (wgpu): a full-screen pass reading wgpu's colour and `avatar_rgba` into the
//!    output texture, and the read-back copies.
//!
//! After the submission completed (`Device::poll` with its index): `HostRecording::completed`,
//! then `Renderer::finish`; a frame that overflowed the tile bins is recorded again.

use ash::vk;
use avatar::{Avatar, DepthConvention, FrameInput, Renderer};
use engine::{Context, HostBuffer, Readback};

use crate::scene::{shader_module, Scene, Vertex, COMPOSITE_WGSL, SCENE_WGSL};
use crate::{HostError, WgpuHost};

/// The near plane of the host's projection (and of the avatar's occlusion).
pub const DEPTH_NEAR: f32 = 0.05;
/// The far plane.
pub const DEPTH_FAR: f32 = 20.0;

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The host's clear colour (linear, opaque).
const CLEAR: wgpu::Color = wgpu::Color { r: 0.30, g: 0.42, b: 0.60, a: 1.0 };

/// What one frame left, read back (interleaved RGBA rows unless said otherwise).
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// The composited image `[H][W][4]`.
    pub composited: Vec<f32>,
    /// The avatar's RGBA planes `[4][H][W]` as the composite read them: wgpu's buffer the engine
    /// copied into, read back by wgpu.
    pub host_avatar_rgba: Vec<f32>,
    /// wgpu's scene colour `[H][W][4]`, before the avatar.
    pub host_color: Vec<f32>,
    /// wgpu's depth buffer `[H][W]` (standard Z, [`DEPTH_NEAR`], [`DEPTH_FAR`]).
    pub host_depth: Vec<f32>,
    /// The engine's `Renderer::rgba` planes `[4][H][W]`, read back by the engine itself (a second
    /// path, for checking the composite), when asked for.
    pub avatar_rgba: Option<Vec<f32>>,
    /// The engine's `Renderer::depth` `[H][W]`, when asked for.
    pub avatar_depth: Option<Vec<f32>>,
    /// Recordings it took (2 when the first overflowed the tile bins).
    pub attempts: u32,
}

/// wgpu's targets, pipelines and buffers for one image size, and the avatar in between.
#[derive(Debug)]
pub struct Compositor {
    width: u32,
    height: u32,
    scene_pipeline: wgpu::RenderPipeline,
    composite_pipeline: wgpu::RenderPipeline,
    view_bind_group: wgpu::BindGroup,
    composite_bind_group: wgpu::BindGroup,
    view_uniform: wgpu::Buffer,
    vertices: wgpu::Buffer,
    vertex_count: u32,
    color: wgpu::Texture,
    depth: wgpu::Texture,
    output: wgpu::Texture,
    /// The depth texture copied by wgpu, rows of `depth_row_bytes`.
    depth_copy: wgpu::Buffer,
    depth_row_bytes: u64,
    /// The avatar's RGBA planes, written by the engine (through `avatar_host`), read by the
    /// composite; held so its `VkBuffer` lives as long as the handle does.
    #[allow(dead_code)]
    avatar_rgba: wgpu::Buffer,
    /// `depth_copy` and `avatar_rgba` as the engine sees them.
    depth_host: HostBuffer,
    avatar_host: HostBuffer,
    color_row_bytes: u64,
    readback_output: wgpu::Buffer,
    readback_color: wgpu::Buffer,
    readback_depth: wgpu::Buffer,
    readback_avatar: wgpu::Buffer,
}

/// The engine's part of a frame: wgpu's command buffer it recorded into, the recording to
/// complete after the submission, and the reference planes it read back.
struct EngineFrame {
    commands: wgpu::CommandBuffer,
    recording: engine::HostRecording,
    planes: Option<[Readback<f32>; 2]>,
}

/// What a frame's attempts record the avatar from: [`Compositor::render`]'s arguments but
/// the host and the renderer, the same for a second attempt.
#[derive(Clone, Copy)]
struct AvatarFrame<'a> {
    ctx: &'a Context,
    avatar: &'a Avatar,
    input: &'a FrameInput<'a>,
    /// Also read back the engine's own planes.
    reference: bool,
}

fn aligned_row(bytes: u64) -> u64 {
    bytes.div_ceil(u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)) * u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
}

/// A buffer wgpu regards as initialized from the start. wgpu zero-fills a buffer range it has not
/// seen written before the first command that reads it, in a command buffer it puts just before
/// that command's — after the engine's raw writes, which it does not see. Mapping at creation
/// makes the whole buffer initialized (zeros, written on the CPU side) so it never does.
fn initialized_buffer(device: &wgpu::Device, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    let buffer =
        device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: true });
    buffer.unmap();
    buffer
}

fn buffer(device: &wgpu::Device, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false })
}

fn readback(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    buffer(device, label, size, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST)
}

/// Binding `binding` of a fragment or vertex stage's bind group layout.
fn layout_entry(binding: u32, visibility: wgpu::ShaderStages, ty: wgpu::BindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry { binding, visibility, ty, count: None }
}

/// A whole-buffer binding of `ty` (uniform or storage).
fn buffer_binding(ty: wgpu::BufferBindingType) -> wgpu::BindingType {
    wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None }
}

/// The render pipeline of `module`'s `vs` and `fs` into [`COLOR_FORMAT`], its one bind group
/// laid out as `bind_group`.
fn pipeline(
    device: &wgpu::Device,
    label: &str,
    module: &wgpu::ShaderModule,
    bind_group: &wgpu::BindGroupLayout,
    buffers: &[Option<wgpu::VertexBufferLayout<'_>>],
    depth_stencil: Option<wgpu::DepthStencilState>,
) -> wgpu::RenderPipeline {
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(bind_group)],
        immediate_size: 0,
    });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(&layout),
        vertex: wgpu::VertexState { module, entry_point: Some("vs"), compilation_options: Default::default(), buffers },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module,
            entry_point: Some("fs"),
            compilation_options: Default::default(),
            targets: &[Some(COLOR_FORMAT.into())],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// A render pass into `view`, cleared to `clear`, with `depth` as its depth attachment.
fn render_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &str,
    view: &wgpu::TextureView,
    clear: wgpu::Color,
    depth: Option<wgpu::RenderPassDepthStencilAttachment<'_>>,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clear), store: wgpu::StoreOp::Store },
        })],
        depth_stencil_attachment: depth,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// `buffer` as a texture copy's destination, rows of `row_bytes`.
fn rows_of(buffer: &wgpu::Buffer, row_bytes: u64) -> wgpu::TexelCopyBufferInfo<'_> {
    wgpu::TexelCopyBufferInfo {
        buffer,
        layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row_bytes as u32), rows_per_image: None },
    }
}

fn target(
    device: &wgpu::Device,
    label: &str,
    size: wgpu::Extent3d,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
        texture_binding_view_dimension: None,
    })
}

impl Compositor {
    /// Targets and pipelines for `width × height` (the avatar camera's size).
    pub fn new(host: &WgpuHost, width: u32, height: u32) -> Result<Self, HostError> {
        let device = &host.device;
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        let pixels = u64::from(width) * u64::from(height);
        // Every target is drawn into and read back; the host's colour is also sampled.
        let drawn = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let target = |label, format, usage| target(device, label, size, format, usage);
        let color = target("host colour", COLOR_FORMAT, drawn | wgpu::TextureUsages::TEXTURE_BINDING);
        let depth = target("host depth", DEPTH_FORMAT, drawn);
        let output = target("composited", COLOR_FORMAT, drawn);
        let depth_row_bytes = aligned_row(4 * u64::from(width));
        let color_row_bytes = aligned_row(16 * u64::from(width));
        let depth_bytes = depth_row_bytes * u64::from(height);
        let rgba_bytes = 16 * pixels;
        // Both are copied into and out of; the composite also reads the avatar's as storage.
        let copied = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let depth_copy = initialized_buffer(device, "host depth copy", depth_bytes, copied);
        let avatar_rgba = initialized_buffer(device, "avatar rgba", rgba_bytes, copied | wgpu::BufferUsages::STORAGE);
        // SAFETY: both buffers live in this struct as long as the handles do and are never
        // destroyed explicitly; the engine copies out of `depth_copy` (COPY_SRC) and into
        // `avatar_rgba` (COPY_DST) only inside `render`'s encoder, between wgpu's commands that
        // our barriers order (module docs).
        let (depth_host, avatar_host) = unsafe {
            (
                HostBuffer::new(WgpuHost::raw_buffer(&depth_copy)?, depth_bytes)?,
                HostBuffer::new(WgpuHost::raw_buffer(&avatar_rgba)?, rgba_bytes)?,
            )
        };

        let view_uniform = buffer(device, "host view", 64, wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
        let vertices = buffer(
            device,
            "host scene vertices",
            4096 * size_of::<Vertex>() as u64,
            wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        );

        let scene_module = shader_module(device, "host scene", SCENE_WGSL)?;
        let view_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("host view"),
            entries: &[layout_entry(0, wgpu::ShaderStages::VERTEX, buffer_binding(wgpu::BufferBindingType::Uniform))],
        });
        let vertex_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
        let scene_pipeline = pipeline(
            device,
            "host scene",
            &scene_module,
            &view_layout,
            &[Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attributes,
            })],
            Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
        );
        let view_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("host view"),
            layout: &view_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: view_uniform.as_entire_binding() }],
        });

        let composite_module = shader_module(device, "avatar composite", COMPOSITE_WGSL)?;
        let composite_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("avatar composite"),
            entries: &[
                layout_entry(
                    0,
                    wgpu::ShaderStages::FRAGMENT,
                    wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                ),
                layout_entry(
                    1,
                    wgpu::ShaderStages::FRAGMENT,
                    buffer_binding(wgpu::BufferBindingType::Storage { read_only: true }),
                ),
            ],
        });
        let composite_pipeline = pipeline(device, "avatar composite", &composite_module, &composite_layout, &[], None);
        let color_view = color.create_view(&Default::default());
        let composite_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("avatar composite"),
            layout: &composite_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&color_view) },
                wgpu::BindGroupEntry { binding: 1, resource: avatar_rgba.as_entire_binding() },
            ],
        });
        Ok(Self {
            width,
            height,
            scene_pipeline,
            composite_pipeline,
            view_bind_group,
            composite_bind_group,
            view_uniform,
            vertices,
            vertex_count: 0,
            color,
            depth,
            output,
            depth_copy,
            depth_row_bytes,
            avatar_rgba,
            depth_host,
            avatar_host,
            color_row_bytes,
            readback_output: readback(device, "composited readback", color_row_bytes * u64::from(height)),
            readback_color: readback(device, "host colour readback", color_row_bytes * u64::from(height)),
            readback_depth: readback(device, "host depth readback", depth_bytes),
            readback_avatar: readback(device, "avatar rgba readback", rgba_bytes),
        })
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The occlusion convention of this host's depth buffer, for `Renderer::set_occlusion`.
    pub fn depth_convention() -> DepthConvention {
        DepthConvention::Perspective { near: DEPTH_NEAR, far: DEPTH_FAR, reversed: false }
    }

    /// Sets what the host draws and its `clip_from_world` matrix
    /// ([`crate::scene::clip_from_camera`] · [`crate::scene::world_to_camera`]).
    pub fn set_scene(&mut self, host: &WgpuHost, clip_from_world: glam::Mat4, scene: &Scene) -> Result<(), HostError> {
        let vertices = scene.vertices();
        let bytes: &[u8] = bytemuck::cast_slice(&vertices);
        if bytes.len() as u64 > self.vertices.size() {
            return Err(HostError::Wgpu(format!("{} scene vertices do not fit the vertex buffer", vertices.len())));
        }
        host.queue.write_buffer(&self.view_uniform, 0, bytemuck::cast_slice(&clip_from_world.to_cols_array()));
        if !bytes.is_empty() {
            host.queue.write_buffer(&self.vertices, 0, bytes);
        }
        self.vertex_count = vertices.len() as u32;
        Ok(())
    }

    fn encode_scene(&self, host: &WgpuHost) -> wgpu::CommandBuffer {
        let mut encoder =
            host.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("host scene") });
        {
            let color_view = self.color.create_view(&Default::default());
            let depth_view = self.depth.create_view(&Default::default());
            let depth = wgpu::RenderPassDepthStencilAttachment {
                view: &depth_view,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                stencil_ops: None,
            };
            let mut pass = render_pass(&mut encoder, "host scene", &color_view, CLEAR, Some(depth));
            pass.set_pipeline(&self.scene_pipeline);
            pass.set_bind_group(0, &self.view_bind_group, &[]);
            pass.set_vertex_buffer(0, self.vertices.slice(..));
            pass.draw(0..self.vertex_count, 0..1);
        }
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.depth,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::DepthOnly,
            },
            rows_of(&self.depth_copy, self.depth_row_bytes),
            self.extent(),
        );
        encoder.finish()
    }

    fn extent(&self) -> wgpu::Extent3d {
        wgpu::Extent3d { width: self.width, height: self.height, depth_or_array_layers: 1 }
    }

    fn encode_composite(&self, host: &WgpuHost) -> wgpu::CommandBuffer {
        let mut encoder =
            host.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("avatar composite") });
        // The avatar's planes as the composite reads them, read back by wgpu (before the pass:
        // wgpu's own barrier for this copy then only covers the previous frame's fragment reads,
        // so the engine's write is ordered before it by our barrier, not by wgpu's tracking).
        encoder.copy_buffer_to_buffer(&self.avatar_rgba, 0, &self.readback_avatar, 0, None);
        {
            let output_view = self.output.create_view(&Default::default());
            let mut pass = render_pass(&mut encoder, "avatar composite", &output_view, wgpu::Color::BLACK, None);
            pass.set_pipeline(&self.composite_pipeline);
            pass.set_bind_group(0, &self.composite_bind_group, &[]);
            pass.draw(0..3, 0..1);
        }
        for (texture, buffer) in [(&self.output, &self.readback_output), (&self.color, &self.readback_color)] {
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                rows_of(buffer, self.color_row_bytes),
                self.extent(),
            );
        }
        encoder.copy_buffer_to_buffer(&self.depth_copy, 0, &self.readback_depth, 0, None);
        encoder.finish()
    }

    /// Records the engine's part into a raw wgpu encoder (module docs, step 2).
    fn encode_engine(
        &self,
        host: &WgpuHost,
        renderer: &mut Renderer,
        frame: AvatarFrame<'_>,
    ) -> Result<EngineFrame, HostError> {
        let AvatarFrame { ctx, avatar, input, reference } = frame;
        let (w, h) = (self.width as usize, self.height as usize);
        let mut encoder = host.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("avatar") });
        // SAFETY: the closure records into wgpu's open command buffer and neither ends nor
        // destroys it; nothing else touches the encoder meanwhile. `recorder_for_host` gets a
        // primary command buffer of the engine's queue family (wgpu's device and queue, the
        // context's), in the recording state, used by this thread only.
        let recorded = unsafe {
            encoder.as_hal_mut::<wgpu::hal::api::Vulkan, _, _>(|hal| {
                let hal = hal.ok_or_else(|| HostError::Wgpu("the encoder is not a Vulkan one".into()))?;
                let cmd = hal.raw_handle();
                let mut rec = ctx.recorder_for_host(cmd)?;
                if self.depth_row_bytes == 4 * w as u64 {
                    rec.copy_from_host_buffer(&self.depth_host, 0, renderer.host_depth().range(0, w * h));
                } else {
                    for y in 0..h {
                        let at = y as u64 * self.depth_row_bytes;
                        rec.copy_from_host_buffer(&self.depth_host, at, renderer.host_depth().range(y * w, w));
                    }
                }
                renderer.record(&mut rec, avatar, input)?;
                rec.copy_to_host_buffer(renderer.rgba().range(0, 4 * w * h), &self.avatar_host, 0);
                let planes = if reference {
                    Some([rec.download(renderer.rgba())?, rec.download(renderer.depth())?])
                } else {
                    None
                };
                let recording = rec.finish_external();
                // The engine's transfer writes (avatar_rgba) before the composite's fragment
                // reads and wgpu's copy of it; its transfer reads (depth_copy) before the next
                // frame's copy into it.
                let barrier =
                    vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(
                        vk::AccessFlags::SHADER_READ | vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::TRANSFER_WRITE,
                    );
                ctx.raw_device().cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::FRAGMENT_SHADER | vk::PipelineStageFlags::TRANSFER,
                    vk::DependencyFlags::empty(),
                    &[barrier],
                    &[],
                    &[],
                );
                Ok::<_, HostError>((recording, planes))
            })
        };
        let (recording, planes) = recorded?;
        Ok(EngineFrame { commands: encoder.finish(), recording, planes })
    }

    /// Renders one frame (module docs): wgpu's scene, the avatar behind its depth (the renderer
    /// must have `set_occlusion(Some(Compositor::depth_convention()))` for that; without it the
    /// avatar is drawn over everything), the composite, and reads back what [`FrameOutput`]
    /// has. `reference`: also read back the engine's own RGBA and depth planes.
    pub fn render(
        &self,
        host: &WgpuHost,
        ctx: &Context,
        renderer: &mut Renderer,
        avatar: &Avatar,
        input: &FrameInput<'_>,
        reference: bool,
    ) -> Result<FrameOutput, HostError> {
        if renderer.size() != (self.width, self.height) {
            return Err(HostError::Wgpu(format!(
                "the renderer renders {:?}, the host's targets are {}×{}",
                renderer.size(),
                self.width,
                self.height
            )));
        }
        let frame = AvatarFrame { ctx, avatar, input, reference };
        for attempt in 1..=2 {
            let scene = self.encode_scene(host);
            let EngineFrame { commands: engine_commands, recording, planes } =
                self.encode_engine(host, renderer, frame)?;
            let composite = self.encode_composite(host);
            let Some(index) = host.queue.submit([scene, engine_commands, composite]) else {
                // SAFETY: the submission did not start, so nothing of the recording runs.
                unsafe { recording.completed() }?;
                return Err(HostError::Wgpu("Queue::submit did not start the frame's submission".into()));
            };
            host.device
                .poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: None })
                .map_err(|e| HostError::Wgpu(format!("poll: {e}")))?;
            // SAFETY: the submission holding the recording completed (waited just above).
            unsafe { recording.completed() }?;
            if renderer.finish(ctx)? {
                let (avatar_rgba, avatar_depth) = match planes {
                    Some([rgba, depth]) => {
                        let n = self.width as usize * self.height as usize;
                        (Some(rgba.read()[..4 * n].to_vec()), Some(depth.read()[..n].to_vec()))
                    }
                    None => (None, None),
                };
                return Ok(FrameOutput {
                    composited: self.read_rows(host, &self.readback_output, self.color_row_bytes, 4)?,
                    // Tightly packed planes: H "rows" of 4·W floats are the whole buffer in order.
                    host_avatar_rgba: self.read_rows(host, &self.readback_avatar, 16 * u64::from(self.width), 4)?,
                    host_color: self.read_rows(host, &self.readback_color, self.color_row_bytes, 4)?,
                    host_depth: self.read_rows(host, &self.readback_depth, self.depth_row_bytes, 1)?,
                    avatar_rgba,
                    avatar_depth,
                    attempts: attempt,
                });
            }
        }
        Err(HostError::Wgpu("the avatar's tile intersections overflowed twice".into()))
    }

    /// Maps a read-back buffer of `height` rows of `row_bytes` and keeps `channels × width`
    /// floats of each.
    fn read_rows(
        &self,
        host: &WgpuHost,
        buffer: &wgpu::Buffer,
        row_bytes: u64,
        channels: usize,
    ) -> Result<Vec<f32>, HostError> {
        let slice = buffer.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        host.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| HostError::Wgpu(format!("poll: {e}")))?;
        rx.recv()
            .map_err(|e| HostError::Wgpu(format!("map_async: {e}")))?
            .map_err(|e| HostError::Wgpu(format!("map_async: {e}")))?;
        let row = channels * self.width as usize;
        let out = {
            let view = slice.get_mapped_range().map_err(|e| HostError::Wgpu(format!("get_mapped_range: {e}")))?;
            let floats: Vec<f32> = bytemuck::pod_collect_to_vec(&view[..]);
            let stride = row_bytes as usize / 4;
            (0..self.height as usize).flat_map(|y| floats[y * stride..y * stride + row].to_vec()).collect()
        };
        buffer.unmap();
        Ok(out)
    }
}
