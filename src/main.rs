//! `facetwin`: the command-line front end of the Pengrui face twin.

mod bus;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use facetwin_mjcf::actuators::{ACTUATORS, actuator_by_name};
use facetwin_mjcf::presets::{PRESET_NAMES, preset};
use facetwin_mjcf::{Description, GENERATED_DIR};
use facetwin_sim::{FaceSim, SettleOptions, encode_png};
use rand::{Rng, SeedableRng};

#[derive(Parser)]
#[command(name = "facetwin", version, about = "Digital twin of the Pengrui animatronic face")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct ModelArg {
    /// MJCF model to load (default: the embedded face, generated into the cache).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Robot description (TOML) to generate the model from instead of the embedded one.
    #[arg(long, conflicts_with = "model")]
    description: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Robot description → MJCF.
    Model {
        #[command(subcommand)]
        cmd: ModelCmd,
    },
    /// Set actuators, settle, write a PNG from the robot camera.
    Pose {
        #[command(flatten)]
        model: ModelArg,
        /// Expression preset to start from (neutral, smile, surprise, jaw_open, brows_lowered, gaze_left).
        #[arg(long, default_value = "neutral")]
        preset: String,
        /// Actuator values on top of the preset, e.g. `--set jaw_open=0.5` (normalised 0..1).
        #[arg(long = "set", value_name = "NAME=VALUE")]
        set: Vec<String>,
        /// Output PNG.
        #[arg(long, default_value = "pose.png")]
        out: PathBuf,
        /// Image size in pixels (square).
        #[arg(long, default_value_t = 448)]
        size: u32,
    },
    /// Render every preset into one contact sheet PNG.
    Sheet {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long, default_value = "contact_sheet.png")]
        out: PathBuf,
        #[arg(long, default_value_t = 256)]
        size: u32,
    },
    /// Find each actuator's usable range (home, sweep until feedback stops following or a configured stop) and write a calibration file.
    Calibrate {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        bus: BusArg,
        /// Calibration file to write (JSON, versioned).
        #[arg(long, default_value = "calibration.json")]
        out: PathBuf,
        /// Robot id written into the file.
        #[arg(long, default_value = "pengrui")]
        robot_id: String,
        /// Date written into the file (default: today, UTC).
        #[arg(long)]
        date: Option<String>,
        /// Sweep only these actuators (comma-separated names); the others keep the nominal calibration.
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
    },
    /// Serve the device side of the DYNAMIXEL 2.0 bus on a pseudo-terminal: a virtual Pengrui face (prints its path).
    Emulate {
        #[command(flatten)]
        model: ModelArg,
        /// Plain kinematic steppers instead of the MuJoCo twin.
        #[arg(long)]
        kinematic: bool,
        /// `wall`: real time, like the robot; `lockstep`: time advances only when the host says (deterministic; use `--bus-clock lockstep` on the host).
        #[arg(long, value_enum, default_value_t = EmuClock::Wall)]
        clock: EmuClock,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        for_secs: Option<f64>,
    },
    /// Measure settle and render times (prints figures).
    Bench {
        #[command(flatten)]
        model: ModelArg,
        /// Random commands to settle.
        #[arg(long, default_value_t = 100)]
        commands: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
}

#[derive(clap::Args, Clone)]
struct BusArg {
    /// Which face: `twin` (the MuJoCo twin), `mock` (ideal steppers) or `serial:PATH` (DYNAMIXEL 2.0 bus: the real robot, or the path `facetwin emulate` prints).
    #[arg(long, default_value = "twin")]
    bus: String,
    /// Clock of a serial bus: the device's (real robot, `emulate --clock wall`) or lock-step with `emulate --clock lockstep`.
    #[arg(long, value_enum, default_value_t = bus::BusClock::Device)]
    bus_clock: bus::BusClock,
    /// Baud rate of a serial bus.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum EmuClock {
    Wall,
    Lockstep,
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Generate MJCF + assets from a description.
    Build {
        /// Description file (default: the embedded mjcf/pengrui.toml).
        #[arg(long)]
        description: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = GENERATED_DIR)]
        out: PathBuf,
    },
    /// Load a model and print its actuator table, joint count and skin size.
    Check {
        #[command(flatten)]
        model: ModelArg,
    },
}

fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("FACETWIN_CACHE") {
        return PathBuf::from(d);
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(std::env::temp_dir);
    home.join(".cache").join("facetwin").join("models")
}

fn load(arg: &ModelArg) -> Result<FaceSim> {
    let xml = match (&arg.model, &arg.description) {
        (Some(m), _) => m.clone(),
        (None, Some(d)) => {
            let desc = Description::from_file(d)?;
            facetwin_sim::materialise(&desc, &cache_dir())?
        }
        (None, None) => facetwin_sim::materialise(&Description::embedded(), &cache_dir())?,
    };
    Ok(FaceSim::load(&xml)?)
}

fn parse_sets(base: &mut [f64; 32], sets: &[String]) -> Result<()> {
    for s in sets {
        let Some((name, value)) = s.split_once('=') else {
            bail!("`--set {s}`: expected NAME=VALUE, e.g. jaw_open=0.5");
        };
        let spec = actuator_by_name(name.trim()).with_context(|| format!("unknown actuator `{name}` (run `facetwin model check` for the list)"))?;
        let v: f64 = value.trim().parse().with_context(|| format!("`{name}`: `{value}` is not a number"))?;
        if !v.is_finite() || !(0.0..=1.0).contains(&v) {
            bail!("`{name}` = {v}: normalised commands must be finite and in [0, 1]");
        }
        base[spec.index] = v;
    }
    Ok(())
}

fn settle_or_fail(sim: &mut FaceSim) -> Result<()> {
    let r = sim.settle(&SettleOptions { max_steps: 400, ..SettleOptions::default() })?;
    if !r.settled {
        bail!("pose did not settle within {} steps (max speed {:.2e})", r.steps, r.max_speed);
    }
    Ok(())
}

