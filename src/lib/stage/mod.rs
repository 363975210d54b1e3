//! The stages, one module per subcommand that reads or makes a survey, and the frame they
//! run in: read a survey, copy what it does not replace, add its products and its
//! provenance, and write the result whole or not at all.
//!
//! A stage module knows the channels: it decodes what its algorithm needs, calls it, and
//! turns its outcome into products, warnings and side files. The commands above it only
//! turn arguments into the stage's parameters and print.

pub mod adjust;
pub mod compare;
pub mod export;
pub mod features;
pub mod georef;
pub mod grid;
pub mod ingest;
pub mod plan;
pub mod register;
pub mod simulate;

use crate::error::{Error, Result};
use crate::io::mcap::{
    PROVENANCE, Provenance, Record, SURVEY_METADATA, SurveyFile, SurveyWriter, topics,
};
use crate::io::{Files, Input, Output};
use serde::Serialize;
use std::collections::BTreeMap;

/// What a stage is and how it was called, for provenance.
#[derive(Debug, Clone)]
pub struct StageSpec {
    /// The stage's name (`features`, `register`, …).
    pub name: &'static str,
    /// Its parameters, as the `Params` struct serialises.
    pub parameters: serde_json::Value,
    /// Topics it replaces; a pattern ending in `/` replaces every topic under it.
    pub replaces: Vec<String>,
    /// Names of its input files.
    pub inputs: Vec<String>,
}

impl StageSpec {
    /// # Errors
    /// When the parameters do not serialise as JSON (a map with non-string keys).
    pub fn new(name: &'static str, parameters: &impl Serialize) -> Result<Self> {
        Ok(StageSpec {
            name,
            parameters: serde_json::to_value(parameters)
                .map_err(|e| Error::library("serde_json", format!("{name}'s parameters: {e}")))?,
            replaces: Vec::new(),
            inputs: Vec::new(),
        })
    }

    pub fn replacing(mut self, topics: &[&str]) -> Self {
        self.replaces = topics.iter().map(|t| t.to_string()).collect();
        self
    }

    pub fn inputs(mut self, inputs: Vec<String>) -> Self {
        self.inputs = inputs;
        self
    }

    fn replaces_topic(&self, topic: &str) -> bool {
        self.replaces.iter().any(|p| topics::matches(p, topic))
    }
}

/// One new message: topic, schema, log time and its JSON.
struct NewMessage {
    topic: String,
    schema: &'static str,
    log_time: u64,
    data: Vec<u8>,
}

/// What a stage produced.
#[derive(Default)]
pub struct Products {
    messages: Vec<NewMessage>,
    survey_metadata: BTreeMap<String, String>,
    /// Records the stage dropped (skipped, rejected); non-zero makes the exit code 3.
    pub dropped: u64,
    /// Things the user should know, printed on stderr.
    pub warnings: Vec<String>,
}

impl Products {
    pub fn new() -> Self {
        Products::default()
    }

    /// Adds a record on `topic`.
    pub fn push<T: Record>(&mut self, topic: &str, record: &T) -> Result<()> {
        let data = serde_json::to_vec(record).map_err(|e| {
            Error::library("serde_json", format!("cannot serialise {}: {e}", T::SCHEMA))
        })?;
        self.messages.push(NewMessage {
            topic: topic.to_string(),
            schema: T::SCHEMA,
            log_time: record.log_time(),
            data,
        });
        Ok(())
    }

    /// Adds records on `topic`.
    pub fn extend<'a, T: Record + 'a>(
        &mut self,
        topic: &str,
        records: impl IntoIterator<Item = &'a T>,
    ) -> Result<()> {
        records.into_iter().try_for_each(|r| self.push(topic, r))
    }

    /// Sets a survey-wide fact (`crs`, lever arms, …) in the `stopgo.survey` record.
    pub fn set_survey(&mut self, key: &str, value: impl Into<String>) {
        self.survey_metadata.insert(key.to_string(), value.into());
    }

    /// Number of messages produced so far.
    pub fn len(&self) -> usize {
        self.messages.len()
    }

    pub fn is_empty(&self) -> bool {
        self.messages.is_empty()
    }
}

/// How a stage's run ended, for the exit code.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StageReport {
    /// The input was cut short (what it had was used).
    pub input_truncated: bool,
    /// Records dropped by the stage.
    pub dropped: u64,
    pub warnings: Vec<String>,
    /// Messages the stage wrote.
    pub written: usize,
}

impl StageReport {
    /// Whether the run finished but lost data (exit code 3).
    pub fn lost_data(&self) -> bool {
        self.input_truncated || self.dropped > 0
    }
}

