//! The `ramp` command-line front end: experiments, model tools, plots and benchmarks.
//!
//! The commands live in this library ([`cmd`]) so that other crates' tests can run them
//! in-process; the binary (`src/main.rs`) only parses the arguments and calls
//! [`cmd::Command::run`]. Errors are `anyhow` here, at the edge: each names what was being
//! done, and the binary prints it and exits non-zero. [`plot`] holds the shared chart helpers.

// The subcommands' doc comments are clap's `--help` text, where a unit reads `[m]`; there
// rustdoc would take it for a link.
#[allow(rustdoc::broken_intra_doc_links)]
pub mod cmd;
pub mod plot;

use clap::Parser;

/// `ramp <command> [options]`.
#[derive(Debug, Parser)]
#[command(name = "ramp", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: cmd::Command,
}
