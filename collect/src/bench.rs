//! `facetwin bench`'s measurements: how long the twin takes to settle a random facial command
//! from the pose before it, and to render a robot-camera frame with and without multisampling.
//! The figures are wall time on the calling thread, so they depend on the machine: they are
//! printed, never asserted (speed targets live here, not in timed tests).

use std::time::Instant;

use facetwin_mjcf::actuators::neutral_command;
use facetwin_sim::{FaceSim, SettleOptions};
use rand::{Rng, SeedableRng};

use crate::error::Result;

/// Settle budget of the neutral face the bench starts from (steps).
const NEUTRAL_MAX_STEPS: usize = 400;
/// Frames rendered per render figure.
const FRAMES: usize = 50;
/// Side of the rendered frames (px).
const FRAME_PX: u32 = 224;

/// What [`run`] measured.
#[derive(Clone, Debug)]
pub struct BenchReport {
    pub dofs: usize,
    pub flex_vertices: usize,
    pub render_vertices: usize,
    pub commands: usize,
    pub settle_median_ms: f64,
    pub settle_p90_ms: f64,
    pub settle_median_steps: f64,
    pub not_settled: usize,
    /// RGB + depth with the model's multisampling.
    pub render_multisampled_median_ms: f64,
    /// RGB only, no multisampling (`generate`'s default).
    pub render_plain_median_ms: f64,
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// Settles `commands` (≥ 1) random facial commands of `seed` one after the other, then renders.
pub fn run(sim: &mut FaceSim, commands: usize, seed: u64) -> Result<BenchReport> {
    sim.settle_or_fail(NEUTRAL_MAX_STEPS)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut settle_ms = Vec::with_capacity(commands);
    let mut steps = Vec::with_capacity(commands);
    let mut not_settled = 0;
    for _ in 0..commands {
        let mut a = neutral_command();
        for x in a.iter_mut().take(facetwin_mjcf::FACIAL_COUNT) {
            *x = rng.random::<f64>();
        }
        sim.set_command(&a)?;
        let t = Instant::now();
        let r = sim.settle(&SettleOptions::default())?;
        settle_ms.push(t.elapsed().as_secs_f64() * 1e3);
        steps.push(r.steps as f64);
        if !r.settled {
            not_settled += 1;
        }
    }
    let mut render_ms = Vec::with_capacity(FRAMES);
    sim.render(FRAME_PX, FRAME_PX)?;
    for _ in 0..FRAMES {
        let t = Instant::now();
        sim.render(FRAME_PX, FRAME_PX)?;
        render_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut rgb_ms = Vec::with_capacity(FRAMES);
    sim.set_antialias_samples(0);
    sim.render_rgb(FRAME_PX, FRAME_PX)?;
    for _ in 0..FRAMES {
        let t = Instant::now();
        sim.render_rgb(FRAME_PX, FRAME_PX)?;
        rgb_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let settle_ms = sorted(settle_ms);
    let m = sim.model().ffi();
    Ok(BenchReport {
        dofs: m.nv as usize,
        flex_vertices: m.nflexvert as usize,
        render_vertices: sim.skin_vertex_count(),
        commands,
        settle_median_ms: settle_ms[commands / 2],
        settle_p90_ms: settle_ms[commands * 9 / 10],
        settle_median_steps: sorted(steps)[commands / 2],
        not_settled,
        render_multisampled_median_ms: sorted(render_ms)[FRAMES / 2],
        render_plain_median_ms: sorted(rgb_ms)[FRAMES / 2],
    })
}
