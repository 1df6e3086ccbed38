//! The paper's stacks as [`StackSpec`]s (DESIGN §7), sized by [`ModelConfig`]:
//!
//! - Exp2Code: linear `code [243] → feature [256·8·8]`, LeakyReLU 0.2.
//! - `D_g`: 4×4/2 transposed convs `feature → … → geometry [11][R][R]`, widths
//!   256→256→128→128→64→32→11 at R = 512 (top layers dropped at smaller R), no activation on
//!   the last layer.
//! - `D_a`: transposed convs 256→256→128 to 32², concat with the 32-channel view embedding
//!   (two stride-2 3×3 convs 6→16→32 of the Plücker map `view [6][128][128]`), 3×3 convs
//!   160→128→128, transposed convs 128→64→64→3→3 to R², no activation last.
//! - Groups: `exp2code` (lr 4e-4), `geometry` and `appearance` (6e-4).
//!
//! Tensor names: `code`, `feature`, `view` (inputs), `geometry`, `appearance` (outputs),
//! intermediate ones prefixed by their decoder.
//!
//! The engine declares stacks as data ([`StackSpec`]) and knows no model; this crate says what
//! the TexAvatars model is. [`TexAvatarsStacks`] adds the paper's builders to `StackSpec`
//! (`StackSpec::texavatars(&cfg)` with the trait in scope).

use engine::kernels::nn::stack::StackSpec;
use engine::kernels::nn::{Activation, LayerKind, LEAKY_SLOPE};

const LEAKY: Activation = Activation::LeakyRelu(LEAKY_SLOPE);

/// Sizes of the TexAvatars model (DESIGN §7); `paper()` and a `tiny()` test preset.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    /// Texel map side `R` (a power-of-two multiple of the concat size).
    pub r: usize,
    /// Code length (ψ 100 + θ 15 + η 128 = 243).
    pub code_len: usize,
    /// Exp2Code output `[C][S][S]`: channels.
    pub feature_channels: usize,
    /// Exp2Code output side `S` (8).
    pub feature_size: usize,
    /// `D_g` widths after the feature map (top ones dropped at smaller R).
    pub geometry_widths: Vec<usize>,
    /// `D_g` output channels (11).
    pub geometry_out: usize,
    /// `D_a` transposed convs before the concat (each doubles the side).
    pub appearance_up: Vec<usize>,
    /// View-embedding conv widths (two stride-2 3×3 convs from the 6-channel Plücker map).
    pub view_widths: [usize; 2],
    /// `D_a` 3×3 convs after the concat.
    pub appearance_convs: Vec<usize>,
    /// `D_a` transposed convs after the convs, before the output layer (top ones dropped).
    pub appearance_top: Vec<usize>,
    /// `D_a` output channels (3).
    pub appearance_out: usize,
    /// Learning rate of Exp2Code (4e-4).
    pub lr_code: f32,
    /// Learning rate of the decoders (6e-4).
    pub lr_decoders: f32,
}

/// Plücker ray-map channels.
pub const PLUCKER_CHANNELS: usize = 6;

impl ModelConfig {
    /// The paper's sizes at texel side `r` (512 in the paper).
    pub fn paper(r: usize) -> Self {
        Self {
            r,
            code_len: 243,
            feature_channels: 256,
            feature_size: 8,
            geometry_widths: vec![256, 128, 128, 64, 32],
            geometry_out: 11,
            appearance_up: vec![256, 128],
            view_widths: [16, 32],
            appearance_convs: vec![128, 128],
            appearance_top: vec![64, 64, 3],
            appearance_out: 3,
            lr_code: 4e-4,
            lr_decoders: 6e-4,
        }
    }

    /// A tiny model for tests: feature `[5][2][2]`, R = 16, concat at 8², view map at 32².
    pub fn tiny() -> Self {
        Self {
            r: 16,
            code_len: 7,
            feature_channels: 5,
            feature_size: 2,
            geometry_widths: vec![6, 4],
            geometry_out: 3,
            appearance_up: vec![6, 3],
            view_widths: [3, 2],
            appearance_convs: vec![4, 5],
            appearance_top: vec![3],
            appearance_out: 3,
            lr_code: 4e-4,
            lr_decoders: 6e-4,
        }
    }

