//! The training targets, RGB8 packed into u32 words (what `kernels::model::rgb8` unpacks), held
//! one of two ways, chosen at start by [`TrainConfig::resident_targets_mib`] against the
//! packed size of all training views (`views × ⌈3·W·H/4⌉` words):
//!
//! - [`Targets::Resident`]: one device-local buffer per training view, uploaded once (decoded
//!   in parallel); an iteration binds the one of its view.
//! - [`Targets::Streamed`]: `iterations_per_submit` persistent host-visible slots, allocated
//!   once. A background thread runs its own copy of the view-picking SplitMix64 (the
//!   trainer's stream, [`draw_view`]) and decodes the views it will pick, in order, into a
//!   bounded queue; before each submission the host copies the submission's `k` targets into
//!   slots `0..k`, which the unpack kernel reads directly. Writing the slots is safe because
//!   the host waits on every submission before recording the next.
//!
//! Staying in step: every queued target carries the RNG state it was drawn from; when that
//! is not the state the trainer drew from (a checkpoint restored, the stream rewound), the
//! prefetcher is restarted from the trainer's state ([`Stream::follow`] does so eagerly), so
//! whatever moves the trainer's stream, the slot gets the view the trainer picked. The bytes
//! are the resident ones (same decode, [`super::views::image_rgb8`]): a streamed run trains
//! exactly as a resident one. A view whose image fails to decode while streaming stops the
//! iteration with an error naming the view and the file.
//!
//! Host memory: the queue holds at most `2k + 2` packed targets. A dataset loaded with its
//! pixels streams from a copy of the training views' pixels (the `train` command loads
//! without them, so a streamed run holds none).

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use engine::kernels::model::rgb8::pack_rgb8;
use engine::{Buffer, Context, MemoryKind, SplitMix64};

use super::config::TrainConfig;
use super::views::image_rgb8;
use crate::dataset::{Dataset, FrameImage};

/// The training view an iteration picks: the next draw of `rng` over `views` views (the
/// trainer and the prefetcher both draw through this).
pub fn draw_view(rng: &mut SplitMix64, views: usize) -> usize {
    (rng.next_u64() % views as u64) as usize
}

/// See the module docs.
#[derive(Debug)]
pub enum Targets {
    /// Per training view its packed target.
    Resident(Vec<Buffer<u32>>),
    /// Slots fed by a prefetcher.
    Streamed(Stream),
}

/// Where one view's pixels come from.
#[derive(Clone)]
struct Source {
    image: FrameImage,
    /// `t{timestep} {camera}`: buffer names and errors.
    name: String,
}

/// Everything a decode needs, shared with the prefetch thread.
struct Sources {
    dir: PathBuf,
    background: [f32; 3],
    downscale: u32,
    views: Vec<Source>,
}

impl std::fmt::Debug for Sources {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Sources({} views in {}, downscale {})", self.views.len(), self.dir.display(), self.downscale)
    }
}

impl Sources {
    fn packed(&self, view: usize) -> crate::Result<Vec<u32>> {
        let s = &self.views[view];
        let rgb = image_rgb8(&self.dir, &s.image, self.background, self.downscale)
            .map_err(|e| e.context(format!("training view {}: ", s.name), ""))?;
        Ok(pack_rgb8(&rgb))
    }
}

/// One prefetched target.
struct Prefetched {
    /// The RNG state before the draw that picked it.
    drawn_from: u64,
    packed: crate::Result<Vec<u32>>,
}

/// The prefetch thread and its queue; dropping it stops the thread (its next send fails).
#[derive(Debug)]
struct Prefetch {
    queue: Option<Receiver<Prefetched>>,
    thread: Option<JoinHandle<()>>,
}

