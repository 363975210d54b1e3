//! `stopgo info`: a one-screen summary of a survey file, like `gdalinfo` or `mcap info`.

use crate::Outcome;
use crate::cli::Context;
use clap::Args;
use stopgo::io::Input;
use stopgo::io::mcap::SurveyFile;
use stopgo::summary::Summary;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo info survey.mcap\n  \
    stopgo info --json adjusted.mcap | jq .provenance\n  \
    stopgo ingest raw/*.log | stopgo info -")]
pub struct InfoArgs {
    /// Survey file (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(ctx: &Context, args: InfoArgs) -> anyhow::Result<Outcome> {
    let file = SurveyFile::read(&Input::from_arg(&args.input))?;
    let summary = Summary::of(&file)?;
    let text = if args.json {
        serde_json::to_string_pretty(&summary)? + "\n"
    } else {
        summary.to_text()
    };
    use std::io::Write;
    std::io::stdout()
        .lock()
        .write_all(text.as_bytes())
        .map_err(|e| stopgo::Error::io("<stdout>", e))?;
    if let Some(t) = &file.truncated {
        ctx.warn(&format!("{}: {t}", file.source));
        return Ok(Outcome::LostData);
    }
    Ok(Outcome::Ok)
}