    /// Side of the `D_a` concat.
    pub fn concat_size(&self) -> usize {
        self.feature_size << self.appearance_up.len()
    }

    /// Side of the Plücker input (four times the concat side: two stride-2 convs).
    pub fn view_size(&self) -> usize {
        4 * self.concat_size()
    }

    fn levels(&self, from: usize) -> usize {
        assert!(
            self.r >= 2 * from && self.r.is_multiple_of(from) && (self.r / from).is_power_of_two(),
            "R = {} must be a power-of-two multiple (≥ 2×) of {from}",
            self.r
        );
        (self.r / from).trailing_zeros() as usize
    }
}

/// The paper's stacks as builders on the engine's [`StackSpec`] (module docs).
pub trait TexAvatarsStacks: Sized {
    /// Adds Exp2Code (`code → feature`) to the stack, in parameter group `group`.
    fn add_exp2code(&mut self, cfg: &ModelConfig, group: usize);
    /// Adds `D_g` (`feature → geometry`) in group `group`.
    fn add_geometry_decoder(&mut self, cfg: &ModelConfig, group: usize);
    /// Adds `D_a` (`feature`, `view → appearance`) in group `group`.
    fn add_appearance_decoder(&mut self, cfg: &ModelConfig, group: usize);
    /// Exp2Code alone (`code → feature`).
    fn exp2code(cfg: &ModelConfig) -> Self;
    /// `D_g` alone (`feature → geometry`).
    fn geometry_decoder(cfg: &ModelConfig) -> Self;
    /// `D_a` alone (`feature`, `view → appearance`).
    fn appearance_decoder(cfg: &ModelConfig) -> Self;
    /// The whole model: `code`, `view` → `geometry`, `appearance`, three groups.
    fn texavatars(cfg: &ModelConfig) -> Self;
}

impl TexAvatarsStacks for StackSpec {
    fn add_exp2code(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("code", cfg.code_len, 1, 1);
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        self.layer(
            "exp2code",
            LayerKind::Linear,
            ("code", 0),
            cfg.code_len,
            ("feature", 0),
            cfg.feature_channels * cfg.feature_size * cfg.feature_size,
            LEAKY,
            group,
        );
    }

    fn add_geometry_decoder(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        let levels = cfg.levels(cfg.feature_size);
        assert!(levels - 1 <= cfg.geometry_widths.len(), "D_g at R = {} needs {} widths", cfg.r, levels - 1);
        let mut widths: Vec<usize> = cfg.geometry_widths[..levels - 1].to_vec();
        widths.push(cfg.geometry_out);
        let input = ("feature".to_string(), cfg.feature_channels, cfg.feature_size);
        add_up_chain(self, input, &widths, ("geometry.up", "geometry."), "geometry", group);
    }

