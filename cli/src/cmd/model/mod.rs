//! `ramp model …`: tools around the vehicle model of paper §II.

pub mod eval;

use clap::Subcommand;

/// Subcommands of `ramp model`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate tire forces and state derivatives for JSON-lines cases read on stdin.
    #[command(long_about = eval::LONG_ABOUT)]
    Eval(eval::Args),
}

impl Command {
    /// Run the chosen subcommand.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Self::Eval(a) => eval::run(a),
        }
    }
}
