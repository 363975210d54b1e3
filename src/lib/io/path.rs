//! Where a stage reads from and writes to: a path or a standard stream, and atomic output.

use crate::error::{Error, Result};
use std::fmt;
use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};

/// An input: a file, or standard input for `-`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    Stdin,
    Path(PathBuf),
}

impl Input {
    /// `-` means standard input.
    pub fn from_arg(arg: &str) -> Self {
        if arg == "-" {
            Input::Stdin
        } else {
            Input::Path(PathBuf::from(arg))
        }
    }

    /// The whole input as bytes.
    pub fn read_all(&self) -> Result<Vec<u8>> {
        let mut buf = Vec::new();
        match self {
            Input::Stdin => {
                std::io::stdin()
                    .lock()
                    .read_to_end(&mut buf)
                    .map_err(|e| Error::io("<stdin>", e))?;
            }
            Input::Path(p) => buf = std::fs::read(p).map_err(|e| Error::io(p, e))?,
        }
        Ok(buf)
    }

    /// The name used in messages and provenance.
    pub fn name(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Input::Stdin => f.write_str("<stdin>"),
            Input::Path(p) => write!(f, "{}", p.display()),
        }
    }
}

/// An output: a file, written atomically, or standard output for `-`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    Stdout,
    Path(PathBuf),
}

impl Output {
    pub fn from_arg(arg: &str) -> Self {
        if arg == "-" {
            Output::Stdout
        } else {
            Output::Path(PathBuf::from(arg))
        }
    }

    /// Whether this output is a terminal (binary data would garble it).
    pub fn is_terminal(&self) -> bool {
        matches!(self, Output::Stdout) && std::io::stdout().is_terminal()
    }

    /// Refuses to overwrite one of the inputs: a stage never modifies what it reads.
    pub fn check_not_input(&self, inputs: &[&Path]) -> Result<()> {
        let Output::Path(out) = self else {
            return Ok(());
        };
        let Ok(out_canon) = out.canonicalize() else {
            return Ok(()); // does not exist yet, so it is no input
        };
        for input in inputs {
            if input.canonicalize().is_ok_and(|c| c == out_canon) {
                return Err(Error::Invalid(format!(
                    "{}: the output would overwrite an input; choose another output path",
                    out.display()
                )));
            }
        }
        Ok(())
    }

    /// Refuses two outputs of one run that name the same file: the later would overwrite
    /// the earlier. Standard output may appear once too.
    pub fn check_distinct(outputs: &[&Output]) -> Result<()> {
        let key = |o: &Output| match o {
            Output::Stdout => None,
            Output::Path(p) => Some(
                p.canonicalize()
                    .or_else(|_| std::path::absolute(p))
                    .unwrap_or_else(|_| p.clone()),
            ),
        };
        for (k, a) in outputs.iter().enumerate() {
            if let Some(b) = outputs[..k].iter().find(|b| key(a) == key(b)) {
                return Err(Error::Invalid(format!(
                    "{b}: given as two outputs; choose distinct output paths"
                )));
            }
        }
        Ok(())
    }

    /// Writes `bytes` whole: a file through a temporary sibling renamed into place, so a
    /// failed run leaves no half-written file; standard output in one write.
    pub fn write_atomic(&self, bytes: &[u8]) -> Result<()> {
        match self {
            Output::Stdout => {
                let mut out = std::io::stdout().lock();
                out.write_all(bytes)
                    .and_then(|()| out.flush())
                    .map_err(|e| Error::io("<stdout>", e))
            }
            Output::Path(path) => write_file_atomic(path, bytes),
        }
    }
}

impl fmt::Display for Output {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Output::Stdout => f.write_str("<stdout>"),
            Output::Path(p) => write!(f, "{}", p.display()),
        }
    }
}

/// Writes a file through a temporary sibling and a rename.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temporary_sibling(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// A hidden name beside `path`, unique to this process.
pub fn temporary_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}
