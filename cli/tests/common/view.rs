//! Running `texavatars view` in the tests: a virtual X server of the test's own, and the viewer
//! under the validation layer and synchronization validation, never allowed to hang.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use super::stderr;

/// A virtual X server on a free display, stopped when dropped.
pub struct Xvfb {
    child: Child,
    /// The display name, e.g. `:12`.
    pub display: String,
}

impl Xvfb {
    /// Starts Xvfb on the first free display.
    pub fn start() -> Self {
        let mut child = Command::new("Xvfb")
            .args(["-displayfd", "1", "-screen", "0", "1024x768x24", "-nolisten", "tcp"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect(
                "starting Xvfb: install it (Debian/Ubuntu: apt-get install xvfb; scripts/provision.sh --tests does)",
            );
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let number: u32 = line.trim().parse().unwrap_or_else(|_| panic!("Xvfb printed {line:?} for its display"));
        Self { child, display: format!(":{number}") }
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `texavatars view ARGS` on `display` (none: no DISPLAY or WAYLAND_DISPLAY), with the
/// validation layer and synchronization validation on.
pub fn spawn_view(display: Option<&str>, args: &[&str]) -> Child {
    view_command(display, args).spawn().expect("running texavatars view")
}

/// The command [`spawn_view`] runs, for a test that adds to its environment.
pub fn view_command(display: Option<&str>, args: &[&str]) -> Command {
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_texavatars"));
    cmd.arg("view").args(args).env("TEXAVATARS_DEVICE", device).env("TEXAVATARS_VALIDATION", "1");
    // The presenter's barriers and semaphores are what synchronization validation checks.
    cmd.env("TEXAVATARS_SYNC_VALIDATION", "1");
    cmd.env_remove("WAYLAND_DISPLAY");
    match display {
        Some(d) => cmd.env("DISPLAY", d),
        None => cmd.env_remove("DISPLAY"),
    };
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    cmd
}

/// Waits for `child`, killing it (and failing the test) past `limit`; a validation message fails.
pub fn finish(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("texavatars view hung past {limit:?}: {}", stderr(&out));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    assert!(!stderr(&out).contains("vulkan: ["), "validation message: {}", stderr(&out));
    out
}

/// `texavatars view ARGS` run to its end (at most 240 s).
pub fn view(display: Option<&str>, args: &[&str]) -> Output {
    finish(spawn_view(display, args), Duration::from_secs(240))
}

/// A PNG written by the viewer or `play`, as 8-bit RGB.
pub fn screenshot(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

/// Bytes that differ, and the largest difference.
pub fn difference(a: &image::RgbImage, b: &image::RgbImage) -> (usize, u8) {
    assert_eq!(a.dimensions(), b.dimensions());
    a.as_raw()
        .iter()
        .zip(b.as_raw())
        .filter(|(x, y)| x != y)
        .fold((0, 0), |(n, m), (x, y)| (n + 1, m.max(x.abs_diff(*y))))
}

/// Asserts that the viewer's screenshot `got` is `want` (a runtime render) but for GPU rounding
/// at exact ties: each byte within one step, at most 1 % of them off.
pub fn assert_presented(got: &image::RgbImage, want: &image::RgbImage) {
    assert_eq!(got.dimensions(), want.dimensions(), "the screenshot has another size than the render");
    let (off, largest) = difference(got, want);
    assert!(largest <= 1 && off * 100 <= got.as_raw().len(), "{off} bytes differ (largest by {largest})");
}
