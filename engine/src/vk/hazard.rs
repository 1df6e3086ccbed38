//! Barrier bookkeeping for one recording: which buffers were written or read since the last
//! barrier, and in which stages. Before each command the recorder asks whether it conflicts
//! (read-after-write, write-after-write, write-after-read on the same buffer); if so it records
//! one global memory barrier from *every* pending access to *every* stage and access the
//! engine uses (compute, transfer, indirect), after which nothing is pending. The destination
//! must be that wide: a barrier into the transfer stage alone would leave earlier accesses
//! unordered against later dispatches (synchronization validation caught exactly that).
//!
//! Global barriers are what vendors recommend for compute chains: per-buffer barriers buy
//! nothing on current drivers and cost host time. Tracking is per whole buffer, so two commands
//! touching disjoint ranges of one buffer are still ordered — conservative, never wrong.

use std::collections::HashMap;

use ash::vk;

/// Every stage the engine records work in.
pub(crate) const ENGINE_STAGES: vk::PipelineStageFlags = vk::PipelineStageFlags::from_raw(
    vk::PipelineStageFlags::COMPUTE_SHADER.as_raw()
        | vk::PipelineStageFlags::TRANSFER.as_raw()
        | vk::PipelineStageFlags::DRAW_INDIRECT.as_raw(),
);

/// Every access the engine's commands make.
pub(crate) const ENGINE_ACCESSES: vk::AccessFlags = vk::AccessFlags::from_raw(
    vk::AccessFlags::SHADER_READ.as_raw()
        | vk::AccessFlags::SHADER_WRITE.as_raw()
        | vk::AccessFlags::TRANSFER_READ.as_raw()
        | vk::AccessFlags::TRANSFER_WRITE.as_raw()
        | vk::AccessFlags::INDIRECT_COMMAND_READ.as_raw(),
);

/// One buffer access by a command about to be recorded.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BufferAccess {
    pub buffer: vk::Buffer,
    pub write: bool,
    pub stage: vk::PipelineStageFlags,
    pub access: vk::AccessFlags,
}

/// The barrier to record before the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct GlobalBarrier {
    pub src_stage: vk::PipelineStageFlags,
    pub dst_stage: vk::PipelineStageFlags,
    pub src_access: vk::AccessFlags,
    pub dst_access: vk::AccessFlags,
}

#[derive(Debug, Default)]
pub(crate) struct Hazards {
    writes: HashMap<vk::Buffer, (vk::PipelineStageFlags, vk::AccessFlags)>,
    reads: HashMap<vk::Buffer, vk::PipelineStageFlags>,
}

impl Hazards {
    /// Registers `accesses` and returns the barrier needed before them, if any.
    pub fn access(&mut self, accesses: &[BufferAccess]) -> Option<GlobalBarrier> {
        let conflict = accesses
            .iter()
            .any(|a| self.writes.contains_key(&a.buffer) || (a.write && self.reads.contains_key(&a.buffer)));
        let barrier = conflict.then(|| {
            let mut barrier = self.flush_all();
            barrier.dst_stage = ENGINE_STAGES;
            barrier.dst_access = ENGINE_ACCESSES;
            barrier
        });
        for a in accesses {
            if a.write {
                let entry =
                    self.writes.entry(a.buffer).or_insert((vk::PipelineStageFlags::empty(), vk::AccessFlags::empty()));
                entry.0 |= a.stage;
                entry.1 |= write_bits(a.access);
            } else {
                *self.reads.entry(a.buffer).or_insert(vk::PipelineStageFlags::empty()) |= a.stage;
            }
        }
        barrier
    }

    /// The barrier that makes every pending write visible to `dst_stage`/`dst_access`
    /// (e.g. the host after the fence), or `None` when nothing was written.
    pub fn finish(&mut self, dst_stage: vk::PipelineStageFlags, dst_access: vk::AccessFlags) -> Option<GlobalBarrier> {
        if self.writes.is_empty() {
            self.reads.clear();
            return None;
        }
        let mut barrier = self.flush_all();
        barrier.dst_stage = dst_stage;
        barrier.dst_access = dst_access;
        Some(barrier)
    }

    fn flush_all(&mut self) -> GlobalBarrier {
        let mut src_stage = vk::PipelineStageFlags::empty();
        let mut src_access = vk::AccessFlags::empty();
        for (stage, access) in self.writes.values() {
            src_stage |= *stage;
            src_access |= *access;
        }
        for stage in self.reads.values() {
            src_stage |= *stage;
        }
        self.writes.clear();
        self.reads.clear();
        GlobalBarrier {
            src_stage,
            dst_stage: vk::PipelineStageFlags::empty(),
            src_access,
            dst_access: vk::AccessFlags::empty(),
        }
    }
}

fn write_bits(access: vk::AccessFlags) -> vk::AccessFlags {
    access & (vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE | vk::AccessFlags::HOST_WRITE)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ash::vk::Handle;

    fn compute(buffer: u64, write: bool) -> BufferAccess {
        BufferAccess {
            buffer: vk::Buffer::from_raw(buffer),
            write,
            stage: vk::PipelineStageFlags::COMPUTE_SHADER,
            access: if write { vk::AccessFlags::SHADER_WRITE } else { vk::AccessFlags::SHADER_READ },
        }
    }

    #[test]
    fn read_after_write_needs_a_barrier_and_reads_do_not() {
        let mut h = Hazards::default();
        assert_eq!(h.access(&[compute(1, false), compute(2, true)]), None);
        assert_eq!(h.access(&[compute(1, false), compute(3, true)]), None, "two reads of 1, distinct writes");
        let b = h.access(&[compute(2, false)]).expect("read of 2 after its write");
        assert!(b.src_access.contains(vk::AccessFlags::SHADER_WRITE));
        assert!(b.dst_access.contains(vk::AccessFlags::SHADER_READ));
        assert_eq!(h.access(&[compute(3, false)]), None, "the global barrier covered 3's write too");
    }

    #[test]
    fn write_after_read_and_write_after_write_need_barriers() {
        let mut h = Hazards::default();
        assert_eq!(h.access(&[compute(1, false)]), None);
        assert!(h.access(&[compute(1, true)]).is_some(), "WAR");
        assert!(h.access(&[compute(1, true)]).is_some(), "WAW");
    }

    #[test]
    fn a_barrier_into_transfer_still_orders_later_dispatches() {
        let mut h = Hazards::default();
        h.access(&[compute(1, false), compute(2, true)]);
        let transfer_read = BufferAccess {
            buffer: vk::Buffer::from_raw(2),
            write: false,
            stage: vk::PipelineStageFlags::TRANSFER,
            access: vk::AccessFlags::TRANSFER_READ,
        };
        let b = h.access(&[transfer_read]).expect("transfer read after compute write");
        assert!(
            b.dst_stage.contains(vk::PipelineStageFlags::COMPUTE_SHADER),
            "later dispatches must be in the barrier's scope"
        );
        assert_eq!(h.access(&[compute(1, true)]), None, "1's read is ordered by the barrier");
    }

    #[test]
    fn finish_flushes_pending_writes_only() {
        let mut h = Hazards::default();
        h.access(&[compute(1, false)]);
        assert_eq!(h.finish(vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ), None);
        h.access(&[compute(1, true)]);
        let b = h.finish(vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ).expect("pending write");
        assert_eq!(b.dst_stage, vk::PipelineStageFlags::HOST);
    }
}
