//! One module per subcommand: its arguments, their conversion to library parameters, `run`.

pub mod adjust;
pub mod capture;
pub mod compare;
pub mod completions;
pub mod export;
pub mod features;
pub mod georef;
pub mod grid;
pub mod info;
pub mod ingest;
pub mod plan;
pub mod register;
pub mod simulate;

use crate::Outcome;
use crate::cli::{Command, Context};
use stopgo::io::Output;
use stopgo::stage::StageReport;

pub fn dispatch(ctx: &Context, command: Command) -> anyhow::Result<Outcome> {
    match command {
        Command::Simulate(a) => simulate::run(ctx, *a),
        Command::Ingest(a) => ingest::run(ctx, a),
        Command::Register(a) => register::run(ctx, a),
        Command::Info(a) => info::run(ctx, a),
        Command::Features(a) => features::run(ctx, a),
        Command::Adjust(a) => adjust::run(ctx, a),
        Command::Georef(a) => georef::run(ctx, a),
        Command::Grid(a) => grid::run(ctx, a),
        Command::Compare(a) => compare::run(ctx, a),
        Command::Export(a) => export::run(ctx, a),
        Command::Plan(a) => plan::run(ctx, a),
        Command::Capture(a) => capture::run(ctx, a),
        Command::Completions(a) => completions::run(a),
        Command::Man(a) => completions::man(a),
    }
}

/// Refuses to pour binary MCAP onto a terminal.
pub fn check_binary_output(output: &Output) -> anyhow::Result<()> {
    if output.is_terminal() {
        anyhow::bail!("refusing to write an MCAP survey to a terminal; give -o FILE or pipe it on");
    }
    Ok(())
}

/// Prints a stage's warnings and turns its report into an outcome.
pub fn finish(ctx: &Context, report: &StageReport) -> Outcome {
    for w in &report.warnings {
        ctx.warn(w);
    }
    if report.dropped > 0 {
        ctx.warn(&format!("{} records dropped", report.dropped));
    }
    if report.lost_data() {
        Outcome::LostData
    } else {
        Outcome::Ok
    }
}
