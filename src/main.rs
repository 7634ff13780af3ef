//! The `gaze` binary: parse the command line, dispatch to `commands::<name>::run`, and map
//! the outcome to an exit code (0 success, 1 failure, 2 bad usage or input, 3 completed
//! with data lost; docs/architecture.md §6).

use std::process::ExitCode;

use clap::Parser;
use gaze::commands::{self, Cli, Context};

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.only_reads() {
        commands::end_on_closed_stdout();
    }
    let ctx = Context::from_process();
    match commands::dispatch(&ctx, cli.command) {
        Ok(outcome) => outcome.exit_code(),
        Err(error) => {
            eprintln!("gaze: error: {}", commands::error_message(&error));
            commands::exit_code_for(&error)
        }
    }
}
