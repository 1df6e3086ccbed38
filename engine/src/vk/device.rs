//! Physical-device choice and the capability check every context runs, owned or borrowed.
//!
//! Choice: `TEXAVATARS_DEVICE=<substring>` picks the first device whose name contains it
//! (case-insensitive); otherwise discrete GPU > integrated > virtual > CPU (lavapipe) > other.
//! Requirements are checked up front and reported by name; optional features (float32 atomic
//! add) are recorded in [`Capabilities`] so kernels can pick their fallback.

use ash::vk;

use super::device_profile::DeviceProfile;
use crate::error::{Error, Result, VkContext};

/// Environment variable selecting a device by (part of) its name.
pub const DEVICE_ENV: &str = "TEXAVATARS_DEVICE";

/// Subgroup operations the engine's kernels use in compute shaders.
pub const REQUIRED_SUBGROUP_OPERATIONS: vk::SubgroupFeatureFlags = vk::SubgroupFeatureFlags::from_raw(
    vk::SubgroupFeatureFlags::BASIC.as_raw()
        | vk::SubgroupFeatureFlags::VOTE.as_raw()
        | vk::SubgroupFeatureFlags::ARITHMETIC.as_raw()
        | vk::SubgroupFeatureFlags::BALLOT.as_raw(),
);

/// The largest workgroup any kernel uses, and the shared memory any kernel may take.
pub const REQUIRED_WORKGROUP_INVOCATIONS: u32 = 256;
/// Shared memory per workgroup that kernels may use (DESIGN §4).
pub const REQUIRED_SHARED_MEMORY_BYTES: u32 = 32 * 1024;

/// What the chosen device offers, as the kernels need to know it.
#[derive(Debug, Clone)]
pub struct Capabilities {
    /// `VkPhysicalDeviceProperties::deviceName`.
    pub device_name: String,
    /// Discrete, integrated, CPU, ...
    pub device_type: vk::PhysicalDeviceType,
    /// The device's Vulkan version.
    pub api_version: u32,
    /// Subgroup size compute shaders see by default.
    pub subgroup_size: u32,
    /// Supported subgroup operations in compute.
    pub subgroup_operations: vk::SubgroupFeatureFlags,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f64,
    /// Meaningful bits of a timestamp on the compute queue.
    pub timestamp_valid_bits: u32,
    /// `maxComputeWorkGroupCount`.
    pub max_workgroup_count: [u32; 3],
    /// `maxComputeSharedMemorySize`.
    pub max_shared_memory_bytes: u32,
    /// `minStorageBufferOffsetAlignment`.
    pub storage_buffer_offset_alignment: u64,
    /// `maxStorageBufferRange`: the largest range one binding may cover.
    pub max_storage_buffer_range: u64,
    /// `minTexelBufferOffsetAlignment`.
    pub texel_buffer_offset_alignment: u64,
    /// `maxTexelBufferElements`: the most texels one texel-buffer view may cover.
    pub max_texel_buffer_elements: u64,
    /// Size of device-local heaps in bytes (the largest one).
    pub device_local_bytes: u64,
    /// The profile every per-device kernel choice reads ([`Capabilities::profile`]): from
    /// `device_type`, or the context options' override.
    pub(crate) profile: DeviceProfile,
}

fn type_rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

pub(crate) fn device_name(props: &vk::PhysicalDeviceProperties) -> String {
    props.device_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|_| "?".into())
}

/// Picks a physical device: by `wanted` name substring if given, else by type preference.
pub(crate) fn choose_physical_device(
    instance: &ash::Instance,
    wanted: Option<&str>,
) -> Result<(vk::PhysicalDevice, vk::PhysicalDeviceProperties)> {
    // SAFETY: enumeration on a live instance.
    let devices =
        unsafe { instance.enumerate_physical_devices() }.vk_context(|| "vkEnumeratePhysicalDevices".into())?;
    let mut candidates: Vec<_> = devices
        .into_iter()
        .map(|pd| {
            // SAFETY: `pd` came from this instance.
            let props = unsafe { instance.get_physical_device_properties(pd) };
            (pd, props)
        })
        .collect();
    if candidates.is_empty() {
        return Err(Error::NoDevice(
            "the Vulkan loader found no device (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers` \
             provides lavapipe)"
                .into(),
        ));
    }
    if let Some(wanted) = wanted.filter(|w| !w.is_empty()) {
        let needle = wanted.to_lowercase();
        return candidates.iter().find(|(_, p)| device_name(p).to_lowercase().contains(&needle)).copied().ok_or_else(
            || {
                let names: Vec<_> = candidates.iter().map(|(_, p)| device_name(p)).collect();
                Error::NoDevice(format!("{DEVICE_ENV}={wanted} matches none of: {}", names.join(", ")))
            },
        );
    }
    candidates.sort_by_key(|(_, p)| type_rank(p.device_type));
    Ok(candidates[0])
}

