//! The surface format and present mode a presenter uses (the rules are in the module docs of
//! [`crate::present`]).

use ash::vk;

use crate::context::Shared;
use crate::error::{Error, Result, VkContext};
use crate::kernels::present::ByteOrder;

const FORMATS: [(vk::Format, ByteOrder); 4] = [
    (vk::Format::B8G8R8A8_UNORM, ByteOrder::Bgra),
    (vk::Format::R8G8B8A8_UNORM, ByteOrder::Rgba),
    (vk::Format::B8G8R8A8_SRGB, ByteOrder::Bgra),
    (vk::Format::R8G8B8A8_SRGB, ByteOrder::Rgba),
];

/// The surface format the engine writes (module docs), or why there is none.
pub(crate) fn choose_format(shared: &Shared) -> Result<(vk::SurfaceFormatKHR, ByteOrder)> {
    let surface = shared
        .surface
        .as_ref()
        .ok_or_else(|| Error::Present("this context was not made for a window (use Context::for_window)".into()))?;
    // SAFETY: the surface and physical device belong to this instance.
    let offered = unsafe { surface.loader.get_physical_device_surface_formats(shared.physical_device, surface.handle) }
        .vk_context(|| "vkGetPhysicalDeviceSurfaceFormatsKHR".into())?;
    pick_format(&offered, |format| {
        // SAFETY: a plain format query on this instance's device.
        let props = unsafe { shared.instance.get_physical_device_format_properties(shared.physical_device, format) };
        props
            .optimal_tiling_features
            .contains(vk::FormatFeatureFlags::TRANSFER_DST | vk::FormatFeatureFlags::COLOR_ATTACHMENT_BLEND)
    })
}

/// The first of [`FORMATS`] that `offered` has in the sRGB-nonlinear colour space and that is
/// `writable` (copy destination, blendable attachment); the error lists what was offered.
fn pick_format(
    offered: &[vk::SurfaceFormatKHR],
    writable: impl Fn(vk::Format) -> bool,
) -> Result<(vk::SurfaceFormatKHR, ByteOrder)> {
    for (format, order) in FORMATS {
        if let Some(f) = offered
            .iter()
            .find(|f| f.format == format && f.color_space == vk::ColorSpaceKHR::SRGB_NONLINEAR && writable(format))
        {
            return Ok((*f, order));
        }
    }
    let names: Vec<String> = offered.iter().map(|f| format!("{:?}/{:?}", f.format, f.color_space)).collect();
    Err(Error::Present(format!(
        "the surface offers {} — none of 8-bit RGBA/BGRA (UNORM or SRGB) in the sRGB-nonlinear colour space that the \
         device can copy to and blend on",
        if names.is_empty() { "no format".to_string() } else { names.join(", ") }
    )))
}

pub(crate) fn choose_present_mode(shared: &Shared, vsync: bool) -> Result<vk::PresentModeKHR> {
    if vsync {
        return Ok(vk::PresentModeKHR::FIFO);
    }
    let surface = shared.surface.as_ref().expect("checked by choose_format");
    // SAFETY: the surface and physical device belong to this instance.
    let modes =
        unsafe { surface.loader.get_physical_device_surface_present_modes(shared.physical_device, surface.handle) }
            .vk_context(|| "vkGetPhysicalDeviceSurfacePresentModesKHR".into())?;
    Ok([vk::PresentModeKHR::IMMEDIATE, vk::PresentModeKHR::MAILBOX]
        .into_iter()
        .find(|m| modes.contains(m))
        .unwrap_or(vk::PresentModeKHR::FIFO))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(format: vk::Format) -> vk::SurfaceFormatKHR {
        vk::SurfaceFormatKHR { format, color_space: vk::ColorSpaceKHR::SRGB_NONLINEAR }
    }

    #[test]
    fn formats_are_picked_in_order_and_refused_by_name() {
        let offered = [f(vk::Format::R8G8B8A8_SRGB), f(vk::Format::B8G8R8A8_UNORM)];
        assert_eq!(pick_format(&offered, |_| true).unwrap(), (offered[1], ByteOrder::Bgra));
        // A format the device cannot write is passed over.
        let no_bgra = |x: vk::Format| x != vk::Format::B8G8R8A8_UNORM;
        assert_eq!(pick_format(&offered, no_bgra).unwrap(), (offered[0], ByteOrder::Rgba));
        // Only formats the engine cannot write: a clear refusal listing them.
        let hdr = [
            f(vk::Format::A2B10G10R10_UNORM_PACK32),
            vk::SurfaceFormatKHR {
                format: vk::Format::B8G8R8A8_UNORM,
                color_space: vk::ColorSpaceKHR::EXTENDED_SRGB_LINEAR_EXT,
            },
        ];
        let e = pick_format(&hdr, |_| true).unwrap_err().to_string();
        assert!(e.starts_with("cannot present to the window: the surface offers A2B10G10R10_UNORM_PACK32"), "{e}");
        assert!(e.contains("none of 8-bit RGBA/BGRA"), "{e}");
        let e = pick_format(&[], |_| true).unwrap_err().to_string();
        assert!(e.contains("offers no format"), "{e}");
    }
}
