//! The host's own scene: a checkered floor and boxes drawn by wgpu with a depth buffer, through
//! the avatar's camera.
//!
//! The avatar's camera is OpenCV's (x right, y down, z forward; pixel `i` has its centre at
//! `i + 0.5`, as the engine's rasterizer has it). [`clip_from_camera`] turns it into wgpu's clip
//! space: x and z as Vulkan's (depth `0..1`, standard Z: near → 0, far → 1), but y *up* — wgpu
//! flips the viewport on Vulkan so its NDC y points up like D3D's and Metal's, while Vulkan's own
//! NDC y points down like OpenCV's. Hence the minus sign on `fy` below; a raw-Vulkan host would
//! not have it.

use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Mat4, Vec3, Vec4};

use crate::HostError;

/// wgpu's clip space from OpenCV camera space for a `width × height` image with intrinsics
/// `fx, fy, cx, cy` (pixels) and planes `near < far`: `u = fx·x/z + cx` is the framebuffer x,
/// `v = fy·y/z + cy` the framebuffer y (down), and the depth buffer holds
/// `d = far·(z − near) / (z·(far − near))`, which is
/// `engine::kernels::splat::host_depth::DepthConvention::Perspective { near, far, reversed: false }`.
#[allow(clippy::too_many_arguments)]
pub fn clip_from_camera(fx: f32, fy: f32, cx: f32, cy: f32, width: u32, height: u32, near: f32, far: f32) -> Mat4 {
    let (w, h) = (width as f32, height as f32);
    let depth_scale = far / (far - near);
    Mat4::from_cols(
        Vec4::new(2.0 * fx / w, 0.0, 0.0, 0.0),
        // wgpu's NDC y is up: y_ndc = 1 − 2v/h.
        Vec4::new(0.0, -2.0 * fy / h, 0.0, 0.0),
        Vec4::new(2.0 * cx / w - 1.0, 1.0 - 2.0 * cy / h, depth_scale, 1.0),
        Vec4::new(0.0, 0.0, -near * depth_scale, 0.0),
    )
}

/// A row-major rigid `world_to_camera` (the avatar file's cameras) as a glam matrix.
pub fn world_to_camera(rows: &[[f32; 4]; 4]) -> Mat4 {
    Mat4::from_cols_array_2d(rows).transpose()
}

/// A vertex of the host's scene: world position, colour, and checker coordinates (the floor's
/// tiles; constant on a box).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Vertex {
    /// World position.
    pub position: [f32; 3],
    /// Linear RGB.
    pub color: [f32; 3],
    /// Checker coordinates: tiles alternate at integer steps.
    pub checker: [f32; 2],
}

/// A box: centre and three half-extent vectors (its edges' directions and half-lengths), world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    /// Centre, world.
    pub centre: Vec3,
    /// Half-extent along each of its own axes, world (orthogonal).
    pub axes: [Vec3; 3],
    /// Base colour; the faces along each axis are shaded differently.
    pub color: Vec3,
}

/// A checkered quad: four world corners in order around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Floor {
    /// Corners, in order around the quad.
    pub corners: [Vec3; 4],
    /// Tiles along each edge.
    pub tiles: f32,
    /// Base colour (the other tiles are darker).
    pub color: Vec3,
}

/// What the host draws.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// Floors.
    pub floors: Vec<Floor>,
    /// Boxes.
    pub boxes: Vec<Cuboid>,
}

impl Floor {
    /// A horizontal (constant world `y`) square floor of half-size `half` around `(x, z)`.
    pub fn horizontal(y: f32, x: f32, z: f32, half: f32, tiles: f32, color: Vec3) -> Self {
        let c = |dx: f32, dz: f32| Vec3::new(x + dx * half, y, z + dz * half);
        Self { corners: [c(-1.0, -1.0), c(1.0, -1.0), c(1.0, 1.0), c(-1.0, 1.0)], tiles, color }
    }
}

impl Cuboid {
    /// A box given in camera space (OpenCV axes) by its centre and half-sizes along the camera's
    /// axes, placed in the world through `world_to_camera` (rigid).
    pub fn facing_camera(world_to_camera: Mat4, centre: Vec3, half: Vec3, color: Vec3) -> Self {
        let camera_to_world = world_to_camera.inverse();
        let rotation = Mat3::from_mat4(camera_to_world);
        Self {
            centre: camera_to_world.transform_point3(centre),
            axes: [rotation * Vec3::X * half.x, rotation * Vec3::Y * half.y, rotation * Vec3::Z * half.z],
            color,
        }
    }

    /// The eight corners, world.
    pub fn corners(&self) -> [Vec3; 8] {
        let [a, b, c] = self.axes;
        [0, 1, 2, 3, 4, 5, 6, 7].map(|i| {
            let s = |bit: u32| if i & (1 << bit) != 0 { 1.0 } else { -1.0 };
            self.centre + s(0) * a + s(1) * b + s(2) * c
        })
    }
}

impl Scene {
    /// Triangle-list vertices of every floor and box.
    pub fn vertices(&self) -> Vec<Vertex> {
        let mut out = Vec::new();
        for f in &self.floors {
            let uv = [[0.0, 0.0], [f.tiles, 0.0], [f.tiles, f.tiles], [0.0, f.tiles]];
            for i in [0, 1, 2, 0, 2, 3] {
                out.push(Vertex { position: f.corners[i].into(), color: f.color.into(), checker: uv[i] });
            }
        }
        for b in &self.boxes {
            let corners = b.corners();
            // Each face: the corners with one axis' sign fixed, in an order around the face.
            for axis in 0..3 {
                let shade = [1.0, 0.8, 0.6][axis];
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                for side in [0, 1] {
                    let corner = |su: u32, sv: u32| corners[(side << axis | su << u | sv << v) as usize];
                    let quad = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                    for i in [0, 1, 2, 0, 2, 3] {
                        out.push(Vertex {
                            position: quad[i].into(),
                            color: (b.color * shade).into(),
                            checker: [0.5, 0.5],
                        });
                    }
                }
            }
        }
        out
    }
}

