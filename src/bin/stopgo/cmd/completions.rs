//! Shell completions and man pages, generated from the same clap definitions.

use crate::Outcome;
use clap::{Args, CommandFactory};
use std::path::PathBuf;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo completions bash > /etc/bash_completion.d/stopgo\n  \
    stopgo completions zsh > ~/.zfunc/_stopgo")]
pub struct CompletionsArgs {
    /// The shell.
    pub shell: clap_complete::Shell,
}

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo man target/man\n  \
    man target/man/stopgo-info.1")]
pub struct ManArgs {
    /// Directory for the `.1` files (created if missing).
    pub dir: PathBuf,
}

pub fn run(args: CompletionsArgs) -> anyhow::Result<Outcome> {
    let mut cmd = crate::cli::Cli::command();
    clap_complete::generate(args.shell, &mut cmd, "stopgo", &mut std::io::stdout());
    Ok(Outcome::Ok)
}

pub fn man(args: ManArgs) -> anyhow::Result<Outcome> {
    std::fs::create_dir_all(&args.dir).map_err(|e| stopgo::Error::io(&args.dir, e))?;
    clap_mangen::generate_to(crate::cli::Cli::command(), &args.dir)
        .map_err(|e| stopgo::Error::io(&args.dir, e))?;
    Ok(Outcome::Ok)
}
