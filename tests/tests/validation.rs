//! The validation layer is on and a message fails the test: these canaries prove it by
//! misusing Vulkan on purpose and checking the layer noticed.

use engine::ash::vk;
use engine::kernels::copy::Copy;
use engine::kernels::fill::Fill;
use engine::{Buffer, MemoryKind, Recorder, ValidationMessage};
use texavatars_tests::{alloc, gpu, record_and_read, Gpu};

/// Asserts that one of the layer's `messages` is `reported`; `missed` says what was not.
fn assert_reported(messages: Vec<ValidationMessage>, reported: impl Fn(&ValidationMessage) -> bool, missed: &str) {
    assert!(messages.iter().any(reported), "{missed}: {messages:?}");
}

#[test]
fn a_deliberate_misuse_is_reported() {
    let gpu = gpu();
    let info = vk::BufferCreateInfo::default().size(0).usage(vk::BufferUsageFlags::STORAGE_BUFFER);
    // SAFETY: deliberately invalid (size 0) to provoke the layer; the result is destroyed if made.
    let result = unsafe { gpu.raw_device().create_buffer(&info, None) };
    if let Ok(buffer) = result {
        // SAFETY: the buffer is unused.
        unsafe { gpu.raw_device().destroy_buffer(buffer, None) };
    }
    assert_reported(
        gpu.take_messages(),
        |m| m.severity == "ERROR" && m.id.contains("VkBufferCreateInfo-size"),
        "the layer did not report a zero-size buffer",
    );
}

/// A fill of `a` with 7 and its copy into `b` (1024 words each): a read after a write.
struct FillThenCopy {
    fill: Fill,
    copy: Copy,
    a: Buffer<u32>,
    b: Buffer<u32>,
}

impl FillThenCopy {
    fn new(gpu: &Gpu) -> Self {
        let (fill, copy) = (Fill::new(gpu).unwrap(), Copy::new(gpu).unwrap());
        Self { fill, copy, a: alloc(gpu, 1024, "a"), b: alloc(gpu, 1024, "b") }
    }

    fn record(&self, rec: &mut Recorder) {
        self.fill.record(rec, &self.a, 0, 1024, 7);
        self.copy.record(rec, &self.a, 0, &self.b, 0, 1024);
    }
}

#[test]
fn a_missing_barrier_is_reported_by_synchronization_validation() {
    let gpu = gpu();
    let chain = FillThenCopy::new(&gpu);
    gpu.run(|rec| {
        rec.set_auto_barriers(false);
        chain.record(rec);
    })
    .unwrap();
    assert_reported(
        gpu.take_messages(),
        |m| m.id.contains("SYNC-HAZARD-READ-AFTER-WRITE") || m.id.contains("SYNC-HAZARD-READ_AFTER_WRITE"),
        "synchronization validation did not see the read-after-write hazard",
    );
}

#[test]
fn the_same_chain_with_automatic_barriers_is_clean() {
    let gpu = gpu();
    let chain = FillThenCopy::new(&gpu);
    let [values] = record_and_read(&gpu, [&chain.a], |rec| {
        chain.record(rec);
        chain.copy.record(rec, &chain.b, 0, &chain.a, 0, 1024);
    });
    let bad: Vec<_> = values.iter().enumerate().filter(|(_, &v)| v != 7).take(10).collect();
    assert!(bad.is_empty(), "{bad:?}");
    // The guard's drop asserts no messages.
}

/// GPU-assisted validation (which lavapipe supports) instruments shaders; an out-of-bounds
/// write must then be reported. The kernel suites run under it too (`TEXAVATARS_GPU_AV=1`).
#[test]
fn gpu_assisted_validation_catches_an_out_of_bounds_write() {
    let options = engine::ContextOptions { gpu_assisted_validation: true, ..texavatars_tests::test_options() };
    let ctx = engine::Context::new(options).unwrap();
    let log = ctx.validation_log();
    let kernel = engine::Kernel::new(&ctx, &engine::kernels::fill::FILL).unwrap();
    let small = Buffer::<u32>::new(&ctx, 16, MemoryKind::DeviceLocal, "small").unwrap();
    let mut rec = ctx.recorder().unwrap();
    // Deliberately past the 16 bound words (the Fill wrapper would refuse this), but within
    // the allocator's memory block, so the stray write harms nothing.
    let params = engine::kernels::fill::FillParams { n: 1, offset: 64, value: 1 };
    rec.dispatch(&kernel, &[engine::bind("Dst", &small)], &params, 1);
    ctx.submit(rec).unwrap().wait().unwrap();
    assert_reported(
        log.take(),
        |m| m.text.contains("out of bounds"),
        "GPU-assisted validation did not report an out-of-bounds write",
    );
}
