//! Submissions in flight: each holds its frame (command buffer, fence, pools) and strong
//! references to every resource its commands use, so dropping a buffer while the GPU still reads
//! it only drops a handle; the buffer is destroyed when the fence is seen signalled.
//!
//! Retirement happens on [`Submission::wait`], on every new submission (non-blocking poll) and
//! on `Context::wait_idle`. Timestamps are read then and handed to the profiler.

use std::any::Any;
use std::sync::{Arc, Mutex};

use ash::vk;

use crate::context::Shared;
use crate::error::{Error, Result, VkContext};
use crate::profile::TimedScope;
use crate::vk::frame::{Frame, QUERIES_PER_POOL};

/// Anything a submission must keep alive until its fence signals.
pub(crate) type KeepAlive = Arc<dyn Any + Send + Sync>;

/// A labelled timestamp pair written by a recorder.
#[derive(Debug, Clone)]
pub(crate) struct PendingScope {
    pub label: Arc<str>,
    pub begin_query: u32,
    pub end_query: u32,
    pub depth: u32,
}

pub(crate) type ResultSlot = Arc<Mutex<Option<Result<Vec<TimedScope>, String>>>>;

pub(crate) struct InFlight {
    pub id: u64,
    pub frame: Frame,
    pub keep: Vec<KeepAlive>,
    pub scopes: Vec<PendingScope>,
    pub queries_used: u32,
    pub result: ResultSlot,
}

#[derive(Default)]
pub(crate) struct InFlightList {
    list: Mutex<Vec<InFlight>>,
    next_id: std::sync::atomic::AtomicU64,
}

impl InFlightList {
    pub fn next_id(&self) -> u64 {
        self.next_id.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    }