/// Builds the output survey: `input`'s channels and metadata that `spec` does not replace,
/// in their order, then the products, then the provenance record.
pub fn assemble(input: &SurveyFile, spec: &StageSpec, products: &Products) -> Result<Vec<u8>> {
    let mut w = SurveyWriter::new()?;
    let mut ids = Vec::with_capacity(input.channels.len());
    for c in &input.channels {
        ids.push(if spec.replaces_topic(&c.topic) {
            None
        } else {
            Some(w.copy_channel(c)?)
        });
    }
    for m in &input.messages {
        if let Some(id) = ids[m.channel] {
            w.write_raw(id, m.log_time, m.publish_time, &m.data)?;
        }
    }
    for m in &products.messages {
        let id = w.channel(&m.topic, m.schema)?;
        w.write_raw(id, m.log_time, m.log_time, &m.data)?;
    }
    for entry in &input.metadata {
        w.metadata(&entry.name, entry.map.clone())?;
    }
    if !products.survey_metadata.is_empty() {
        w.metadata(SURVEY_METADATA, products.survey_metadata.clone())?;
    }
    let provenance = Provenance::of(spec.name, spec.parameters.clone(), spec.inputs.clone());
    w.metadata(PROVENANCE, provenance.record())?;
    w.into_bytes()
}

/// A step from one survey to the next, given its parameters.
pub trait Stage {
    /// What the stage hands back besides its products, for the command to print or write.
    type Outcome;

    /// Its name, its parameters as provenance records them, and the topics it replaces.
    ///
    /// # Errors
    /// When the parameters do not serialise.
    fn spec(&self) -> Result<StageSpec>;

    /// Decodes what it needs from `survey`, runs its algorithm and returns the products.
    ///
    /// # Errors
    /// A channel that does not decode, or what the algorithm refuses.
    fn run(&self, survey: &SurveyFile) -> Result<(Products, Self::Outcome)>;
}

/// Runs `stage` on a survey file: reads `input`, writes `output` atomically, and hands back
/// what the stage made besides its products (its outcome, for the command to print or
/// write). `side` declares the other files the stage reads and writes (reports, parameter
/// files), checked with `input` and `output` before anything is read.
///
/// # Errors
/// Whatever the check, reading, the stage or writing returns; nothing is written then.
pub fn run_stage<S: Stage>(
    input: &Input,
    output: &Output,
    side: Files,
    stage: &S,
) -> Result<(StageReport, S::Outcome)> {
    let mut spec = stage.spec()?;
    side.reads_input(input).writes(output).check()?;
    let survey = SurveyFile::read(input)?;
    if spec.inputs.is_empty() {
        spec.inputs = vec![input.name()];
    }
    let mut report = StageReport::default();
    if let Some(why) = &survey.truncated {
        report.input_truncated = true;
        report.warnings.push(format!("{}: {why}", survey.source));
    }
    // What the algorithms report without a file is about this survey.
    let (products, outcome) = stage.run(&survey).map_err(|e| e.in_file(&survey.source))?;
    let bytes = assemble(&survey, &spec, &products)?;
    output.write_atomic(&bytes)?;
    report.dropped = products.dropped;
    report.written = products.messages.len();
    report.warnings.extend(products.warnings);
    Ok((report, outcome))
}

/// Writes a survey made from nothing but the products (a stage that starts from raw logs).
pub fn write_new(output: &Output, spec: &StageSpec, products: Products) -> Result<StageReport> {
    let bytes = assemble(&SurveyFile::empty("<new>"), spec, &products)?;
    output.write_atomic(&bytes)?;
    Ok(StageReport {
        input_truncated: false,
        dropped: products.dropped,
        written: products.messages.len(),
        warnings: products.warnings,
    })
}

/// Station ids as a short list: `3, 4, 7–12`.
pub fn id_list(ids: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < ids.len() {
        let mut e = k;
        while e + 1 < ids.len() && ids[e + 1] == ids[e] + 1 {
            e += 1;
        }
        parts.push(if e > k + 1 {
            format!("{}–{}", ids[k], ids[e])
        } else if e == k + 1 {
            format!("{}, {}", ids[k], ids[e])
        } else {
            ids[k].to_string()
        });
        k = e + 1;
    }
    parts.join(", ")
}

/// Writes `value` as pretty JSON with a final newline, whole or not at all.
///
/// # Errors
/// When it does not serialise or the file cannot be written.
pub fn write_json(path: &str, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::library("serde_json", format!("{path}: {e}")))?
        + "\n";
    crate::io::path::write_file_atomic(std::path::Path::new(path), text.as_bytes())
}
