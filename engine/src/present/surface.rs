//! The window's `VkSurfaceKHR`, owned by a presenting context and destroyed before its
//! instance; the window itself is kept alive (an `Arc`) until the surface is gone.

use std::sync::Arc;

use ash::vk;
use raw_window_handle::{HasDisplayHandle, HasWindowHandle};

use crate::error::{Error, Result};

/// A window the engine can present to: its display and window handles, shareable across
/// threads (a `winit::window::Window` is one).
pub trait PresentTarget: HasDisplayHandle + HasWindowHandle + Send + Sync {}

impl<T: HasDisplayHandle + HasWindowHandle + Send + Sync> PresentTarget for T {}

/// The surface of a presenting context.
pub(crate) struct WindowSurface {
    pub loader: ash::khr::surface::Instance,
    pub handle: vk::SurfaceKHR,
    /// Keeps the native window alive while the surface refers to it.
    _window: Arc<dyn PresentTarget>,
}

/// The instance extensions presenting to `window`'s window system needs.
pub(crate) fn required_extensions(window: &dyn PresentTarget) -> Result<Vec<&'static std::ffi::CStr>> {
    let display =
        window.display_handle().map_err(|e| Error::Present(format!("the window has no display handle: {e}")))?;
    let names = ash_window::enumerate_required_extensions(display.as_raw()).map_err(|e| {
        Error::Present(format!("this window system has no Vulkan surface extension ({e}); X11 and Wayland do"))
    })?;
    // SAFETY: ash-window returns pointers to its static, NUL-terminated extension-name constants.
    Ok(names.iter().map(|&p| unsafe { std::ffi::CStr::from_ptr(p) }).collect())
}

impl WindowSurface {
    /// Creates the surface of `window` on `instance` (created with [`required_extensions`]).
    pub(crate) fn new(entry: &ash::Entry, instance: &ash::Instance, window: Arc<dyn PresentTarget>) -> Result<Self> {
        let display = window.display_handle().map_err(|e| Error::Present(format!("display handle: {e}")))?;
        let handle = window.window_handle().map_err(|e| Error::Present(format!("window handle: {e}")))?;
        // SAFETY: the handles come from a live window that `_window` keeps alive until the surface
        // is destroyed (`destroy`, before the instance); the instance has the surface extensions.
        let surface = unsafe { ash_window::create_surface(entry, instance, display.as_raw(), handle.as_raw(), None) }
            .map_err(|e| Error::Present(format!("vkCreate*SurfaceKHR failed: {e}")))?;
        Ok(Self { loader: ash::khr::surface::Instance::new(entry, instance), handle: surface, _window: window })
    }

    /// True when queue family `family` of `pd` can present to this surface.
    pub(crate) fn supports(&self, pd: vk::PhysicalDevice, family: u32) -> bool {
        // SAFETY: `pd` and the surface belong to the same instance; `family` is in range (callers
        // iterate the device's families).
        unsafe { self.loader.get_physical_device_surface_support(pd, family, self.handle) }.unwrap_or(false)
    }

    /// Destroys the surface; every swapchain of it must be gone. Runs once (the handle is nulled).
    pub(crate) fn destroy(&mut self) {
        if self.handle != vk::SurfaceKHR::null() {
            // SAFETY: no swapchain uses the surface any more (presenters keep the context alive,
            // so they are dropped before it) and the instance is alive.
            unsafe { self.loader.destroy_surface(self.handle, None) };
            self.handle = vk::SurfaceKHR::null();
        }
    }
}
