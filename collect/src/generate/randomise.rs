//! Domain randomisation for sim-to-real: what varies, by how much, and the draws. Off unless
//! asked (`--randomise lighting,camera,...`). Every parameter used is recorded in the sample's
//! `randomisation` map under the names used here, so a model can be conditioned or audited on
//! them.
//!
//! Per sample (appearance, image): `lighting`, `camera`, `albedo`, `background`, `noise`, `blur`,
//! `jpeg`. Per shard (a different MJCF model instance): `stiffness`, `anchors`.

use std::collections::BTreeMap;

use facetwin_mjcf::Description;
use facetwin_sim::{Appearance, RgbImage};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::sampler::normal;
use crate::error::{CollectError, Result};

pub const KINDS: [&str; 9] = [
    "lighting",
    "camera",
    "albedo",
    "background",
    "noise",
    "blur",
    "jpeg",
    "stiffness",
    "anchors",
];

/// Which randomisations are on (stored in the dataset config).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RandomiseConfig {
    pub lighting: bool,
    pub camera: bool,
    pub albedo: bool,
    pub background: bool,
    pub noise: bool,
    pub blur: bool,
    pub jpeg: bool,
    pub stiffness: bool,
    pub anchors: bool,
}

impl RandomiseConfig {
    /// From `--randomise a,b,c` (`all` for everything).
    pub fn parse(kinds: &[String]) -> Result<Self> {
        let mut c = Self::default();
        for k in kinds {
            match k.as_str() {
                "all" => {
                    c = Self {
                        lighting: true,
                        camera: true,
                        albedo: true,
                        background: true,
                        noise: true,
                        blur: true,
                        jpeg: true,
                        stiffness: true,
                        anchors: true,
                    };
                }
                "lighting" => c.lighting = true,
                "camera" => c.camera = true,
                "albedo" => c.albedo = true,
                "background" => c.background = true,
                "noise" => c.noise = true,
                "blur" => c.blur = true,
                "jpeg" => c.jpeg = true,
                "stiffness" => c.stiffness = true,
                "anchors" => c.anchors = true,
                other => {
                    return Err(CollectError::UnknownRandomiseKind {
                        kind: other.to_string(),
                        known: KINDS.join(", "),
                    });
                }
            }
        }
        Ok(c)
    }

    /// The kinds turned on, in [`KINDS`]' order.
    pub fn kinds(&self) -> Vec<&'static str> {
        let on = [
            self.lighting,
            self.camera,
            self.albedo,
            self.background,
            self.noise,
            self.blur,
            self.jpeg,
            self.stiffness,
            self.anchors,
        ];
        KINDS
            .iter()
            .zip(on)
            .filter(|(_, o)| *o)
            .map(|(k, _)| *k)
            .collect()
    }

    pub fn per_shard_model(&self) -> bool {
        self.stiffness || self.anchors
    }
}

/// The per-sample look and image degradations drawn for one sample.
#[derive(Clone, Debug, Default)]
pub struct SampleLook {
    pub appearance: Appearance,
    pub noise_sigma: f64,
    pub blur_sigma_px: f64,
    pub jpeg_quality: Option<u8>,
    pub params: BTreeMap<String, f64>,
}