fn write_png(path: &Path, img: &facetwin_sim::RgbImage) -> Result<()> {
    let bytes = encode_png(img)?;
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Model { cmd: ModelCmd::Build { description, out } } => {
            let desc = match description {
                Some(p) => Description::from_file(&p)?,
                None => Description::embedded(),
            };
            let m = facetwin_mjcf::generate(&desc)?;
            m.write_to(&out)?;
            println!("wrote {} files to {} (physics vertices {}, render vertices {}, hash {})", m.files.len(), out.display(), m.physics_vertices, m.render_vertices, &m.model_hash[..16]);
        }
        Cmd::Model { cmd: ModelCmd::Check { model } } => {
            let sim = load(&model)?;
            let m = sim.model().ffi();
            println!("{:>3}  {:<22} {:>4}  {:>10} {:>10} {:>8}  {:<5} {:>12}", "#", "name", "node", "min", "max", "neutral", "unit", "SI/step");
            for a in ACTUATORS.iter() {
                println!("{:>3}  {:<22} {:>4}  {:>10.4} {:>10.4} {:>8.2}  {:<5} {:>12.3e}", a.index, a.name, a.node_id(), a.min_si, a.max_si, a.neutral, a.motion.unit(), a.si_per_step());
            }
            println!("joints {}  dofs {}  bodies {}  equality constraints {}  tendons {}", m.njnt, m.nv, m.nbody, m.neq, m.ntendon);
            println!("skin: flex vertices {}  render vertices {}  render faces {}", m.nflexvert, sim.skin_vertex_count(), sim.skin_faces().len());
        }
        Cmd::Pose { model, preset: p, set, out, size } => {
            let mut a = preset(&p).with_context(|| format!("unknown preset `{p}` (known: {})", PRESET_NAMES.join(", ")))?;
            parse_sets(&mut a, &set)?;
            let mut sim = load(&model)?;
            sim.set_command(&a)?;
            settle_or_fail(&mut sim)?;
            let (img, _) = sim.render(size, size)?;
            write_png(&out, &img)?;
            println!("wrote {}", out.display());
        }
        Cmd::Sheet { model, out, size } => {
            let mut sim = load(&model)?;
            let cols = 3u32;
            let rows = (PRESET_NAMES.len() as u32).div_ceil(cols);
            let mut sheet = facetwin_sim::RgbImage { width: size * cols, height: size * rows, data: vec![255; (size * cols * size * rows * 3) as usize] };
            for (k, name) in PRESET_NAMES.iter().enumerate() {
                sim.reset();
                settle_or_fail(&mut sim)?;
                let a = preset(name).context("preset")?;
                sim.set_command(&a)?;
                settle_or_fail(&mut sim)?;
                let (img, _) = sim.render(size, size)?;
                let (cx, cy) = ((k as u32 % cols) * size, (k as u32 / cols) * size);
                for y in 0..size {
                    let src = (y * size * 3) as usize;
                    let dst = (((cy + y) * sheet.width + cx) * 3) as usize;
                    sheet.data[dst..dst + (size * 3) as usize].copy_from_slice(&img.data[src..src + (size * 3) as usize]);
                }
            }
            write_png(&out, &sheet)?;
            println!("wrote {} ({})", out.display(), PRESET_NAMES.join(", "));
        }
        Cmd::Calibrate { model, bus: b, out, robot_id, date, only } => {
            let spec = bus::BusSpec::parse(&b.bus)?;
            let date = date.unwrap_or_else(bus::today_utc);
            let face = bus::open_bus(&spec, b.bus_clock, b.baud, || load(&model))?;
            bus::run_calibrate(face, &only, &robot_id, &date, &out)?;
        }
        Cmd::Emulate { model, kinematic, clock, for_secs } => {
            let sim = if kinematic { None } else { Some(load(&model)?) };
            let clock = match clock {
                EmuClock::Wall => facetwin_twin::EmulatorClock::Wall,
                EmuClock::Lockstep => facetwin_twin::EmulatorClock::Lockstep,
            };
            bus::run_emulate(sim, clock, for_secs)?;
        }
        Cmd::Bench { model, commands, seed } => {
            let mut sim = load(&model)?;
            settle_or_fail(&mut sim)?;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut settle_ms = Vec::with_capacity(commands);
            let mut steps = Vec::with_capacity(commands);
            let mut unsettled = 0;
            for _ in 0..commands {
                let mut a = facetwin_mjcf::actuators::neutral_command();
                for x in a.iter_mut().take(facetwin_mjcf::FACIAL_COUNT) {
                    *x = rng.random::<f64>();
                }
                sim.set_command(&a)?;
                let t = Instant::now();
                let r = sim.settle(&SettleOptions::default())?;
                settle_ms.push(t.elapsed().as_secs_f64() * 1e3);
                steps.push(r.steps as f64);
                if !r.settled {
                    unsettled += 1;
                }
            }
            let mut render_ms = Vec::new();
            sim.render(224, 224)?;
            for _ in 0..50 {
                let t = Instant::now();
                sim.render(224, 224)?;
                render_ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let m = sim.model().ffi();
            println!("model: {} DOFs, {} flex (physics) vertices, {} render skin vertices", m.nv, m.nflexvert, sim.skin_vertex_count());
            println!("settle random facial command from previous pose: median {:.2} ms, p90 {:.2} ms, median steps {:.0} ({} commands, {} not settled)", med(&mut settle_ms.clone()), { let mut s = settle_ms.clone(); s.sort_by(f64::total_cmp); s[s.len() * 9 / 10] }, med(&mut steps), commands, unsettled);
            println!("render 224x224 RGB+depth: median {:.2} ms (50 frames)", med(&mut render_ms));
        }
    }
    Ok(())
}
