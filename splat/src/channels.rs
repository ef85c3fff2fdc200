//! Which channels a render produces, and the per-pixel outputs (or their gradients).

use serde::{Deserialize, Serialize};

/// One renderable channel group.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Channel {
    /// Colour from SH for the view direction, 3 values.
    Rgb,
    /// Expected camera-z depth `sum d_i alpha_i T_i` (m), 1 value, not divided by accumulated alpha.
    Depth,
    /// World-frame normal of the shortest scale axis, flipped toward the camera, 3 values
    /// (composited, not renormalised).
    Normal,
    /// Latent feature, D values.
    Latent,
}

/// A set of [`Channel`]s. Accumulated alpha is always produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct ChannelSet(u8);

impl ChannelSet {
    /// No channel (accumulated alpha only).
    pub const NONE: ChannelSet = ChannelSet(0);
    /// Every channel.
    pub const ALL: ChannelSet = ChannelSet(0b1111);

    const fn bit(channel: Channel) -> u8 {
        match channel {
            Channel::Rgb => 1,
            Channel::Depth => 2,
            Channel::Normal => 4,
            Channel::Latent => 8,
        }
    }

    /// The set of the given channels.
    pub fn of(channels: &[Channel]) -> Self {
        channels.iter().fold(Self::NONE, |set, &c| set.with(c))
    }

    /// This set plus `channel`.
    pub const fn with(self, channel: Channel) -> Self {
        ChannelSet(self.0 | Self::bit(channel))
    }

    /// Whether `channel` is in the set.
    pub fn contains(self, channel: Channel) -> bool {
        self.0 & Self::bit(channel) != 0
    }
}

/// Where each requested channel lives in the packed per-splat feature vector
/// `[rgb 3 | depth 1 | normal 3 | latent D]` (absent channels take no room).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FeatureLayout {
    /// Offset of RGB.
    pub rgb: Option<usize>,
    /// Offset of depth.
    pub depth: Option<usize>,
    /// Offset of the normal.
    pub normal: Option<usize>,
    /// Offset of the latent.
    pub latent: Option<usize>,
    /// Latent dimension D.
    pub latent_dim: usize,
    /// Total packed length F.
    pub dim: usize,
}

impl FeatureLayout {
    /// The layout of `channels` with latent dimension `latent_dim`.
    pub fn new(channels: ChannelSet, latent_dim: usize) -> Self {
        let mut dim = 0;
        let mut take = |channel: Channel, n: usize| {
            channels.contains(channel).then(|| {
                let at = dim;
                dim += n;
                at
            })
        };
        let rgb = take(Channel::Rgb, 3);
        let depth = take(Channel::Depth, 1);
        let normal = take(Channel::Normal, 3);
        let latent = take(Channel::Latent, latent_dim);
        Self {
            rgb,
            depth,
            normal,
            latent,
            latent_dim,
            dim,
        }
    }
}

/// Per-pixel render outputs (or, as the input of a backward pass, d loss / d outputs).
///
/// For a full render the pixel axis is row-major `v * width + u`; for a sparse render it is
/// the order of the requested samples. Channels not requested are empty vectors; a gradient
/// may also leave a requested channel empty to mean zero.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct RenderOutput {
    /// Number of pixels P.
    pub pixel_count: usize,
    /// Latent dimension D of the `latent` channel.
    pub latent_dim: usize,
    /// `[P, 3]` colour.
    pub rgb: Vec<f32>,
    /// `[P]` expected depth (m).
    pub depth: Vec<f32>,
    /// `[P, 3]` composited world-frame normal.
    pub normal: Vec<f32>,
    /// `[P, D]` composited latent.
    pub latent: Vec<f32>,
    /// `[P]` accumulated alpha `1 - T_final`.
    pub alpha: Vec<f32>,
}

impl RenderOutput {
    /// A zero output of `pixel_count` pixels with every channel of `channels` (and alpha) allocated.
    pub fn zeros(pixel_count: usize, channels: ChannelSet, latent_dim: usize) -> Self {
        let alloc = |c: Channel, n: usize| {
            if channels.contains(c) {
                vec![0.0; pixel_count * n]
            } else {
                Vec::new()
            }
        };
        Self {
            pixel_count,
            latent_dim,
            rgb: alloc(Channel::Rgb, 3),
            depth: alloc(Channel::Depth, 1),
            normal: alloc(Channel::Normal, 3),
            latent: alloc(Channel::Latent, latent_dim),
            alpha: vec![0.0; pixel_count],
        }
    }
}