pub fn draw_look(cfg: &RandomiseConfig, rng: &mut ChaCha8Rng) -> SampleLook {
    let mut l = SampleLook::default();
    let put = |p: &mut BTreeMap<String, f64>, k: &str, v: f64| {
        p.insert(k.to_string(), v);
        v
    };
    let p = &mut l.params;
    // Draw every kind's numbers whether on or not, so turning one on does not change another's.
    let light = [
        rng.random_range(-0.5..0.5),
        rng.random_range(-0.3..0.3),
        rng.random_range(0.6..1.4),
        rng.random_range(0.9..1.1),
        rng.random_range(0.9..1.1),
        rng.random_range(0.9..1.1),
    ];
    let cam = [
        normal(rng) * 0.004,
        normal(rng) * 0.004,
        normal(rng) * 0.004,
        normal(rng) * 0.015,
        normal(rng) * 0.015,
        normal(rng) * 0.015,
        rng.random_range(0.95..1.05),
    ];
    let albedo = [
        rng.random_range(0.75..1.1),
        rng.random_range(0.75..1.1),
        rng.random_range(0.75..1.1),
    ];
    let bg = [
        rng.random_range(0.05..0.95),
        rng.random_range(0.05..0.95),
        rng.random_range(0.05..0.95),
    ];
    let noise = rng.random_range(0.0..0.03);
    let blur = rng.random_range(0.0..1.2);
    let jpeg = rng.random_range(40..=95u8);
    if cfg.lighting {
        l.appearance.light_yaw_rad = put(p, "light_yaw_rad", light[0]);
        l.appearance.light_pitch_rad = put(p, "light_pitch_rad", light[1]);
        l.appearance.light_intensity = put(p, "light_intensity", light[2]);
        l.appearance.light_rgb = [
            put(p, "light_r", light[3]),
            put(p, "light_g", light[4]),
            put(p, "light_b", light[5]),
        ];
    }
    if cfg.camera {
        l.appearance.camera_offset_m = [
            put(p, "camera_dx_m", cam[0]),
            put(p, "camera_dy_m", cam[1]),
            put(p, "camera_dz_m", cam[2]),
        ];
        l.appearance.camera_rpy_rad = [
            put(p, "camera_roll_rad", cam[3]),
            put(p, "camera_pitch_rad", cam[4]),
            put(p, "camera_yaw_rad", cam[5]),
        ];
        l.appearance.fovy_scale = put(p, "camera_fovy_scale", cam[6]);
    }
    if cfg.albedo {
        l.appearance.skin_rgb = [
            put(p, "skin_r", albedo[0]),
            put(p, "skin_g", albedo[1]),
            put(p, "skin_b", albedo[2]),
        ];
    }
    if cfg.background {
        l.appearance.backdrop_rgb = Some([
            put(p, "backdrop_r", bg[0]),
            put(p, "backdrop_g", bg[1]),
            put(p, "backdrop_b", bg[2]),
        ]);
    }
    if cfg.noise {
        l.noise_sigma = put(p, "noise_sigma", noise);
    }
    if cfg.blur {
        l.blur_sigma_px = put(p, "blur_sigma_px", blur);
    }
    if cfg.jpeg {
        l.jpeg_quality = Some(jpeg);
        put(p, "jpeg_quality", f64::from(jpeg));
    }
    l
}

/// The model instance of one shard: silicone stiffness and anchor pads moved on the skin, each
/// pad on its own (the `_r` anchors are written out first, so a randomised robot is asymmetric as
/// real ones are).
pub fn draw_variant(
    cfg: &RandomiseConfig,
    base: &Description,
    rng: &mut ChaCha8Rng,
) -> (Description, BTreeMap<String, f64>) {
    let mut d = base.with_explicit_anchors();
    let mut p = BTreeMap::new();
    let stiff = rng.random_range(0.7..1.4);
    let offsets: Vec<[f64; 2]> = d
        .anchors
        .iter()
        .map(|_| [normal(rng) * 0.0015, normal(rng) * 0.0015])
        .collect();
    if cfg.stiffness {
        d.silicone.young_pa *= stiff;
        p.insert("silicone_young_scale".to_string(), stiff);
    }
    if cfg.anchors {
        for (a, o) in d.anchors.iter_mut().zip(&offsets) {
            a.uv_m[0] += o[0];
            a.uv_m[1] += o[1];
            p.insert(format!("anchor_{}_dy_m", a.actuator), o[0]);
            p.insert(format!("anchor_{}_dz_m", a.actuator), o[1]);
        }
    }
    (d, p)
}

