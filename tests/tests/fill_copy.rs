//! Fill, copy and indirect dispatch arguments against their CPU references, at the edge sizes
//! of DESIGN §9: 0, 1, 255, 256, 257, 10^6 and one past 65,535 workgroups.

use engine::kernels::copy::{copy_cpu, Copy};
use engine::kernels::dispatch_args::{dispatch_args_cpu, DispatchArgs};
use engine::kernels::fill::{fill_cpu, Fill};
use engine::kernels::GpuCount;
use engine::recorder::MAX_GROUPS_PER_ROW;
use engine::{Buffer, MemoryKind};
use texavatars_tests::{gpu, Rng};

/// One element per invocation, 256 per workgroup: this is one workgroup past the row limit.
const PAST_ROW_LIMIT: usize = MAX_GROUPS_PER_ROW as usize * 256 + 1;
const SIZES: [usize; 7] = [0, 1, 255, 256, 257, 1_000_000, PAST_ROW_LIMIT];

#[test]
fn fill_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let fill = Fill::new(&gpu).unwrap();
    for n in SIZES {
        // Offsets and guard words on both sides catch writes outside [offset, offset + n).
        let offset = 3;
        let len = n + 7;
        let mut rng = Rng::new(n as u64);
        let initial = rng.words(len);
        let buffer = Buffer::from_slice(&gpu, &initial, MemoryKind::DeviceLocal, "fill target").unwrap();
        let mut rec = gpu.recorder().unwrap();
        fill.record(&mut rec, &buffer, offset, n, 0xA5A5_0001);
        let readback = rec.download(&buffer).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        let mut expected = initial.clone();
        fill_cpu(&mut expected, offset, n, 0xA5A5_0001);
        assert!(readback.read() == expected, "fill of {n} differs from the CPU reference");
    }
}

#[test]
fn copy_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let copy = Copy::new(&gpu).unwrap();
    for n in SIZES {
        let (src_offset, dst_offset) = (5, 2);
        let mut rng = Rng::new(0xC0FF ^ n as u64);
        let src_data = rng.words(n + 9);
        let dst_data = rng.words(n + 4);
        let src = Buffer::from_slice(&gpu, &src_data, MemoryKind::DeviceLocal, "copy src").unwrap();
        let dst = Buffer::from_slice(&gpu, &dst_data, MemoryKind::DeviceLocal, "copy dst").unwrap();
        let mut rec = gpu.recorder().unwrap();
        copy.record(&mut rec, &src, src_offset, &dst, dst_offset, n);
        let readback = rec.download(&dst).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        let mut expected = dst_data.clone();
        copy_cpu(&src_data, src_offset, &mut expected, dst_offset, n);
        assert!(readback.read() == expected, "copy of {n} differs from the CPU reference");
    }
}

#[test]
fn indirect_fill_reads_its_count_from_the_gpu() {
    let gpu = gpu();
    let fill = Fill::new(&gpu).unwrap();
    let capacity = 100_000;
    // Counts below, at and above the capacity (clamped), and zero.
    for count in [0u32, 1, 257, 99_999, 100_000, 5_000_000] {
        let buffer = Buffer::from_slice(&gpu, &vec![1u32; capacity + 1], MemoryKind::DeviceLocal, "target").unwrap();
        let count_buffer = Buffer::from_slice(&gpu, &[count], MemoryKind::DeviceLocal, "count").unwrap();
        let mut rec = gpu.recorder().unwrap();
        fill.record_indirect(&mut rec, &buffer, 0, GpuCount::new(count_buffer.whole(), capacity), 9);
        let readback = rec.download(&buffer).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        let mut expected = vec![1u32; capacity + 1];
        fill_cpu(&mut expected, 0, (count as usize).min(capacity), 9);
        assert!(readback.read() == expected, "indirect fill with count {count}");
    }
}

#[test]
fn dispatch_args_match_the_cpu_reference_and_drive_an_indirect_dispatch() {
    let gpu = gpu();
    let args_kernel = DispatchArgs::new(&gpu).unwrap();
    // The raw indirect-count fill kernel, dispatched with the GPU-computed grid.
    let indirect_fill = engine::Kernel::new(&gpu, &engine::kernels::fill::FILL_INDIRECT).unwrap();
    let capacity = PAST_ROW_LIMIT + 1000;
    for count in [0u32, 1, 256, 257, PAST_ROW_LIMIT as u32, u32::MAX] {
        let count_buffer = Buffer::from_slice(&gpu, &[count], MemoryKind::DeviceLocal, "count").unwrap();
        let args = Buffer::<u32>::new(&gpu, 3, MemoryKind::DeviceLocal, "args").unwrap();
        let target = Buffer::from_slice(&gpu, &vec![0u32; capacity], MemoryKind::DeviceLocal, "target").unwrap();
        let mut rec = gpu.recorder().unwrap();
        args_kernel.record(&mut rec, GpuCount::new(count_buffer.whole(), capacity), 256, args.whole());
        // The fill kernel bounds itself by the same count, so the padded last row is harmless.
        let params = engine::kernels::fill::FillParams { n: capacity as u32, offset: 0, value: 4 };
        rec.dispatch_indirect(
            &indirect_fill,
            &[engine::bind("Dst", &target), engine::bind("Count", &count_buffer)],
            &params,
            args.whole(),
        );
        let args_back = rec.download(&args).unwrap();
        let target_back = rec.download(&target).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        let expected_args = dispatch_args_cpu(count, capacity as u32, 256);
        assert_eq!(args_back.read(), expected_args, "arguments for count {count}");
        let filled = (count as usize).min(capacity);
        let values = target_back.read();
        assert!(
            values[..filled].iter().all(|&v| v == 4) && values[filled..].iter().all(|&v| v == 0),
            "indirect fill of {filled}"
        );
    }
}