impl Prefetch {
    fn start(sources: &Arc<Sources>, mut rng: SplitMix64, depth: usize) -> crate::Result<Self> {
        let (tx, queue) = sync_channel(depth);
        let sources = Arc::clone(sources);
        let thread = std::thread::Builder::new()
            .name("target prefetch".into())
            .spawn(move || loop {
                let drawn_from = rng.state();
                let packed = sources.packed(draw_view(&mut rng, sources.views.len()));
                let failed = packed.is_err();
                if tx.send(Prefetched { drawn_from, packed }).is_err() || failed {
                    break;
                }
            })
            .map_err(|source| crate::Error::System { what: "starting the target prefetch thread".into(), source })?;
        Ok(Self { queue: Some(queue), thread: Some(thread) })
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        drop(self.queue.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Streamed targets: slots, sources and the running prefetcher.
#[derive(Debug)]
pub struct Stream {
    slots: Vec<Buffer<u32>>,
    sources: Arc<Sources>,
    prefetch: Option<Prefetch>,
    depth: usize,
}

impl Stream {
    /// Restarts the prefetcher at `rng` (the trainer's stream, about to draw).
    pub fn follow(&mut self, rng: &SplitMix64) -> crate::Result<()> {
        self.prefetch = None;
        self.prefetch = Some(Prefetch::start(&self.sources, rng.clone(), self.depth)?);
        Ok(())
    }

    fn fetch(&mut self, slot: usize, drawn_from: &SplitMix64) -> crate::Result<()> {
        for _ in 0..2 {
            let next = match &self.prefetch {
                Some(p) => p.queue.as_ref().expect("the queue lives as long as the prefetch").recv().ok(),
                None => None,
            };
            match next {
                Some(p) if p.drawn_from == drawn_from.state() => {
                    self.slots[slot].write(0, &p.packed?);
                    return Ok(());
                }
                // Out of step, or stopped after an error: start over from the trainer's state.
                _ => self.follow(drawn_from)?,
            }
        }
        Err(crate::Error::input("the target prefetcher does not follow the trainer's view sequence"))
    }
}

impl Targets {
    /// The targets of `train_views` (`(frame, camera)` of `ds`) at training size `size`,
    /// resident or streamed by `cfg` (module docs).
    pub fn new(
        ctx: &Context,
        ds: &Dataset,
        cfg: &TrainConfig,
        train_views: &[(usize, usize)],
        size: (u32, u32),
    ) -> crate::Result<Self> {
        let mut views = Vec::with_capacity(train_views.len());
        for &(f, c) in train_views {
            let (fr, cam) = (&ds.frames[f], &ds.cameras[c]);
            let image = fr.images.get(&cam.id).ok_or_else(|| {
                crate::Error::Input(format!("frame {} has no image for camera {}", fr.timestep, cam.id))
            })?;
            views.push((image, format!("t{} {}", fr.timestep, cam.id)));
        }
        let words = (3 * size.0 as usize * size.1 as usize).div_ceil(4);
        let one = |(image, name): &(&FrameImage, String)| {
            image_rgb8(&ds.dir, image, ds.background, cfg.downscale)
                .map(|rgb| pack_rgb8(&rgb))
                .map_err(|e| e.context(format!("training view {name}: "), ""))
        };
        if (views.len() * words * 4) as u64 <= u64::from(cfg.resident_targets_mib) << 20 {
            let mut targets = Vec::with_capacity(views.len());
            // In chunks, so that at most one chunk of decoded targets waits for its upload.
            for chunk in views.chunks(64) {
                for (packed, (_, name)) in crate::parallel::map_in_order(chunk, 0, "decode", one).into_iter().zip(chunk)
                {
                    targets.push(Buffer::from_slice(
                        ctx,
                        &packed?,
                        MemoryKind::DeviceLocal,
                        &format!("target {name}"),
                    )?);
                }
            }
            return Ok(Self::Resident(targets));
        }
        let k = cfg.iterations_per_submit as usize;
        let slots = (0..k)
            .map(|i| Buffer::new(ctx, words, MemoryKind::Upload, &format!("target slot {i}")))
            .collect::<Result<Vec<_>, _>>()?;
        let views = views.into_iter().map(|(image, name)| Source { image: image.clone(), name }).collect();
        let sources =
            Arc::new(Sources { dir: ds.dir.clone(), background: ds.background, downscale: cfg.downscale, views });
        let mut stream = Stream { slots, sources, prefetch: None, depth: 2 * k + 2 };
        stream.follow(&SplitMix64::new(cfg.seed))?;
        Ok(Self::Streamed(stream))
    }

    /// No targets (data that renders only).
    pub fn none() -> Self {
        Self::Resident(Vec::new())
    }

    /// `"resident"` or `"streamed"`.
    pub fn mode(&self) -> &'static str {
        match self {
            Self::Resident(_) => "resident",
            Self::Streamed(_) => "streamed",
        }
    }

    /// One line for the run's log: the mode, the packed size and the budget it was chosen by.
    pub fn describe(&self, budget_mib: u32) -> String {
        let mib = |views: usize, words: usize| (views * words * 4) as f64 / f64::from(1 << 20);
        match self {
            Self::Resident(t) => {
                let size = mib(t.len(), t.first().map_or(0, Buffer::len));
                format!("training targets: resident, {} views on the GPU ({size:.1} MiB of packed RGB8, within resident_targets_mib = {budget_mib})", t.len())
            }
            Self::Streamed(s) => {
                let (views, k) = (s.sources.views.len(), s.slots.len());
                let size = mib(views, s.slots[0].len());
                format!("training targets: streamed, {views} views ({size:.1} MiB of packed RGB8, over resident_targets_mib = {budget_mib}) decoded ahead on a background thread into {k} host-visible slot{}", if k == 1 { "" } else { "s" })
            }
        }
    }

    /// The buffer the unpack of training view `view` reads, as iteration `slot` of its
    /// submission (after [`Self::fetch`] or [`Self::load`] for that slot when streamed).
    pub fn target_for(&self, view: usize, slot: usize) -> &Buffer<u32> {
        match self {
            Self::Resident(t) => &t[view],
            Self::Streamed(s) => &s.slots[slot],
        }
    }

    /// Puts the target the trainer just picked (drawing from state `drawn_from`) into `slot`:
    /// from the prefetch queue when streamed; nothing to do when resident.
    pub fn fetch(&mut self, slot: usize, drawn_from: &SplitMix64) -> crate::Result<()> {
        match self {
            Self::Resident(_) => Ok(()),
            Self::Streamed(s) => s.fetch(slot, drawn_from),
        }
    }

    /// Decodes training view `view` into `slot` now, outside the view sequence (the queue is
    /// left as it is); nothing to do when resident.
    pub fn load(&mut self, slot: usize, view: usize) -> crate::Result<()> {
        match self {
            Self::Resident(_) => Ok(()),
            Self::Streamed(s) => {
                let packed = s.sources.packed(view)?;
                s.slots[slot].write(0, &packed);
                Ok(())
            }
        }
    }

    /// Restarts the prefetcher at the trainer's stream `rng` (after a restore).
    pub fn follow(&mut self, rng: &SplitMix64) -> crate::Result<()> {
        match self {
            Self::Resident(_) => Ok(()),
            Self::Streamed(s) => s.follow(rng),
        }
    }
}
