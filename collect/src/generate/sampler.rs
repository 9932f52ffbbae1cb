//! Command sampling strategies. Every draw is a pure function of `(seed, index)` (or, for
//! trajectories, of `(seed, shard, waypoint)`), through [`sample_rng`], so a sample never depends
//! on which worker made it or on what ran before.

use facetwin_mjcf::actuators::{
    ACTUATOR_COUNT, ACTUATORS, FACIAL_COUNT, actuator_by_name, neutral_command,
};
use facetwin_mjcf::presets::{PRESET_NAMES, preset};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result};

/// How commands are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Uniform in `[0,1]` for every varied actuator.
    Uniform,
    /// A few varied actuators active (uniform), the rest neutral: like single expressions.
    Sparse,
    /// A random mixture of two expression presets plus Gaussian noise.
    Mixture,
    /// Smooth sequences: random waypoints reached through the stepper profile, observed at a fixed
    /// rate while moving (like the paper's real-robot collection).
    Trajectory,
}

/// Parameters of the strategies (stored in the dataset config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SamplerConfig {
    pub strategy: Strategy,
    /// Actuators that vary (names); the others stay at neutral.
    pub vary: Vec<String>,
    /// Sparse: at most this many active actuators.
    pub sparse_max_active: usize,
    /// Mixture: standard deviation of the noise added to the preset mixture.
    pub mixture_noise: f64,
    /// Trajectory: a new waypoint every this many samples, observed every `trajectory_dt_secs`.
    pub trajectory_waypoint_every: u64,
    pub trajectory_dt_secs: f64,
}

/// The CLI's defaults (`facetwin generate`), also the experiments'.
impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            strategy: Strategy::Uniform,
            vary: Self::default_vary(),
            sparse_max_active: 3,
            mixture_noise: 0.08,
            trajectory_waypoint_every: 8,
            trajectory_dt_secs: 0.08,
        }
    }
}

impl SamplerConfig {
    pub fn default_vary() -> Vec<String> {
        ACTUATORS[..FACIAL_COUNT]
            .iter()
            .map(|a| a.name.to_string())
            .collect()
    }

