//! `facetwin model build|check`: a robot description into MJCF, and a loaded model's tables.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_mjcf::actuators::ACTUATORS;
use facetwin_mjcf::{Description, GENERATED_DIR};

use crate::args::ModelArg;
use crate::context::RunContext;

#[derive(Subcommand)]
pub enum ModelCmd {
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

impl ModelCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        match self {
            ModelCmd::Build { description, out } => {
                let desc = match description {
                    Some(p) => Description::from_file(&p)?,
                    None => Description::embedded(),
                };
                let m = facetwin_mjcf::generate(&desc)?;
                m.write_to(&out)?;
                println!(
                    "wrote {} files to {} (physics vertices {}, render vertices {}, hash {})",
                    m.files.len(),
                    out.display(),
                    m.physics_vertices,
                    m.render_vertices,
                    &m.model_hash[..16]
                );
            }
            ModelCmd::Check { model } => {
                let sim = ctx.load(&model)?;
                let m = sim.model().ffi();
                println!(
                    "{:>3}  {:<22} {:>4}  {:>10} {:>10} {:>8}  {:<5} {:>12}",
                    "#", "name", "node", "min", "max", "neutral", "unit", "SI/step"
                );
                for a in ACTUATORS.iter() {
                    println!(
                        "{:>3}  {:<22} {:>4}  {:>10.4} {:>10.4} {:>8.2}  {:<5} {:>12.3e}",
                        a.index,
                        a.name,
                        a.node_id(),
                        a.min_si,
                        a.max_si,
                        a.neutral,
                        a.motion.unit(),
                        a.si_per_step()
                    );
                }
                println!(
                    "joints {}  dofs {}  bodies {}  equality constraints {}  tendons {}",
                    m.njnt, m.nv, m.nbody, m.neq, m.ntendon
                );
                println!(
                    "skin: flex vertices {}  render vertices {}  render faces {}",
                    m.nflexvert,
                    sim.skin_vertex_count(),
                    sim.skin_faces().len()
                );
            }
        }
        Ok(())
    }
}
