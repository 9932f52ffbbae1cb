//! `facetwin`: the command-line front end of the Pengrui face twin. It parses the command line
//! into one of the command structs of `commands/` and runs it with the [`context::RunContext`];
//! what the commands do lives in the library crates (`facetwin-collect`, `facetwin-learn`, ...).

mod args;
mod bus;
mod commands;
mod context;
mod default_models;

use anyhow::Result;
use clap::{Parser, Subcommand};
use facetwin_collect::rasteriser;

use crate::context::RunContext;

#[derive(Parser)]
#[command(
    name = "facetwin",
    version,
    about = "Digital twin of the Pengrui animatronic face"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Robot description → MJCF.
    Model {
        #[command(subcommand)]
        cmd: commands::model::ModelCmd,
    },
    /// Set actuators, settle, write a PNG from the robot camera.
    Pose(commands::pose::PoseCmd),
    /// Render every preset into one contact sheet PNG.
    Sheet(commands::sheet::SheetCmd),
    /// Find each actuator's usable range (home, sweep until feedback stops following or a configured stop) and write a calibration file.
    Calibrate(commands::calibrate::CalibrateCmd),
    /// Serve the device side of the DYNAMIXEL 2.0 bus on a pseudo-terminal: a virtual Pengrui face (prints its path).
    Emulate(commands::emulate::EmulateCmd),
    /// The main job: sample commands, drive the twin, settle, observe, write a dataset of MCAP shards (+ Rerun).
    Generate(Box<commands::generate::GenerateCmd>),
    /// Check, join and export datasets.
    Dataset {
        #[command(subcommand)]
        cmd: commands::dataset::DatasetCmd,
    },
    /// Turn a dataset into a Rerun recording (.rrd), or stream it to a viewer.
    View(commands::view::ViewCmd),
    /// Synthetic human faces of the head model, rendered in the twin's scene.
    Faces {
        #[command(subcommand)]
        cmd: commands::faces::FacesCmd,
    },
    /// Train the learned modules.
    Train {
        #[command(subcommand)]
        cmd: commands::train::TrainCmd,
    },
    /// Run the EDM.
    Edm {
        #[command(subcommand)]
        cmd: commands::edm::EdmCmd,
    },
    /// Image(s) → EDM → e → ETM → a → the face (twin by default), through the safety layer.
    Imitate(Box<commands::imitate::ImitateCmd>),
    /// Real2sim: fit a description's physical parameters (anchors, pull directions, silicone, jaw, camera) to a recorded dataset.
    Identify(commands::identify::IdentifyCmd),
    /// Experiments only a twin makes possible.
    Experiment {
        #[command(subcommand)]
        cmd: commands::experiment::ExperimentCmd,
    },
    /// The paper's evaluation tables.
    Eval {
        #[command(subcommand)]
        cmd: commands::eval::EvalCmd,
    },
    /// dlib's 68-point face landmarks of pictures or of a dataset's frames, as iBUG `.pts` files.
    Detect(commands::detect::DetectCmd),
    /// The FER-2013 expression classifier on the faces of pictures: 7 probabilities per face.
    Judge(commands::judge::JudgeCmd),
    /// Fit the embedded head model to every ok sample's landmarks: (e, p, m) per sample as JSON lines.
    Fit(commands::fit::FitCmd),
    /// Measure settle and render times (prints figures).
    Bench(commands::bench::BenchCmd),
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {}", error_line(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause whose text the message
/// before it already ends with (a library error that prints its source, e.g. `path: <os error>`,
/// would otherwise show the OS error twice).
fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}

/// The command line, or one line on stderr and exit code 2 for a bad one (clap's own error is
/// several lines with a usage block; `--help` and `--version` print as usual).
fn parse_cli() -> Cli {
    use clap::error::ErrorKind;
    match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => {
            e.exit()
        }
        Err(e) => {
            let text = e.to_string();
            let first = text
                .lines()
                .map(str::trim)
                .find(|l| !l.is_empty())
                .unwrap_or("bad command line");
            let first = first.strip_prefix("error: ").unwrap_or(first);
            let message = if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                "a subcommand is required".to_string()
            } else {
                first.to_string()
            };
            eprintln!("error: {message} (see `facetwin --help`)");
            std::process::exit(2);
        }
    }
}

fn run() -> Result<()> {
    let cli = parse_cli();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let render_workers = match &cli.cmd {
        Cmd::Generate(g) => Some(g.workers.unwrap_or(cores)),
        Cmd::Experiment { .. } => Some(cores),
        _ => None,
    };
    let user_value = std::env::var(rasteriser::LLVMPIPE_THREADS_VAR).ok();
    if render_workers
        .is_some_and(|w| rasteriser::rasterise_in_caller(w, cores, user_value.as_deref()))
    {
        // SAFETY: nothing else runs yet (no thread has been started, no renderer made), so no
        // other thread can read the environment while it changes.
        unsafe { std::env::set_var(rasteriser::LLVMPIPE_THREADS_VAR, "0") };
    }
    let ctx = RunContext::from_env();
    match cli.cmd {
        Cmd::Model { cmd } => cmd.run(&ctx),
        Cmd::Pose(cmd) => cmd.run(&ctx),
        Cmd::Sheet(cmd) => cmd.run(&ctx),
        Cmd::Calibrate(cmd) => cmd.run(&ctx),
        Cmd::Emulate(cmd) => cmd.run(&ctx),
        Cmd::Generate(cmd) => cmd.run(&ctx),
        Cmd::Dataset { cmd } => commands::dataset::run(cmd),
        Cmd::View(cmd) => cmd.run(&ctx),
        Cmd::Faces { cmd } => cmd.run(&ctx),
        Cmd::Train { cmd } => cmd.run(&ctx),
        Cmd::Edm { cmd } => cmd.run(),
        Cmd::Imitate(cmd) => cmd.run(&ctx),
        Cmd::Identify(cmd) => cmd.run(&ctx),
        Cmd::Experiment { cmd } => cmd.run(&ctx),
        Cmd::Eval { cmd } => cmd.run(&ctx),
        Cmd::Detect(cmd) => cmd.run(),
        Cmd::Judge(cmd) => cmd.run(),
        Cmd::Fit(cmd) => cmd.run(&ctx),
        Cmd::Bench(cmd) => cmd.run(&ctx),
    }
}
