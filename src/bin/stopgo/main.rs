//! The `stopgo` command: parses the command line, runs one subcommand, maps the outcome to
//! the exit-code contract (0 ok, 1 error, 2 usage, 3 finished with data dropped or a
//! tolerance exceeded; a closed output pipe is success).

mod cli;
mod cmd;

use clap::Parser;
use std::process::ExitCode;

/// How a subcommand ended.
pub enum Outcome {
    Ok,
    /// Finished, but data were dropped or a tolerance was exceeded.
    LostData,
}

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    // Before any output exists: an interrupt then removes the temporaries of this run.
    if let Err(e) = stopgo::io::path::install_interrupt_handler() {
        eprintln!("warning: {e}");
    }
    let ctx = cli::Context::from(&cli.global);
    if let Some(n) = cli.global.threads {
        // Only fails if a pool exists already, which cannot happen this early.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
    match cmd::dispatch(&ctx, cli.command) {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::LostData) => ExitCode::from(3),
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", chain(&e));
            ExitCode::from(1)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<stopgo::Error>()
            .is_some_and(stopgo::Error::is_broken_pipe)
            || c.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The error and its causes as one line.
fn chain(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for c in e.chain() {
        let s = c.to_string();
        // thiserror's `{source}` already prints the cause inside the message.
        if !parts.last().is_some_and(|p| p.ends_with(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}