    /// `D_a`: transposed convs to the concat side, concat with the view embedding (two stride-2
    /// 3×3 convs of the `view [6][4s][4s]` Plücker map), 3×3 convs, transposed convs to
    fn add_appearance_decoder(&mut self, cfg: &ModelConfig, group: usize) {
        self.tensor("feature", cfg.feature_channels, cfg.feature_size, cfg.feature_size);
        let cs = cfg.concat_size();
        let up_out = *cfg.appearance_up.last().expect("D_a needs at least one transposed conv before the concat");
        let concat_channels = up_out + cfg.view_widths[1];
        self.tensor("appearance.concat", concat_channels, cs, cs);
        let (mut from, mut cin, mut side) = ("feature".to_string(), cfg.feature_channels, cfg.feature_size);
        for (j, &cout) in cfg.appearance_up.iter().enumerate() {
            side *= 2;
            let last = j + 1 == cfg.appearance_up.len();
            let to = if last { "appearance.concat".to_string() } else { format!("appearance.up{j}") };
            self.tensor(&to, if last { concat_channels } else { cout }, side, side);
            self.layer(
                &format!("appearance.up{j}"),
                LayerKind::ConvTranspose4x4,
                (&from, 0),
                cin,
                (&to, 0),
                cout,
                LEAKY,
                group,
            );
            (from, cin) = (to, cout);
        }
        let vs = cfg.view_size();
        self.tensor("view", PLUCKER_CHANNELS, vs, vs);
        self.tensor("appearance.view0", cfg.view_widths[0], vs / 2, vs / 2);
        self.layer(
            "appearance.view0",
            LayerKind::Conv3x3 { stride: 2 },
            ("view", 0),
            PLUCKER_CHANNELS,
            ("appearance.view0", 0),
            cfg.view_widths[0],
            LEAKY,
            group,
        );
        self.layer(
            "appearance.view1",
            LayerKind::Conv3x3 { stride: 2 },
            ("appearance.view0", 0),
            cfg.view_widths[0],
            ("appearance.concat", up_out),
            cfg.view_widths[1],
            LEAKY,
            group,
        );
        let (mut from, mut cin) = ("appearance.concat".to_string(), concat_channels);
        for (j, &cout) in cfg.appearance_convs.iter().enumerate() {
            let to = format!("appearance.conv{j}");
            self.tensor(&to, cout, cs, cs);
            self.layer(&to, LayerKind::Conv3x3 { stride: 1 }, (&from, 0), cin, (&to, 0), cout, LEAKY, group);
            (from, cin) = (to, cout);
        }
        let levels = cfg.levels(cs);
        assert!(levels - 1 <= cfg.appearance_top.len(), "D_a at R = {} needs {} top widths", cfg.r, levels - 1);
        let mut widths: Vec<usize> = cfg.appearance_top[..levels - 1].to_vec();
        widths.push(cfg.appearance_out);
        add_up_chain(self, (from, cin, cs), &widths, ("appearance.top", "appearance.top"), "appearance", group);
    }

    fn exp2code(cfg: &ModelConfig) -> Self {
        one_part(cfg, ("exp2code", cfg.lr_code), Self::add_exp2code)
    }

    fn geometry_decoder(cfg: &ModelConfig) -> Self {
        one_part(cfg, ("geometry", cfg.lr_decoders), Self::add_geometry_decoder)
    }

    fn appearance_decoder(cfg: &ModelConfig) -> Self {
        one_part(cfg, ("appearance", cfg.lr_decoders), Self::add_appearance_decoder)
    }

    fn texavatars(cfg: &ModelConfig) -> Self {
        let mut s = Self::new();
        let (gc, gg, ga) = (
            s.group("exp2code", cfg.lr_code),
            s.group("geometry", cfg.lr_decoders),
            s.group("appearance", cfg.lr_decoders),
        );
        s.add_exp2code(cfg, gc);
        s.add_geometry_decoder(cfg, gg);
        s.add_appearance_decoder(cfg, ga);
        s
    }
}

/// A stack of the one part `add` adds, in a parameter group of its own, `(name, learning rate)`.
fn one_part(cfg: &ModelConfig, (name, lr): (&str, f32), add: fn(&mut StackSpec, &ModelConfig, usize)) -> StackSpec {
    let mut s = StackSpec::new();
    let g = s.group(name, lr);
    add(&mut s, cfg, g);
    s
}

/// Transposed 4×4 convs, each doubling the side, from `(tensor, channels, side)` through
/// `widths` into `out` (no activation on the last, the decoder's output): layer `j` is named
/// `{names.0}{j}` and writes `{names.1}{j}`. `D_g` and the top of `D_a` end this way.
fn add_up_chain(
    spec: &mut StackSpec,
    (mut from, mut cin, mut side): (String, usize, usize),
    widths: &[usize],
    names: (&str, &str),
    out: &str,
    group: usize,
) {
    for (j, &cout) in widths.iter().enumerate() {
        side *= 2;
        let last = j + 1 == widths.len();
        let to = if last { out.to_string() } else { format!("{}{j}", names.1) };
        spec.tensor(&to, cout, side, side);
        spec.layer(
            &format!("{}{j}", names.0),
            LayerKind::ConvTranspose4x4,
            (&from, 0),
            cin,
            (&to, 0),
            cout,
            if last { Activation::None } else { LEAKY },
            group,
        );
        (from, cin) = (to, cout);
    }
}
