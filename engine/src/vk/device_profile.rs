//! The per-device choices the kernel families make, decided once from the device type.
//!
//! - [`DeviceProfile`]: what kind of device runs the kernels. [`Capabilities::profile`] derives it
//!   from `VkPhysicalDeviceType` (CPU → [`DeviceProfile::Cpu`], anything else →
//!   [`DeviceProfile::Gpu`]); every device-dependent choice (load path, GEMM register block,
//!   rasterizer rows, radix tile write, FLAME table layout) reads it from there.
//!   [`ContextOptions::device_profile`](crate::ContextOptions::device_profile) (env
//!   `TEXAVATARS_DEVICE_PROFILE=cpu|gpu|auto`) overrides it, so that a CPU driver can run every
//!   choice a GPU makes: the GPU's code path tested end to end on lavapipe.
//! - [`LoadPath`]: how the GEMM and rasterizer kernels read the data each invocation works on
//!   ([`DeviceProfile::load_path`]); both paths do the same float operations in the same order.

use ash::vk;

use super::device::Capabilities;
use crate::{Error, Result};

/// The environment variable that overrides the device's profile: `cpu`, `gpu`, or `auto` (or
/// unset, or empty) for the one its type gives.
pub const DEVICE_PROFILE_ENV: &str = "TEXAVATARS_DEVICE_PROFILE";

/// The kind of device the kernels run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceProfile {
    /// A CPU implementation (Mesa's llvmpipe/lavapipe): a subgroup is one SIMD register, and a
    /// storage-buffer or shared-memory load whose address the compiler cannot prove constant is
    /// a loop over the lanes (a scalar load per lane and component), while a texel fetch is one
    /// gather; a barrier turns a kernel into coroutines whose state lives in memory.
    Cpu,
    /// A GPU (discrete, integrated, virtual or other): subgroup-uniform loads broadcast in
    /// hardware, shared memory and barriers are cheap.
    Gpu,
}

impl DeviceProfile {
    /// The profile of a device of type `kind`.
    pub fn of(kind: vk::PhysicalDeviceType) -> Self {
        if kind == vk::PhysicalDeviceType::CPU {
            Self::Cpu
        } else {
            Self::Gpu
        }
    }

    /// The override `text` names (`cpu`, `gpu`; `auto` or empty: none), for
    /// [`DEVICE_PROFILE_ENV`]; another word is refused, naming the variable.
    pub fn parse_override(text: &str) -> Result<Option<Self>> {
        match text.trim().to_ascii_lowercase().as_str() {
            "" | "auto" => Ok(None),
            "cpu" => Ok(Some(Self::Cpu)),
            "gpu" => Ok(Some(Self::Gpu)),
            _ => Err(Error::Input {
                what: DEVICE_PROFILE_ENV.into(),
                problem: format!("\"{text}\" is not a device profile: use cpu, gpu or auto"),
            }),
        }
    }

    /// The override [`DEVICE_PROFILE_ENV`] asks for, if any.
    pub fn override_from_env() -> Result<Option<Self>> {
        match std::env::var(DEVICE_PROFILE_ENV) {
            Ok(text) => Self::parse_override(&text),
            Err(std::env::VarError::NotPresent) => Ok(None),
            Err(std::env::VarError::NotUnicode(text)) => Self::parse_override(&text.to_string_lossy()),
        }
    }

    /// The load path this device's kernels take: [`LoadPath::Fetch`] on a CPU driver (where a
    /// fetch is one gather and a staged load a loop over the lanes), [`LoadPath::Staged`] on a GPU.
    pub fn load_path(self) -> LoadPath {
        match self {
            Self::Cpu => LoadPath::Fetch,
            Self::Gpu => LoadPath::Staged,
        }
    }

    /// Whether the device executes a load one lane at a time, whatever its address (CPU drivers):
    /// loads, not FMAs, then bound the product kernels.
    pub fn loads_per_lane(self) -> bool {
        self == Self::Cpu
    }
}

/// How the GEMM and rasterizer kernels read their inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LoadPath {
    /// Batches staged through shared memory by the whole workgroup, then read from there (GPUs:
    /// shared memory is fast and a subgroup-uniform load is one broadcast).
    Staged,
    /// Each lane reads what it needs through uniform texel buffers with `texelFetch`, nothing
    /// staged and no barrier (CPU drivers: a fetch is one branch-free gather; a storage or
    /// shared-memory load is a loop over the lanes). The `_fetch` kernels (`GEMM_FETCH`,
    /// `RASTER_FETCH`); a buffer over `maxTexelBufferElements` texels takes the staged kernels.
    Fetch,
}

impl LoadPath {
    /// The other path (tests compare both).
    pub fn other(self) -> Self {
        match self {
            Self::Staged => Self::Fetch,
            Self::Fetch => Self::Staged,
        }
    }
}

impl Capabilities {
    /// This device's profile: from its type unless the context's options override it (module
    /// docs).
    pub fn profile(&self) -> DeviceProfile {
        self.profile
    }

    /// These capabilities with `profile` in place of the type's, when there is one.
    pub(crate) fn with_profile(mut self, profile: Option<DeviceProfile>) -> Self {
        self.profile = profile.unwrap_or(self.profile);
        self
    }

    /// The load path every kernel family takes on this device ([`DeviceProfile::load_path`]).
    pub fn load_path(&self) -> LoadPath {
        self.profile().load_path()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_drivers_fetch_and_gpus_stage() {
        assert_eq!(DeviceProfile::of(vk::PhysicalDeviceType::CPU), DeviceProfile::Cpu);
        for kind in [
            vk::PhysicalDeviceType::DISCRETE_GPU,
            vk::PhysicalDeviceType::INTEGRATED_GPU,
            vk::PhysicalDeviceType::VIRTUAL_GPU,
            vk::PhysicalDeviceType::OTHER,
        ] {
            assert_eq!(DeviceProfile::of(kind), DeviceProfile::Gpu, "{kind:?}");
        }
        assert_eq!(DeviceProfile::Cpu.load_path(), LoadPath::Fetch);
        assert_eq!(DeviceProfile::Gpu.load_path(), LoadPath::Staged);
        assert!(DeviceProfile::Cpu.loads_per_lane() && !DeviceProfile::Gpu.loads_per_lane());
        assert_eq!(LoadPath::Fetch.other(), LoadPath::Staged);
        assert_eq!(LoadPath::Staged.other(), LoadPath::Fetch);
    }

    #[test]
    fn overrides_are_named_words_and_anything_else_is_refused() {
        assert_eq!(DeviceProfile::parse_override("").unwrap(), None);
        assert_eq!(DeviceProfile::parse_override("auto").unwrap(), None);
        assert_eq!(DeviceProfile::parse_override("cpu").unwrap(), Some(DeviceProfile::Cpu));
        assert_eq!(DeviceProfile::parse_override(" GPU ").unwrap(), Some(DeviceProfile::Gpu));
        let refused = DeviceProfile::parse_override("discrete").unwrap_err().to_string();
        assert!(refused.contains(DEVICE_PROFILE_ENV) && refused.contains("\"discrete\""), "{refused}");
    }
}
