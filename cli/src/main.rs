//! `ramp`: parse the command line and dispatch. Every command lives in [`ramp::cmd`].

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = ramp::Cli::parse();
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints the whole context chain on one line: "what we did: why it failed".
            eprintln!("ramp: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
