//! The library's one error type: every variant says which file, line or record broke.

use std::path::Path;

/// Result with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, with enough context for the user to find it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or device could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A text line did not have the expected form.
    #[error("{path}:{line}: expected {expected}, found {found}")]
    Parse {
        path: String,
        line: u64,
        expected: String,
        found: String,
    },
    /// A record of a binary file (MCAP message, bag record) was unusable.
    #[error("{path}: {channel} record {record}: {message}")]
    Record {
        path: String,
        channel: String,
        record: u64,
        message: String,
    },
    /// A whole file is unusable (wrong format, missing channel, …).
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// A command-line parameter, or parameters together, that cannot work.
    #[error("{parameter}: {message}")]
    Parameter { parameter: String, message: String },
    /// A coordinate reference system PROJ or GDAL cannot use, or a point it cannot take.
    #[error("CRS {crs}: {message}")]
    Crs { crs: String, message: String },
    /// What a stage was given cannot support it (nothing to adjust, no fixes, a graph not
    /// connected to its datum); the stage names the file (see [`Error::in_file`]).
    #[error("{stage}: {message}")]
    Data {
        stage: &'static str,
        message: String,
    },
    /// A device (pseudo-terminal, signal handler) could not be set up.
    #[error("{device}: {message}")]
    Device { device: String, message: String },
    /// A library failed where no input is at fault (serialising, compressing, drawing,
    /// factorising): a defect to report.
    #[error("{library}: {message}")]
    Library {
        library: &'static str,
        message: String,
    },
}

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }

    pub fn file(path: impl Into<String>, message: impl Into<String>) -> Self {
        Error::File {
            path: path.into(),
            message: message.into(),
        }
    }

    pub fn parameter(parameter: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Parameter {
            parameter: parameter.into(),
            message: message.into(),
        }
    }

    pub fn crs(crs: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Crs {
            crs: crs.into(),
            message: message.into(),
        }
    }

    pub fn data(stage: &'static str, message: impl Into<String>) -> Self {
        Error::Data {
            stage,
            message: message.into(),
        }
    }

    pub fn device(device: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Device {
            device: device.into(),
            message: message.into(),
        }
    }

    pub fn library(library: &'static str, message: impl std::fmt::Display) -> Self {
        Error::Library {
            library,
            message: message.to_string(),
        }
    }

    pub fn parse(
        path: impl Into<String>,
        line: u64,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        Error::Parse {
            path: path.into(),
            line,
            expected: expected.into(),
            found: shortened(&found.into()),
        }
    }

    /// The error as about the file `path`: what an algorithm says of its input (which
    /// names no file) gets `path`; the others already name theirs or are not about it.
    pub fn in_file(self, path: &str) -> Self {
        match self {
            Error::Data { stage, message } => Error::file(path, format!("{stage}: {message}")),
            other => other,
        }
    }

    /// A stage's error as another stage that called it reports it: the data of `georef`,
    /// not of `adjust`, when georef runs adjust's algorithm.
    pub fn for_stage(self, stage: &'static str) -> Self {
        match self {
            Error::Data { message, .. } => Error::Data { stage, message },
            other => other,
        }
    }

    /// A data error with what to do about it added, where the caller knows the choice
    /// (a flag) that led to it and the message's author does not.
    pub fn with_hint(self, hint: &str) -> Self {
        match self {
            Error::Data { stage, message } => Error::Data {
                stage,
                message: format!("{message}; {hint}"),
            },
            other => other,
        }
    }

    /// Whether this is a closed pipe on output, which a Unix tool treats as success.
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::BrokenPipe)
    }
}

/// How much of an offending line an error quotes: enough to recognise it, never a whole
/// megabyte line on a terminal.
const QUOTED_CHARS: usize = 80;

/// `text` cut to [`QUOTED_CHARS`] characters, with `…` where it was cut.
pub fn shortened(text: &str) -> String {
    match text.char_indices().nth(QUOTED_CHARS) {
        None => text.to_string(),
        Some((cut, _)) => format!("{}…", &text[..cut]),
    }
}
