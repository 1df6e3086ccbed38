//! Injected GPU faults in one process (`engine::fault`), validation on: the guard of each test
//! context fails the test on any validation message, leaked objects reported at device
//! destruction included. An injected allocation failure is the allocator's out-of-memory and
//! leaves the context usable; an injected device loss at a submission or a fence wait, and a
//! fence wait that times out, leave the context lost (every later call fails the same way) until
//! it is dropped, which destroys everything; a new context then computes correctly.

use engine::ash::vk;
use engine::kernels::fill::Fill;
use engine::{Buffer, Context, ContextOptions, Error, FaultPlan, MemoryKind};
use texavatars_tests::{gpu, gpu_with, test_options, Gpu};

/// Drops `gpu` (its guard fails on any validation message, leaked objects included) and checks
/// that the device was really destroyed: a lost context must not keep itself alive.
fn close(gpu: Gpu) {
    let log = gpu.validation_log();
    drop(gpu);
    assert!(log.context_destroyed(), "the context outlived its last handle (its submissions leaked)");
}

const N: usize = 1000;

fn faulty(plan: &str) -> Gpu {
    gpu_with(ContextOptions { fault: FaultPlan::parse(plan).unwrap(), ..test_options() })
}

/// Fills a fresh buffer with 7s on the GPU and reads it back.
fn fill_sevens(ctx: &Context) -> engine::Result<Vec<u32>> {
    let fill = Fill::new(ctx)?;
    let buffer = Buffer::<u32>::new(ctx, N, MemoryKind::DeviceLocal, "fault target")?;
    let mut rec = ctx.recorder()?;
    fill.record(&mut rec, &buffer, 0, N, 7);
    let readback = rec.download(&buffer)?;
    ctx.submit(rec)?.wait()?;
    Ok(readback.read())
}

fn assert_lost(e: &Error, call: &str) {
    assert!(e.is_device_lost() && e.to_string().contains(call), "want a device loss at {call}, got: {e}");
}

/// A lost context: every later submission, wait and `wait_idle` is a device loss too.
fn assert_stays_lost(ctx: &Context) {
    assert_lost(&fill_sevens(ctx).unwrap_err(), "vk");
    assert_lost(&ctx.wait_idle().unwrap_err(), "vkQueueWaitIdle");
}

#[test]
fn an_injected_allocation_failure_is_out_of_memory_and_the_context_goes_on() {
    let gpu = faulty("alloc=2");
    let first = Buffer::<u32>::new(&gpu, N, MemoryKind::DeviceLocal, "first").unwrap();
    let e = Buffer::<u32>::new(&gpu, N, MemoryKind::DeviceLocal, "second").unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::Allocation { .. }) && text.contains("\"second\"") && text.contains("memory"), "{text}");
    drop(first);
    assert_eq!(fill_sevens(&gpu).unwrap(), vec![7; N], "an allocation failure does not lose the device");
    close(gpu);
}

#[test]
fn an_injected_submission_loss_sticks_and_destroys_cleanly() {
    // Submission 1 is the noise fill of the first device-local buffer (the test options fill
    // every new buffer with noise), before any kernel ran.
    let gpu = faulty("submit=1");
    assert_lost(&fill_sevens(&gpu).unwrap_err(), "vkQueueSubmit");
    assert_stays_lost(&gpu);
    assert_eq!(gpu.in_flight_count(), 0, "the failed submission is not in flight");
    close(gpu);
}

#[test]
fn an_injected_loss_at_a_wait_sticks_and_leaks_nothing() {
    // Wait 1 is the noise fill of the target, wait 2 the fill itself: both leave the submission
    // waited on in flight, which destruction must still retire.
    for at in 1..=2 {
        let gpu = faulty(&format!("wait={at}"));
        let Err(e) = fill_sevens(&gpu) else { panic!("wait={at} injected nothing") };
        assert_lost(&e, "vkWaitForFences(submission");
        assert_eq!(gpu.in_flight_count(), 1, "the submission waited on is still in flight (it must not leak)");
        assert_stays_lost(&gpu);
        close(gpu);
    }
}

#[test]
fn a_timed_out_fence_wait_names_the_wait_and_counts_as_a_hung_gpu() {
    let options = ContextOptions {
        fault: FaultPlan::parse("timeout=1").unwrap(),
        fence_timeout: Some(std::time::Duration::from_secs(42)),
        ..test_options()
    };
    let gpu = gpu_with(options);
    let e = fill_sevens(&gpu).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::Vk { result: vk::Result::TIMEOUT, .. }), "{text}");
    assert!(text.contains("vkWaitForFences(submission 0)") && text.contains("within 42s"), "{text}");
    assert_stays_lost(&gpu);
    close(gpu);
}

#[test]
fn a_new_context_after_a_lost_one_computes_correctly() {
    for plan in ["submit=2", "wait=2", "timeout=2"] {
        let lost = faulty(plan);
        assert!(fill_sevens(&lost).is_err(), "{plan}");
        close(lost);
        let fresh = gpu();
        assert_eq!(fill_sevens(&fresh).unwrap(), vec![7; N], "after {plan}");
        close(fresh);
    }
}

#[test]
fn a_fence_that_does_not_signal_in_time_is_a_typed_timeout_not_a_hang() {
    // A real timeout, not an injected one: a fence timeout of 1 ns on a fill of 2^24 words,
    // which no device finishes between the submission and the wait.
    let options = ContextOptions { fence_timeout: Some(std::time::Duration::from_nanos(1)), ..test_options() };
    let gpu = gpu_with(ContextOptions { noise_fill: false, ..options });
    let fill = Fill::new(&gpu).unwrap();
    let n = 1 << 24;
    let buffer = Buffer::<u32>::new(&gpu, n, MemoryKind::DeviceLocal, "slow target").unwrap();
    let mut rec = gpu.recorder().unwrap();
    fill.record(&mut rec, &buffer, 0, n, 7);
    let e = gpu.submit(rec).unwrap().wait().unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::Vk { result: vk::Result::TIMEOUT, .. }), "{text}");
    assert!(text.contains("vkWaitForFences(submission 0): no signal within 1ns"), "{text}");
    assert_stays_lost(&gpu);
    drop((fill, buffer));
    close(gpu);
}
