//! `texavatars render` on a tiny trained run (validation layer on; the run is trained once and
//! shared): one PNG per (frame, camera) at training resolution, byte-equal after decoding to
//! `Trainer::render` of the same view; frames of different expression differ; `--with-truth`
//! puts the exact training target on the right; `--drive` renders another head's frames (its
//! own frame count, its own image size ignored) unlike the avatar's frame of the same
//! timestep; bad timesteps, cameras and a driving mesh of another vertex count are refused
//! before anything is written.

mod common;

use common::{s, stderr, texavatars};

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use texavatars::dataset::decode_png;
use texavatars::synth::SynthConfig;

/// The tiny dataset trained for 3 iterations of the small preset, once per test binary.
fn run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let run = common::scratch("render-run").join("run");
        common::train_tiny(&run);
        run
    })
}

/// Another synthetic head: the tiny configuration with `edit` applied.
fn other_head(name: &str, edit: impl FnOnce(&mut SynthConfig)) -> PathBuf {
    let mut config = common::tiny_config();
    edit(&mut config);
    let dir = common::scratch(name).join(name);
    texavatars::synth::generate(&config, &dir).expect("generate the driving dataset");
    dir
}

/// `(width, height, interleaved RGB8)`.
fn png(path: &Path) -> (u32, u32, Vec<u8>) {
    decode_png(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())), [0.0; 3]).unwrap()
}

fn names(dir: &Path) -> Vec<String> {
    common::files(dir).iter().map(|p| p.display().to_string()).collect()
}

#[test]
fn renders_the_chosen_frames_and_cameras() {
    let (run, dir) = (run(), common::scratch("render-frames"));
    let out = dir.join("a");
    let o = texavatars(&["render", "--run", s(run), "--frames", "0,1", "--camera", "cam03", "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("wrote 2 images (2 frames x 1 cameras: cam03;"), "{}", stderr(&o));
    assert_eq!(names(&out), ["t0000_cam03.png", "t0001_cam03.png"]);

    // The same view rendered in-process: the PNG holds exactly its 8-bit pixels.
    let gpu = texavatars_tests::gpu();
    let (ds, mut t, _) =
        texavatars::train::snapshot::trainer_from_run(&gpu, run, None, &mut texavatars::progress::Silent).unwrap();
    let (f, c) = (ds.frame_index(1).unwrap(), ds.camera_index("cam03").unwrap());
    let (w, h) = t.data.size;
    let expected = texavatars::model::views::rgb8_from_planar(&t.render(&gpu, f, c).unwrap(), w as usize, h as usize);
    let target = texavatars::model::resident::ResidentData::target_rgb8(&ds, f, c, t.cfg.downscale).unwrap();
    let novel = ds.splits.novel_view.cameras.clone();
    drop((t, gpu));
    let (pw, ph, one) = png(&out.join("t0001_cam03.png"));
    assert_eq!((pw, ph), (w, h), "training resolution");
    assert!(one.iter().any(|&v| v != one[0]), "a constant image");
    assert!(one == expected, "the PNG differs from Trainer::render of the same view");
    assert_ne!(png(&out.join("t0000_cam03.png")).2, one, "frames 0 and 1 (other expressions) rendered alike");

    // Defaults: RUN/renders, the novel_view camera.
    let o = texavatars(&["render", "--run", s(run), "--frames", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(names(&run.join("renders")), novel.iter().map(|id| format!("t0002_{id}.png")).collect::<Vec<_>>());

    // Render | ground truth, the right half the training target itself.
    let o = texavatars(&[
        "render",
        "--run",
        s(run),
        "--frames",
        "1",
        "--camera",
        "cam03",
        "--with-truth",
        "--out",
        s(&dir.join("b")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (sw, sh, both) = png(&dir.join("b/t0001_cam03.png"));
    assert_eq!((sw, sh), (2 * w, h));
    let row = 3 * w as usize;
    let (left, right): (Vec<u8>, Vec<u8>) = (
        both.chunks(2 * row).flat_map(|r| r[..row].to_vec()).collect(),
        both.chunks(2 * row).flat_map(|r| r[row..].to_vec()).collect(),
    );
    assert!(left == one && right == target, "side by side is not render | truth");
}

#[test]
fn another_head_drives_the_avatar() {
    let (run, dir) = (run(), common::scratch("render-drive"));
    // Another seed (another shape and performance), three frames, and another image size:
    // the avatar's cameras are used, so the size must not matter.
    let other = other_head("driver", |c| {
        c.seed = 8;
        (c.train_frames, c.free_frames) = (2, 1);
        (c.width, c.height) = (32, 36);
    });
    let o = texavatars(&["render", "--run", s(run), "--drive", s(&other), "--camera", "cam03"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = run.join("reenact_driver");
    assert_eq!(names(&out), ["t0000_cam03.png", "t0001_cam03.png", "t0002_cam03.png"], "the driver's frames");
    let own = dir.join("own");
    assert!(texavatars(&["render", "--run", s(run), "--frames", "1", "--camera", "cam03", "--out", s(&own)])
        .status
        .success());
    let (driven, mine) = (png(&out.join("t0001_cam03.png")), png(&own.join("t0001_cam03.png")));
    assert_eq!((driven.0, driven.1), (mine.0, mine.1), "the avatar's image size");
    assert!(driven.2.iter().any(|&v| v != driven.2[0]), "a constant image");
    assert_ne!(driven.2, mine.2, "the driven frame 1 equals the avatar's own frame 1");
    assert_ne!(png(&out.join("t0000_cam03.png")).2, driven.2, "driven frames 0 and 1 alike");
}

#[test]
fn bad_requests_write_nothing() {
    let (run, dir) = (run(), common::scratch("render-bad"));
    let out = dir.join("never");
    let refused = |args: &[&str], words: &[&str]| {
        let o = texavatars(&[&["render", "--run", s(run), "--out", s(&out)][..], args].concat());
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(words.iter().all(|w| stderr(&o).contains(w)), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    };
    refused(&["--frames", "0,77"], &["no frame with timestep 77", "0..=4"]);
    refused(&["--frames", "2-9"], &["no frame with timestep 5", "0..=4"]);
    refused(&["--frames", "3-1"], &["range \"3-1\" runs backwards"]);
    refused(&["--frames", "0,x"], &["\"x\" is neither a timestep"]);
    refused(&["--camera", "cam03,nope"], &["no camera \"nope\"", "cam03"]);
    // Another mesh resolution: another vertex count, named with the avatar's.
    let coarse = other_head("coarse", |c| c.columns = 24);
    let avatar = texavatars::dataset::load(common::tiny_dataset()).unwrap().template.positions.len();
    let theirs = texavatars::dataset::load(&coarse).unwrap().template.positions.len();
    refused(
        &["--drive", s(&coarse)],
        &[&format!("has {theirs} template vertices; the avatar's template has {avatar}")],
    );
    let o = texavatars(&["render", "--run", s(run), "--drive", s(&coarse), "--with-truth", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "clap refuses --with-truth with --drive: {}", stderr(&o));
    assert!(!out.exists());

    let help = String::from_utf8_lossy(&texavatars(&["render", "--help"]).stdout).to_string();
    assert!(
        ["cross-reenactment", "0,3,10-20", "novel_view", "RUN/renders", "t{timestep:04}_{camera}.png"]
            .iter()
            .all(|w| help.contains(w)),
        "{help}"
    );
}
