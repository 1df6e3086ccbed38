//! The window a context presents to, as the context sees it. With the `present` feature it is
//! a real window and its `VkSurfaceKHR` ([`crate::present`]); without it both are uninhabited
//! types, so the context keeps one code path (a headless context never has a window) while a
//! headless build compiles and links none of the window-system crates (`ash-window`,
//! `raw-window-handle`).

#[cfg(feature = "present")]
pub(crate) use crate::present::surface::{required_extensions, WindowSurface};

/// A window a presenting context is made for ([`crate::Context::for_window`]).
#[cfg(feature = "present")]
pub(crate) type Window = std::sync::Arc<dyn crate::present::PresentTarget>;

#[cfg(not(feature = "present"))]
pub(crate) use absent::{required_extensions, Window, WindowSurface};

#[cfg(not(feature = "present"))]
mod absent {
    use ash::vk;

    use crate::error::Result;

    /// No window: this build cannot present.
    pub(crate) enum Window {}

    /// No surface: this build cannot present.
    pub(crate) enum WindowSurface {}

    pub(crate) fn required_extensions(window: &Window) -> Result<Vec<&'static std::ffi::CStr>> {
        match *window {}
    }

    impl WindowSurface {
        pub(crate) fn new(_entry: &ash::Entry, _instance: &ash::Instance, window: Window) -> Result<Self> {
            match window {}
        }

        pub(crate) fn supports(&self, _pd: vk::PhysicalDevice, _family: u32) -> bool {
            match *self {}
        }

        pub(crate) fn destroy(&mut self) {
            match *self {}
        }
    }
}
