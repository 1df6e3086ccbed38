//! Fault injection (a test hook) and the fence-wait timeout.
//!
//! A [`FaultPlan`] makes one context fail as a real device would, so tests can show that every
//! front end survives a GPU failure: the N-th buffer allocation of the context fails as the
//! allocator reports an exhausted heap, the N-th queue submission or fence wait returns
//! `VK_ERROR_DEVICE_LOST`, or the N-th fence wait times out. Counts are per context, from 1, in
//! the order the calls are made: allocations in `Buffer` creation; submissions in
//! `Context::submit` and the presenter's frame submission; waits in `Submission::wait` (counted
//! whether or not the submission already retired, so the count does not depend on GPU timing)
//! and the presenter's frame waits.
//!
//! Set by `TEXAVATARS_FAULT` ([`FAULT_ENV`], read by `ContextOptions::from_env`), e.g.
//! `submit=12` or `alloc=3,timeout=2`: comma-separated `alloc=N`, `submit=N`, `wait=N`,
//! `timeout=N` with N ≥ 1; anything else is an [`Error::Input`] naming the variable. An empty
//! or unset variable injects nothing.
//!
//! After an injected (or real) device loss, and after a fence wait timed out (a hung GPU), the
//! context behaves as lost: every later submission, fence wait, retirement poll and
//! `wait_idle` returns `VK_ERROR_DEVICE_LOST`, as a real lost device does. Destruction still
//! waits for the real queue and destroys every object, so the validation layer sees no leak.
//!
//! Fence waits are bounded ([`DEFAULT_FENCE_TIMEOUT`], or `TEXAVATARS_FENCE_TIMEOUT` seconds,
//! [`FENCE_TIMEOUT_ENV`]): a fence that never signals is reported as `VK_TIMEOUT` naming the
//! wait, instead of hanging the process.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use ash::vk;

use crate::error::{Error, Result};

/// Environment variable holding a [`FaultPlan`] (module docs).
pub const FAULT_ENV: &str = "TEXAVATARS_FAULT";

/// Environment variable overriding the fence-wait timeout, in whole seconds (≥ 1).
pub const FENCE_TIMEOUT_ENV: &str = "TEXAVATARS_FENCE_TIMEOUT";

/// How long a fence wait may take before the GPU counts as hung. Generous: one submission of
/// the trainer on a CPU driver (lavapipe) takes seconds, and a real driver resets a hung GPU
/// (and reports the device lost) well within this.
pub const DEFAULT_FENCE_TIMEOUT: Duration = Duration::from_secs(300);

/// Which calls of a context fail (module docs). `None` injects nothing there.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultPlan {
    /// The N-th buffer allocation fails as out of device memory.
    pub alloc: Option<u64>,
    /// The N-th queue submission returns `VK_ERROR_DEVICE_LOST`.
    pub submit: Option<u64>,
    /// The N-th fence wait returns `VK_ERROR_DEVICE_LOST`.
    pub wait: Option<u64>,
    /// The N-th fence wait times out.
    pub timeout: Option<u64>,
}

impl FaultPlan {
    /// Parses `alloc=N,submit=N,wait=N,timeout=N` (any subset, any order); errors name
    /// [`FAULT_ENV`] and the bad part.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = |problem: String| Error::Input { what: FAULT_ENV.into(), problem };
        let mut plan = Self::default();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("\"{part}\" is not KIND=N (KIND: alloc, submit, wait, timeout)")))?;
            let n: u64 = value
                .trim()
                .parse()
                .ok()
                .filter(|&n| n >= 1)
                .ok_or_else(|| bad(format!("\"{part}\": N must be a whole number ≥ 1")))?;
            let slot = match key.trim() {
                "alloc" => &mut plan.alloc,
                "submit" => &mut plan.submit,
                "wait" => &mut plan.wait,
                "timeout" => &mut plan.timeout,
                other => return Err(bad(format!("unknown fault \"{other}\" (known: alloc, submit, wait, timeout)"))),
            };
            if slot.replace(n).is_some() {
                return Err(bad(format!("\"{}\" is given twice", key.trim())));
            }
        }
        Ok(plan)
    }

    /// The plan in [`FAULT_ENV`] (empty when unset).
    pub fn from_env() -> Result<Self> {
        match std::env::var(FAULT_ENV) {
            Ok(text) => Self::parse(&text),
            Err(std::env::VarError::NotPresent) => Ok(Self::default()),
            Err(std::env::VarError::NotUnicode(_)) => {
                Err(Error::Input { what: FAULT_ENV.into(), problem: "is not UTF-8".into() })
            }
        }
    }

    /// True when nothing is injected.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// The fence timeout in [`FENCE_TIMEOUT_ENV`] (`None` when unset).
pub fn fence_timeout_from_env() -> Result<Option<Duration>> {
    let Ok(text) = std::env::var(FENCE_TIMEOUT_ENV) else { return Ok(None) };
    match text.trim().parse::<u64>() {
        Ok(s) if s >= 1 => Ok(Some(Duration::from_secs(s))),
        _ => Err(Error::Input {
            what: FENCE_TIMEOUT_ENV.into(),
            problem: format!("\"{text}\" is not a whole number of seconds ≥ 1"),
        }),
    }
}