/// A shader module from WGSL, parsed here and handed to wgpu as naga IR. Given WGSL text, wgpu
/// with `InstanceFlags::DEBUG` writes it into the SPIR-V as `OpSource WGSL` (source language 10),
/// which the SPIR-V validator inside older Khronos layers (Debian 12's 1.3.239) does not know: it
/// reports the module invalid and validates nothing else in it. From IR, wgpu writes no
/// `OpSource`, and the layer checks the whole module.
pub(crate) fn shader_module(device: &wgpu::Device, label: &str, wgsl: &str) -> Result<wgpu::ShaderModule, HostError> {
    let module = wgpu::naga::front::wgsl::parse_str(wgsl).map_err(|e| HostError::Wgpu(e.emit_to_string(wgsl)))?;
    Ok(device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Naga(std::borrow::Cow::Owned(module)),
    }))
}

/// The scene's shaders: world → clip through one matrix, flat colour, the floor's checker.
pub(crate) const SCENE_WGSL: &str = r#"
struct View {
    clip_from_world: mat4x4<f32>,
};
@group(0) @binding(0) var<uniform> view: View;

struct Varyings {
    @builtin(position) position: vec4<f32>,
    @location(0) color: vec3<f32>,
    @location(1) checker: vec2<f32>,
};

@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) color: vec3<f32>, @location(2) checker: vec2<f32>) -> Varyings {
    var out: Varyings;
    out.position = view.clip_from_world * vec4<f32>(position, 1.0);
    out.color = color;
    out.checker = checker;
    return out;
}

@fragment
fn fs(in: Varyings) -> @location(0) vec4<f32> {
    let tile = (i32(floor(in.checker.x)) + i32(floor(in.checker.y))) & 1;
    let shade = select(1.0, 0.55, tile == 1);
    return vec4<f32>(in.color * shade, 1.0);
}
"#;

/// The composite: premultiplied avatar over the host's colour, `out = avatar + (1 − α)·host`,
/// per pixel; the avatar's planes `[4][H][W]` as the engine wrote them.
pub(crate) const COMPOSITE_WGSL: &str = r#"
@group(0) @binding(0) var host_color: texture_2d<f32>;
@group(0) @binding(1) var<storage, read> avatar: array<f32>;

@vertex
fn vs(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    // One triangle over the whole target.
    let corner = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(corner * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn fs(@builtin(position) position: vec4<f32>) -> @location(0) vec4<f32> {
    let size = textureDimensions(host_color);
    let xy = vec2<u32>(position.xy);
    let plane = size.x * size.y;
    let p = xy.y * size.x + xy.x;
    let a = vec4<f32>(avatar[p], avatar[plane + p], avatar[2u * plane + p], avatar[3u * plane + p]);
    let host = textureLoad(host_color, xy, 0);
    return a + (1.0 - a.w) * host;
}
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clip_matrix_puts_a_camera_point_on_its_pixel_and_depth() {
        let (fx, fy, cx, cy, w, h, near, far) = (70.0, 65.0, 30.5, 25.0, 64, 48, 0.05, 20.0);
        let m = clip_from_camera(fx, fy, cx, cy, w, h, near, far);
        let p = Vec3::new(0.1, -0.07, 0.8);
        let clip = m * p.extend(1.0);
        let ndc = clip.truncate() / clip.w;
        // wgpu's viewport: framebuffer x = (ndc.x + 1)·w/2, y = (1 − ndc.y)·h/2.
        let (u, v) = ((ndc.x + 1.0) * w as f32 / 2.0, (1.0 - ndc.y) * h as f32 / 2.0);
        assert!((u - (fx * p.x / p.z + cx)).abs() < 1e-4, "u = {u}");
        assert!((v - (fy * p.y / p.z + cy)).abs() < 1e-4, "v = {v}");
        let d = far * (p.z - near) / (p.z * (far - near));
        assert!((ndc.z - d).abs() < 1e-6, "depth {} against {d}", ndc.z);
        let at = |z: f32| {
            let c = m * Vec4::new(0.0, 0.0, z, 1.0);
            c.z / c.w
        };
        assert!(at(near).abs() < 1e-6 && (at(far) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn a_box_facing_the_camera_has_its_corners_around_its_centre() {
        let rows = [[0.0, 0.0, -1.0, 0.2], [0.0, -1.0, 0.0, 0.1], [-1.0, 0.0, 0.0, 1.5], [0.0, 0.0, 0.0, 1.0]];
        let w2c = world_to_camera(&rows);
        assert_eq!(w2c.transform_point3(Vec3::new(1.0, 2.0, 3.0)), Vec3::new(-2.8, -1.9, 0.5));
        let b = Cuboid::facing_camera(w2c, Vec3::new(0.0, 0.0, 0.5), Vec3::new(0.1, 0.2, 0.05), Vec3::ONE);
        for corner in b.corners() {
            let c = w2c.transform_point3(corner);
            assert!((c.x.abs() - 0.1).abs() < 1e-5 && (c.y.abs() - 0.2).abs() < 1e-5, "{c}");
            assert!((c.z - 0.5).abs() - 0.05 < 1e-5, "{c}");
        }
        assert_eq!(Scene { floors: vec![], boxes: vec![b] }.vertices().len(), 36);
    }
}
