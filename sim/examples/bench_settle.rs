//! Settle timing of the twin without the CLI, one thread: random facial commands (the 23 facial
//! actuators uniform in [0, 1], eyes and neck neutral), each settled four ways: from the pose
//! before (a plain loop), from the settled neutral face, from the neutral face warm-started at the
//! predicted equilibrium (`EquilibriumPredictor`; what `generate` does by default), and from the
//! pose before warm-started at the prediction (what a sequential user of `FaceSim` would do);
//! each with plain steps (`anderson_memory: 0`, what a plain MuJoCo loop does) and with the
//! default Anderson-accelerated settle.
//! `cargo run --release -p facetwin-sim --example bench_settle -- [MODEL.xml] [COMMANDS]`

use std::path::PathBuf;
use std::time::Instant;

use facetwin_mjcf::actuators::{FACIAL_COUNT, neutral_command};
use facetwin_sim::{EquilibriumPredictor, FaceSim, SettleOptions};
use rand::{Rng, SeedableRng};

struct Figures {
    ms: Vec<f64>,
    steps: Vec<usize>,
    unsettled: usize,
}

impl Figures {
    fn print(mut self, what: &str) {
        let n = self.ms.len();
        self.ms.sort_by(f64::total_cmp);
        self.steps.sort_unstable();
        println!(
            "settle {what}: median {:.2} ms, p90 {:.2} ms, median steps {}, mean steps {:.2} ({n} commands, {} not settled)",
            self.ms[n / 2],
            self.ms[n * 9 / 10],
            self.steps[n / 2],
            self.steps.iter().sum::<usize>() as f64 / n as f64,
            self.unsettled
        );
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let model = PathBuf::from(
        args.next()
            .unwrap_or_else(|| "mjcf/generated/pengrui.xml".into()),
    );
    let n: usize = args.next().map_or(Ok(200), |s| s.parse())?;
    let opts = SettleOptions::default();
    let mut sim = FaceSim::load(&model)?;
    let facial: Vec<usize> = (0..FACIAL_COUNT).collect();
    let t = Instant::now();
    let predictor = EquilibriumPredictor::fit(&mut sim, &facial, 200, 0, &opts)?;
    println!(
        "{}: {} DOFs; predictor fitted on 200 settles in {:.2} s",
        model.display(),
        sim.dof_count(),
        t.elapsed().as_secs_f64()
    );
    let neutral = sim.save_state();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let commands: Vec<[f64; 32]> = (0..n)
        .map(|_| {
            let mut a = neutral_command();
            for x in a.iter_mut().take(FACIAL_COUNT) {
                *x = rng.random::<f64>();
            }
            a
        })
        .collect();
    let plain = SettleOptions {
        anderson_memory: 0,
        ..opts
    };
    for (what, from_neutral, warm, opts) in [
        ("from the previous pose, plain steps", false, false, plain),
        (
            "from the settled neutral face, plain steps",
            true,
            false,
            plain,
        ),
        (
            "from the neutral face, warm-started, plain steps",
            true,
            true,
            plain,
        ),
        (
            "from the previous pose, warm-started, plain steps",
            false,
            true,
            plain,
        ),
        ("from the previous pose", false, false, opts),
        ("from the settled neutral face", true, false, opts),
        ("from the neutral face, warm-started", true, true, opts),
        ("from the previous pose, warm-started", false, true, opts),
    ] {
        let mut f = Figures {
            ms: Vec::new(),
            steps: Vec::new(),
            unsettled: 0,
        };
        sim.restore_state(&neutral)?;
        for a in &commands {
            let t = Instant::now();
            // As `generate` does: restoring and warm-starting only set state, and the settle's
            // first step recomputes the derived quantities.
            sim.defer_forward();
            if from_neutral {
                sim.restore_state(&neutral)?;
            }
            sim.set_command(a)?;
            if warm {
                sim.warm_start(&predictor)?;
            }
            let r = sim.settle(&opts)?;
            f.ms.push(t.elapsed().as_secs_f64() * 1e3);
            f.steps.push(r.steps);
            f.unsettled += usize::from(!r.settled);
        }
        f.print(what);
    }
    // landmarks() = skinning + projections + the occlusion ray-cast (mesh/BVH build, 70 rays).
    let n = 50;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(sim.landmarks(224, 224));
    }
    let landmarks_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(n);
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(sim.skin_vertices());
    }
    let skin_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(n);
    println!(
        "landmarks with occlusion-aware visibility: {landmarks_ms:.2} ms per call, of which skinning {skin_ms:.2} ms"
    );
    Ok(())
}