/// Devices in the order [`choose_physical_device`] prefers them (only the named one when
/// `wanted` is given).
pub(crate) fn ranked_devices(instance: &ash::Instance, wanted: Option<&str>) -> Result<Vec<vk::PhysicalDevice>> {
    if wanted.is_some_and(|w| !w.is_empty()) {
        return Ok(vec![choose_physical_device(instance, wanted)?.0]);
    }
    // SAFETY: enumeration on a live instance.
    let mut devices =
        unsafe { instance.enumerate_physical_devices() }.vk_context(|| "vkEnumeratePhysicalDevices".into())?;
    if devices.is_empty() {
        return Err(choose_physical_device(instance, None).err().unwrap_or(Error::NoDevice("no device".into())));
    }
    // SAFETY: each `pd` came from this instance.
    devices.sort_by_key(|&pd| type_rank(unsafe { instance.get_physical_device_properties(pd) }.device_type));
    Ok(devices)
}

/// The name of physical device `pd`.
pub(crate) fn physical_device_name(instance: &ash::Instance, pd: vk::PhysicalDevice) -> String {
    // SAFETY: `pd` belongs to `instance`.
    device_name(&unsafe { instance.get_physical_device_properties(pd) })
}

/// A queue family of `pd` that computes, has timestamps and passes `presents` (it can present to
/// the window's surface).
pub(crate) fn presenting_queue_family(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
    presents: impl Fn(u32) -> bool,
) -> Option<u32> {
    // SAFETY: `pd` belongs to `instance`.
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    pick_presenting_family(&families, presents)
}

/// The first of `families` that computes, has timestamps and `presents`.
fn pick_presenting_family(families: &[vk::QueueFamilyProperties], presents: impl Fn(u32) -> bool) -> Option<u32> {
    (0..families.len() as u32).find(|&i| computes_with_timestamps(&families[i as usize]) && presents(i))
}

/// A family the engine can run on: it has queues, computes and writes timestamps.
fn computes_with_timestamps(f: &vk::QueueFamilyProperties) -> bool {
    f.queue_flags.contains(vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0 && f.queue_count > 0
}

/// True when `pd` offers device extension `name`.
pub(crate) fn has_device_extension(instance: &ash::Instance, pd: vk::PhysicalDevice, name: &std::ffi::CStr) -> bool {
    // SAFETY: `pd` belongs to `instance`.
    let extensions = unsafe { instance.enumerate_device_extension_properties(pd) }.unwrap_or_default();
    extensions.iter().any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == name))
}

/// A compute-capable queue family with timestamps, preferring one without graphics.
pub(crate) fn choose_queue_family(instance: &ash::Instance, pd: vk::PhysicalDevice) -> Option<u32> {
    // SAFETY: `pd` belongs to `instance`.
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let pick = families
        .iter()
        .position(|f| computes_with_timestamps(f) && !f.queue_flags.contains(vk::QueueFlags::GRAPHICS))
        .or_else(|| families.iter().position(computes_with_timestamps))
        .or_else(|| families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)));
    pick.map(|i| i as u32)
}