    pub fn len(&self) -> usize {
        self.list.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    pub fn push(&self, item: InFlight) {
        self.list.lock().unwrap_or_else(|e| e.into_inner()).push(item);
    }

    /// Blocks until submission `id` has finished (no-op if already retired).
    /// Bounded by the context's fence timeout; fails as the device does once it is lost
    /// (`crate::fault`).
    pub fn wait(&self, shared: &Shared, id: u64) -> Result<()> {
        let what = || format!("vkWaitForFences(submission {id})");
        shared.faults.before_wait(&what())?;
        // The lock is held while waiting so no other thread can retire and recycle the fence.
        let list = self.list.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(item) = list.iter().find(|i| i.id == id) {
            // SAFETY: the fence belongs to this device and stays alive while the list is locked.
            match unsafe { shared.device.wait_for_fences(&[item.frame.fence], true, shared.faults.timeout_ns()) } {
                Ok(()) => {}
                Err(vk::Result::TIMEOUT) => return Err(shared.faults.timed_out(&what())),
                Err(e) => return Err(shared.faults.observe(Error::vk(what(), e))),
            }
        }
        drop(list);
        self.retire_completed(shared)
    }

    /// Retires every submission, signalled or not: only once the queue is idle or the device
    /// lost (`Shared::shut_down`), so that a lost context still frees what its submissions
    /// keep alive.
    pub fn retire_all(&self, shared: &Shared) {
        let all = std::mem::take(&mut *self.list.lock().unwrap_or_else(|e| e.into_inner()));
        for item in all {
            retire_now(shared, item);
        }
    }

    /// Retires every submission whose fence has signalled.
    pub fn retire_completed(&self, shared: &Shared) -> Result<()> {
        shared.faults.check_lost("vkGetFenceStatus")?;
        let done: Vec<InFlight> = {
            let mut list = self.list.lock().unwrap_or_else(|e| e.into_inner());
            let mut done = Vec::new();
            let mut i = 0;
            while i < list.len() {
                // SAFETY: the fence belongs to this device.
                let signalled = unsafe { shared.device.get_fence_status(list[i].frame.fence) };
                match signalled {
                    Ok(true) => done.push(list.swap_remove(i)),
                    Ok(false) => i += 1,
                    Err(e) => return Err(shared.faults.observe(Error::vk("vkGetFenceStatus", e))),
                }
            }
            done
        };
        // Resources are dropped outside the lock: a dropped buffer frees through the allocator.
        for item in done {
            retire_now(shared, item);
        }
        Ok(())
    }
}

pub(crate) fn retire_now(shared: &Shared, item: InFlight) {
    // A lost device's queries may never have been written.
    let timings = match shared.faults.check_lost("vkGetQueryPoolResults") {
        Ok(()) => read_timestamps(shared, &item.frame, item.queries_used, &item.scopes),
        Err(e) => Err(e),
    };
    if let Ok(scopes) = &timings {
        if !scopes.is_empty() {
            shared.profiler.lock().unwrap_or_else(|e| e.into_inner()).record_submission(scopes);
        }
    }
    *item.result.lock().unwrap_or_else(|e| e.into_inner()) = Some(timings.map_err(|e| e.to_string()));
    drop(item.keep);
    shared.frames.release(shared, item.frame);
}

fn read_timestamps(shared: &Shared, frame: &Frame, used: u32, scopes: &[PendingScope]) -> Result<Vec<TimedScope>> {
    if scopes.is_empty() {
        return Ok(Vec::new());
    }
    let mut ticks = vec![0u64; used as usize];
    for (pool_index, chunk) in ticks.chunks_mut(QUERIES_PER_POOL as usize).enumerate() {
        // SAFETY: the fence signalled, so every query in [0, chunk.len()) of this pool was written
        // in this submission after being reset.
        unsafe {
            shared.device.get_query_pool_results(
                frame.query_pools[pool_index],
                0,
                chunk,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .vk_context(|| "vkGetQueryPoolResults".into())?;
    }
    let bits = shared.caps.timestamp_valid_bits;
    let mask = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
    let period = shared.caps.timestamp_period_ns;
    Ok(scopes
        .iter()
        .map(|s| {
            let begin = ticks[s.begin_query as usize] & mask;
            let end = ticks[s.end_query as usize] & mask;
            // A wrapped counter gives end < begin; the modular difference is still right.
            let elapsed = end.wrapping_sub(begin) & mask;
            let start_ns = begin as f64 * period;
            TimedScope {
                label: Arc::clone(&s.label),
                start_ns,
                end_ns: start_ns + elapsed as f64 * period,
                depth: s.depth,
            }
        })
        .collect())
}

/// A submitted recording. Dropping it without waiting is fine: its resources stay alive until
/// the GPU is done.
#[must_use = "wait() to read results; dropping is safe but returns no timings"]
pub struct Submission {
    pub(crate) shared: Arc<Shared>,
    pub(crate) id: u64,
    pub(crate) result: ResultSlot,
}

impl std::fmt::Debug for Submission {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Submission").field("id", &self.id).finish_non_exhaustive()
    }
}

impl Submission {
    pub(crate) fn new(shared: Arc<Shared>, id: u64) -> (Self, ResultSlot) {
        let result: ResultSlot = Arc::default();
        (Self { shared, id, result: Arc::clone(&result) }, result)
    }

    /// Blocks until the GPU finished; returns the labelled timestamp scopes it measured.
    pub fn wait(self) -> Result<Vec<TimedScope>> {
        self.shared.in_flight.wait(&self.shared, self.id)?;
        let taken = self.result.lock().unwrap_or_else(|e| e.into_inner()).take();
        match taken {
            Some(Ok(scopes)) => Ok(scopes),
            Some(Err(message)) => {
                Err(Error::Vk { what: format!("reading timestamps: {message}"), result: vk::Result::ERROR_UNKNOWN })
            }
            None => {
                Err(Error::Vk { what: format!("submission {} vanished", self.id), result: vk::Result::ERROR_UNKNOWN })
            }
        }
    }

    /// True once the fence has signalled (does not block).
    pub fn is_done(&self) -> Result<bool> {
        self.shared.in_flight.retire_completed(&self.shared)?;
        Ok(self.result.lock().unwrap_or_else(|e| e.into_inner()).is_some())
    }
}