    /// Resolves and checks the varied actuators; one clear error for a bad name or setting.
    pub fn vary_indices(&self) -> Result<Vec<usize>> {
        if self.vary.is_empty() {
            return Err(CollectError::NoActuatorsToVary);
        }
        let mut out = Vec::new();
        for name in &self.vary {
            let Some(spec) = actuator_by_name(name) else {
                return Err(CollectError::UnknownActuator { name: name.clone() });
            };
            if !out.contains(&spec.index) {
                out.push(spec.index);
            }
        }
        out.sort_unstable();
        if self.sparse_max_active == 0 {
            return Err(CollectError::AtLeastOne {
                option: "--sparse-max-active",
            });
        }
        if !(self.mixture_noise.is_finite() && self.mixture_noise >= 0.0) {
            return Err(CollectError::MixtureNoise {
                got: self.mixture_noise,
            });
        }
        if self.trajectory_waypoint_every == 0
            || !(self.trajectory_dt_secs.is_finite() && self.trajectory_dt_secs > 0.0)
        {
            return Err(CollectError::TrajectoryTiming);
        }
        Ok(out)
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random stream for `(seed, purpose, index)`: independent streams for commands, looks and
/// model variants.
pub fn sample_rng(seed: u64, purpose: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix(splitmix(seed ^ splitmix(purpose)) ^ index))
}

pub const PURPOSE_COMMAND: u64 = 1;
pub const PURPOSE_LOOK: u64 = 2;
pub const PURPOSE_VARIANT: u64 = 3;
pub const PURPOSE_WAYPOINT: u64 = 4;

/// A standard normal draw (Box-Muller; `rand_distr` is not needed for one distribution).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The command sample `index` is given: its own draw, or (trajectories) the waypoint it heads
/// for. The twin and the robot draw it the same way, so a seed means the same commands on both.
pub fn command_of_sample(
    cfg: &SamplerConfig,
    vary: &[usize],
    seed: u64,
    index: u64,
) -> [f64; ACTUATOR_COUNT] {
    let mut rng = match cfg.strategy {
        Strategy::Trajectory => sample_rng(
            seed,
            PURPOSE_WAYPOINT,
            index / cfg.trajectory_waypoint_every,
        ),
        _ => sample_rng(seed, PURPOSE_COMMAND, index),
    };
    draw_command(cfg, vary, &mut rng)
}

/// The command of sample `index` for the non-trajectory strategies, or of waypoint `index` for
/// trajectories (drawn uniformly).
pub fn draw_command(
    cfg: &SamplerConfig,
    vary: &[usize],
    rng: &mut ChaCha8Rng,
) -> [f64; ACTUATOR_COUNT] {
    let mut a = neutral_command();
    match cfg.strategy {
        Strategy::Uniform | Strategy::Trajectory => {
            for &i in vary {
                a[i] = rng.random();
            }
        }
        Strategy::Sparse => {
            let k = rng.random_range(1..=cfg.sparse_max_active.min(vary.len()));
            let mut pool = vary.to_vec();
            for _ in 0..k {
                let j = rng.random_range(0..pool.len());
                let i = pool.swap_remove(j);
                a[i] = rng.random();
            }
        }
        Strategy::Mixture => {
            let p = PRESET_NAMES[rng.random_range(0..PRESET_NAMES.len())];
            let q = PRESET_NAMES[rng.random_range(0..PRESET_NAMES.len())];
            let w: f64 = rng.random();
            let (pa, qa) = (preset(p).unwrap_or(a), preset(q).unwrap_or(a));
            for &i in vary {
                a[i] = (w * pa[i] + (1.0 - w) * qa[i] + cfg.mixture_noise * normal(rng))
                    .clamp(0.0, 1.0);
            }
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(strategy: Strategy) -> SamplerConfig {
        SamplerConfig {
            strategy,
            vary: SamplerConfig::default_vary(),
            sparse_max_active: 3,
            mixture_noise: 0.05,
            trajectory_waypoint_every: 10,
            trajectory_dt_secs: 0.1,
        }
    }

    #[test]
    fn draws_depend_only_on_seed_and_index() {
        let c = cfg(Strategy::Uniform);
        let v = c.vary_indices().unwrap();
        let a = draw_command(&c, &v, &mut sample_rng(7, PURPOSE_COMMAND, 41));
        let b = draw_command(&c, &v, &mut sample_rng(7, PURPOSE_COMMAND, 41));
        let d = draw_command(&c, &v, &mut sample_rng(7, PURPOSE_COMMAND, 42));
        assert_eq!(a, b);
        assert_ne!(a, d);
    }

    #[test]
    fn sparse_activates_at_most_k_and_eyes_neck_stay_neutral() {
        let c = cfg(Strategy::Sparse);
        let v = c.vary_indices().unwrap();
        let n = neutral_command();
        for i in 0..200 {
            let a = draw_command(&c, &v, &mut sample_rng(1, PURPOSE_COMMAND, i));
            let active = a.iter().zip(n).filter(|(x, y)| *x != y).count();
            assert!(active <= 3, "{active}");
            assert_eq!(&a[FACIAL_COUNT..], &n[FACIAL_COUNT..]);
        }
    }

    #[test]
    fn mixture_stays_in_range() {
        let c = cfg(Strategy::Mixture);
        let v = c.vary_indices().unwrap();
        for i in 0..200 {
            let a = draw_command(&c, &v, &mut sample_rng(1, PURPOSE_COMMAND, i));
            assert!(a.iter().all(|x| (0.0..=1.0).contains(x)));
        }
    }

    #[test]
    fn unknown_actuator_is_named() {
        let mut c = cfg(Strategy::Uniform);
        c.vary = vec!["jaw_open".into(), "nose_wiggle".into()];
        assert!(
            c.vary_indices()
                .unwrap_err()
                .to_string()
                .contains("nose_wiggle")
        );
    }
}
