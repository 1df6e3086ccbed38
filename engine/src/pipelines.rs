//! Pipelines shared per context, and the context's `VkPipelineCache`.
//!
//! - Sharing: a kernel created again with the same declaration, specialization constants and
//!   push-constant size on the same context gets the pipeline already built (its interface is
//!   still checked each time, without the device). The store holds weak references, so a
//!   pipeline lives exactly as long as some kernel uses it (nothing is kept past its last user,
//!   and nothing holds the device open). A host's second renderer of an avatar builds nothing.
//! - The cache: every pipeline is created through one `VkPipelineCache` per context. A host can
//!   save it ([`crate::Context::pipeline_cache_data`]) and hand it to a later process
//!   ([`crate::Context::load_pipeline_cache`]) before creating kernels, so drivers that compile
//!   (GPUs) skip the compile. Data is checked before the driver sees it: its header must be
//!   Vulkan's version-one header for this device (vendor, device and pipeline-cache UUID);
//!   data for another device or driver is ignored (a driver update invalidates every cache),
//!   data that is not a pipeline cache at all is refused.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock, RwLockReadGuard, RwLockWriteGuard, Weak};

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::kernel::{KernelDecl, KernelInner};

/// What makes two pipelines the same.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct PipelineKey {
    name: &'static str,
    spirv: (usize, usize),
    bindings: (usize, usize),
    spec: Vec<u8>,
    push_bytes: u32,
}

impl PipelineKey {
    pub fn new(decl: &KernelDecl, spec: &[u8], push_bytes: u32) -> Self {
        Self {
            name: decl.name,
            spirv: (decl.spirv.as_ptr() as usize, decl.spirv.len()),
            bindings: (decl.bindings.as_ptr() as usize, decl.bindings.len()),
            spec: spec.to_vec(),
            push_bytes,
        }
    }
}

/// The context's pipelines (module docs).
pub(crate) struct PipelineStore {
    pub cache: vk::PipelineCache,
    /// Pipeline creation reads the cache (shared); a merge into it writes it (exclusive: Vulkan
    /// wants the destination of vkMergePipelineCaches externally synchronized).
    cache_use: RwLock<()>,
    built: Mutex<HashMap<PipelineKey, Weak<KernelInner>>>,
}

impl PipelineStore {
    pub fn new(device: &ash::Device) -> Result<Self> {
        // SAFETY: an empty cache on a live device; destroyed in `destroy` before the device.
        let cache = unsafe { device.create_pipeline_cache(&vk::PipelineCacheCreateInfo::default(), None) }
            .vk_context(|| "vkCreatePipelineCache".into())?;
        Ok(Self { cache, cache_use: RwLock::new(()), built: Mutex::new(HashMap::new()) })
    }

    /// Held while a pipeline is created through the cache.
    pub fn reading(&self) -> RwLockReadGuard<'_, ()> {
        self.cache_use.read().unwrap_or_else(|e| e.into_inner())
    }

    /// Held while data is merged into the cache.
    pub fn writing(&self) -> RwLockWriteGuard<'_, ()> {
        self.cache_use.write().unwrap_or_else(|e| e.into_inner())
    }

    /// The live pipeline for `key`, if some kernel still holds it.
    pub fn get(&self, key: &PipelineKey) -> Option<Arc<KernelInner>> {
        self.built.lock().unwrap_or_else(|e| e.into_inner()).get(key).and_then(Weak::upgrade)
    }

    /// Remembers `inner` for `key` (and forgets pipelines no kernel holds any more).
    pub fn insert(&self, key: PipelineKey, inner: &Arc<KernelInner>) {
        let mut built = self.built.lock().unwrap_or_else(|e| e.into_inner());
        built.retain(|_, weak| weak.strong_count() > 0);
        built.insert(key, Arc::downgrade(inner));
    }

    /// Destroys the cache.
    ///
    /// # Safety
    /// No pipeline creation may be running or follow; `device` is the one it was made on.
    pub unsafe fn destroy(&self, device: &ash::Device) {
        // SAFETY: the caller guarantees no concurrent use; the cache belongs to `device`.
        unsafe { device.destroy_pipeline_cache(self.cache, None) };
    }
}

/// Bytes of Vulkan's version-one pipeline-cache header.
const HEADER_BYTES: usize = 16 + vk::UUID_SIZE;

/// Whether `data` is a pipeline cache for the device of `properties`: `Ok(false)` for another
/// device or driver, `Err` for data that is no pipeline cache (module docs).
pub(crate) fn cache_matches(data: &[u8], properties: &vk::PhysicalDeviceProperties) -> Result<bool> {
    let bad = |problem: String| Err(Error::Input { what: "pipeline cache".into(), problem });
    if data.len() < HEADER_BYTES {
        return bad(format!("{} bytes: shorter than the {HEADER_BYTES}-byte pipeline-cache header", data.len()));
    }
    let word = |at: usize| u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]);
    let (length, version) = (word(0), word(4));
    if (length as usize) < HEADER_BYTES || length as usize > data.len() {
        return bad(format!("its header claims {length} bytes of {} present", data.len()));
    }
    if version != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
        return bad(format!("header version {version}; Vulkan's is 1"));
    }
    Ok(word(8) == properties.vendor_id
        && word(12) == properties.device_id
        && data[16..HEADER_BYTES] == properties.pipeline_cache_uuid)
}
