//! The subcommands, one file each: a clap struct (or a subcommand enum) and its `run`, which turns
//! the arguments into the libraries' option structs, calls them and prints what a user needs.

pub mod bench;
pub mod calibrate;
pub mod dataset;
pub mod detect;
pub mod edm;
pub mod emulate;
pub mod eval;
pub mod eval_expressions;
pub mod eval_perceived;
pub mod experiment;
pub mod faces;
pub mod fit;
pub mod generate;
pub mod identify;
pub mod imitate;
pub mod judge;
pub mod model;
pub mod pose;
pub mod sheet;
pub mod train;
pub mod view;