/// A context's fault counters and lost state.
#[derive(Debug)]
pub(crate) struct Faults {
    plan: FaultPlan,
    timeout: Duration,
    allocs: AtomicU64,
    submits: AtomicU64,
    waits: AtomicU64,
    lost: AtomicBool,
}

/// True when `counter`, counted up once now, reaches `at`.
fn fires(counter: &AtomicU64, at: Option<u64>) -> bool {
    let n = counter.fetch_add(1, Ordering::Relaxed) + 1;
    at == Some(n)
}

impl Faults {
    pub fn new(plan: FaultPlan, timeout: Option<Duration>) -> Self {
        Self {
            plan,
            timeout: timeout.unwrap_or(DEFAULT_FENCE_TIMEOUT),
            allocs: AtomicU64::new(0),
            submits: AtomicU64::new(0),
            waits: AtomicU64::new(0),
            lost: AtomicBool::new(false),
        }
    }

    /// The fence-wait timeout in nanoseconds.
    pub fn timeout_ns(&self) -> u64 {
        u64::try_from(self.timeout.as_nanos()).unwrap_or(u64::MAX)
    }

    /// A timed-out wait on `what`, which from now on leaves the context lost.
    pub fn timed_out(&self, what: &str) -> Error {
        self.lost.store(true, Ordering::Relaxed);
        Error::vk(format!("{what}: no signal within {:?} (the GPU is hung)", self.timeout), vk::Result::TIMEOUT)
    }

    /// Records a result of a real call: a device loss makes the context lost.
    pub fn observe(&self, error: Error) -> Error {
        if error.is_device_lost() {
            self.lost.store(true, Ordering::Relaxed);
        }
        error
    }

    /// Whether the next allocation fails (counts it).
    pub fn alloc_fails(&self) -> bool {
        fires(&self.allocs, self.plan.alloc)
    }

    /// `Err(device lost)` when the context is lost.
    pub fn check_lost(&self, what: &str) -> Result<()> {
        if self.lost.load(Ordering::Relaxed) {
            return Err(Error::vk(what, vk::Result::ERROR_DEVICE_LOST));
        }
        Ok(())
    }

    /// Before a queue submission `what`: counts it; fails when lost or injected.
    pub fn before_submit(&self, what: &str) -> Result<()> {
        let injected = fires(&self.submits, self.plan.submit);
        self.check_lost(what)?;
        if injected {
            self.lost.store(true, Ordering::Relaxed);
            return Err(Error::vk(what, vk::Result::ERROR_DEVICE_LOST));
        }
        Ok(())
    }

    /// Before a fence wait `what`: counts it; fails when lost, or with the injected loss or
    /// timeout.
    pub fn before_wait(&self, what: &str) -> Result<()> {
        let n = self.waits.fetch_add(1, Ordering::Relaxed) + 1;
        self.check_lost(what)?;
        if self.plan.timeout == Some(n) {
            return Err(self.timed_out(what));
        }
        if self.plan.wait == Some(n) {
            self.lost.store(true, Ordering::Relaxed);
            return Err(Error::vk(what, vk::Result::ERROR_DEVICE_LOST));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_parse_and_bad_ones_name_the_variable() {
        assert_eq!(FaultPlan::parse("").unwrap(), FaultPlan::default());
        assert!(FaultPlan::parse(" ").unwrap().is_empty());
        let plan = FaultPlan::parse("alloc=3, submit=12,wait=1,timeout=7").unwrap();
        assert_eq!(plan, FaultPlan { alloc: Some(3), submit: Some(12), wait: Some(1), timeout: Some(7) });
        for (bad, says) in [
            ("submit", "not KIND=N"),
            ("submit=0", "≥ 1"),
            ("submit=-1", "≥ 1"),
            ("submit=x", "≥ 1"),
            ("oom=3", "unknown fault \"oom\""),
            ("wait=1,wait=2", "given twice"),
        ] {
            let e = FaultPlan::parse(bad).unwrap_err();
            let text = e.to_string();
            assert!(
                matches!(e, Error::Input { .. }) && text.contains(FAULT_ENV) && text.contains(says),
                "{bad}: {text}"
            );
        }
    }

    #[test]
    fn the_nth_call_fails_and_a_loss_sticks() {
        let faults = Faults::new(FaultPlan::parse("submit=2,alloc=2").unwrap(), None);
        assert!(!faults.alloc_fails() && faults.alloc_fails() && !faults.alloc_fails());
        faults.before_submit("s1").unwrap();
        assert!(faults.before_submit("s2").unwrap_err().is_device_lost());
        assert!(faults.before_submit("s3").unwrap_err().is_device_lost(), "lost stays lost");
        assert!(faults.before_wait("w1").unwrap_err().is_device_lost());

        let faults = Faults::new(FaultPlan::parse("timeout=2").unwrap(), Some(Duration::from_secs(9)));
        faults.before_wait("w1").unwrap();
        let e = faults.before_wait("vkWaitForFences(submission 1)").unwrap_err();
        assert!(matches!(e, Error::Vk { result: vk::Result::TIMEOUT, .. }), "{e}");
        assert!(e.to_string().contains("submission 1") && e.to_string().contains("within 9s"), "{e}");
        assert!(faults.before_submit("after").unwrap_err().is_device_lost(), "a hung GPU counts as lost");
        assert_eq!(faults.timeout_ns(), 9_000_000_000);
    }
}