/// Gaussian blur (`image::imageops::blur`), then additive Gaussian noise, in place.
///
/// The blur was a hand-written separable f64 kernel; `image`'s (already in the build through Rerun) gives
/// the same pixels within one level and is 4-6x faster on 224² RGB (σ 0.5 / 1 / 2 px: 1.9 / 2.0 / 2.4 ms
/// against 9.7 / 8.1 / 13.6 ms, measured once on this 2-core machine).
pub fn degrade(img: &mut RgbImage, blur_sigma_px: f64, noise_sigma: f64, rng: &mut ChaCha8Rng) {
    if blur_sigma_px > 0.05 {
        // `from_raw` refuses only a buffer shorter than its size, which no RgbImage maker gives.
        if let Some(buf) = image::RgbImage::from_raw(img.width, img.height, img.data.clone()) {
            img.data = image::imageops::blur(&buf, blur_sigma_px as f32).into_raw();
        }
    }
    if noise_sigma > 0.0 {
        for b in img.data.iter_mut() {
            *b = (f64::from(*b) + 255.0 * noise_sigma * normal(rng))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
}

/// JPEG bytes of an RGB image.
pub fn encode_jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let enc = jpeg_encoder::Encoder::new(&mut out, quality);
    let too_large = || CollectError::JpegTooLarge {
        width_px: img.width,
        height_px: img.height,
    };
    let w = u16::try_from(img.width).map_err(|_| too_large())?;
    let h = u16::try_from(img.height).map_err(|_| too_large())?;
    enc.encode(&img.data, w, h, jpeg_encoder::ColorType::Rgb)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::sampler::{PURPOSE_LOOK, sample_rng};

    #[test]
    fn kinds_name_what_parse_turned_on_and_all_is_every_kind() {
        let c = RandomiseConfig::parse(&["albedo".into(), "lighting".into()]).unwrap();
        assert_eq!(c.kinds(), ["lighting", "albedo"]);
        assert_eq!(
            RandomiseConfig::parse(&["all".into()]).unwrap().kinds(),
            KINDS
        );
        assert!(RandomiseConfig::default().kinds().is_empty());
    }

    #[test]
    fn off_means_nominal_and_nothing_recorded() {
        let l = draw_look(
            &RandomiseConfig::default(),
            &mut sample_rng(3, PURPOSE_LOOK, 5),
        );
        assert_eq!(l.appearance, Appearance::default());
        assert!(l.params.is_empty());
    }

    #[test]
    fn turning_one_kind_on_does_not_change_another() {
        let a = draw_look(
            &RandomiseConfig {
                lighting: true,
                ..Default::default()
            },
            &mut sample_rng(3, PURPOSE_LOOK, 5),
        );
        let b = draw_look(
            &RandomiseConfig {
                lighting: true,
                camera: true,
                ..Default::default()
            },
            &mut sample_rng(3, PURPOSE_LOOK, 5),
        );
        assert_eq!(a.params["light_yaw_rad"], b.params["light_yaw_rad"]);
        assert!(b.params.contains_key("camera_dx_m"));
    }

    #[test]
    fn unknown_kind_is_a_clear_error() {
        let e = RandomiseConfig::parse(&["lighting".into(), "fog".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("fog") && e.contains("lighting"), "{e}");
    }

    #[test]
    fn blur_smooths_and_noise_perturbs() {
        let mut img = RgbImage {
            width: 8,
            height: 8,
            data: (0..192)
                .map(|i| if (i / 3) % 2 == 0 { 0 } else { 255 })
                .collect(),
        };
        let before = img.data.clone();
        degrade(&mut img, 1.0, 0.0, &mut sample_rng(1, 1, 1));
        let contrast = |d: &[u8]| {
            d.windows(4)
                .map(|w| (i32::from(w[0]) - i32::from(w[3])).abs())
                .max()
                .unwrap_or(0)
        };
        assert!(contrast(&img.data) < contrast(&before));
        let blurred = img.data.clone();
        degrade(&mut img, 0.0, 0.05, &mut sample_rng(1, 1, 1));
        assert_ne!(img.data, blurred);
    }
}