/// Checks every requirement and gathers the capabilities; errors name the first missing feature.
pub(crate) fn check_capabilities(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
    queue_family: u32,
) -> Result<Capabilities> {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup);
    // SAFETY: core 1.1 query with a core 1.1 chain.
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let props = props2.properties;
    let name = device_name(&props);
    let missing = |feature: String| Error::MissingFeature { device: name.clone(), feature };
    if vk::api_version_major(props.api_version) < 1
        || (vk::api_version_major(props.api_version) == 1 && vk::api_version_minor(props.api_version) < 1)
    {
        return Err(missing("Vulkan 1.1 (subgroup operations, properties2)".into()));
    }
    // SAFETY: `pd` belongs to `instance`.
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let family = families
        .get(queue_family as usize)
        .ok_or_else(|| missing(format!("queue family {queue_family} (index out of range)")))?;
    if !family.queue_flags.contains(vk::QueueFlags::COMPUTE) {
        return Err(missing(format!("compute on queue family {queue_family}")));
    }
    if family.timestamp_valid_bits == 0 {
        return Err(missing(format!("timestamps on queue family {queue_family} (timestampValidBits = 0)")));
    }
    if !subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE) {
        return Err(missing("subgroup operations in compute shaders".into()));
    }
    let lacking = REQUIRED_SUBGROUP_OPERATIONS & !subgroup.supported_operations;
    if !lacking.is_empty() {
        return Err(missing(format!("subgroup operations {lacking:?} in compute shaders")));
    }
    let limits = &props.limits;
    if limits.max_compute_work_group_invocations < REQUIRED_WORKGROUP_INVOCATIONS
        || limits.max_compute_work_group_size[0] < REQUIRED_WORKGROUP_INVOCATIONS
    {
        return Err(missing(format!("{REQUIRED_WORKGROUP_INVOCATIONS} invocations per compute workgroup")));
    }
    if limits.max_compute_shared_memory_size < REQUIRED_SHARED_MEMORY_BYTES {
        return Err(missing(format!(
            "{REQUIRED_SHARED_MEMORY_BYTES} bytes of compute shared memory (device has {})",
            limits.max_compute_shared_memory_size
        )));
    }
    if limits.max_per_stage_descriptor_storage_buffers < 8 {
        return Err(missing("8 storage buffers per shader stage".into()));
    }
    // SAFETY: `pd` belongs to `instance`.
    let memory = unsafe { instance.get_physical_device_memory_properties(pd) };
    let device_local_bytes = memory.memory_heaps[..memory.memory_heap_count as usize]
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .max()
        .unwrap_or(0);
    Ok(Capabilities {
        device_name: name,
        device_type: props.device_type,
        api_version: props.api_version,
        subgroup_size: subgroup.subgroup_size,
        subgroup_operations: subgroup.supported_operations,
        timestamp_period_ns: f64::from(limits.timestamp_period),
        timestamp_valid_bits: family.timestamp_valid_bits,
        max_workgroup_count: limits.max_compute_work_group_count,
        max_shared_memory_bytes: limits.max_compute_shared_memory_size,
        storage_buffer_offset_alignment: limits.min_storage_buffer_offset_alignment,
        max_storage_buffer_range: u64::from(limits.max_storage_buffer_range),
        texel_buffer_offset_alignment: limits.min_texel_buffer_offset_alignment,
        max_texel_buffer_elements: u64::from(limits.max_texel_buffer_elements),
        device_local_bytes,
        profile: DeviceProfile::of(props.device_type),
    })
}

/// Names of the devices the loader sees, for diagnostics.
pub(crate) fn list_devices(instance: &ash::Instance) -> Vec<String> {
    // SAFETY: enumeration on a live instance.
    let devices = unsafe { instance.enumerate_physical_devices() }.unwrap_or_default();
    devices
        .into_iter()
        .map(|pd| {
            // SAFETY: `pd` came from this instance.
            let props = unsafe { instance.get_physical_device_properties(pd) };
            format!("{} ({:?})", device_name(&props), props.device_type)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn family(flags: vk::QueueFlags, timestamp_valid_bits: u32) -> vk::QueueFamilyProperties {
        vk::QueueFamilyProperties { queue_flags: flags, queue_count: 1, timestamp_valid_bits, ..Default::default() }
    }

    #[test]
    fn the_presenting_family_computes_times_and_presents() {
        let (c, g, t) = (vk::QueueFlags::COMPUTE, vk::QueueFlags::GRAPHICS, vk::QueueFlags::TRANSFER);
        // A compute-only family that cannot present, a graphics+compute one that can.
        let families = [family(c, 64), family(g | c, 64), family(t, 0)];
        assert_eq!(pick_presenting_family(&families, |i| i != 0), Some(1));
        // Presenting only from a family without compute, or without timestamps: none.
        assert_eq!(pick_presenting_family(&families, |i| i == 2), None);
        let untimed = [family(g | c, 0)];
        assert_eq!(pick_presenting_family(&untimed, |_| true), None);
        assert_eq!(pick_presenting_family(&[], |_| true), None);
    }
}
