//! Where a stage reads from and writes to: a path or a standard stream, and atomic output.

use crate::error::{Error, Result};
use std::fmt;
use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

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

/// The files one run reads and writes, declared before anything is read or written: an
/// output that names an input, or two outputs that name one file, would destroy data, so
/// [`Files::check`] refuses them while nothing is lost. Paths are compared after
/// resolving symlinks and `..`, so two spellings of one file are one file.
#[derive(Debug, Clone, Default)]
pub struct Files {
    inputs: Vec<PathBuf>,
    outputs: Vec<Output>,
}

impl Files {
    pub fn new() -> Self {
        Files::default()
    }

    /// A file the run reads.
    pub fn reads(mut self, path: impl AsRef<Path>) -> Self {
        self.inputs.push(path.as_ref().to_path_buf());
        self
    }

    /// An input given on the command line (standard input is no file).
    pub fn reads_input(self, input: &Input) -> Self {
        match input {
            Input::Path(p) => self.reads(p),
            Input::Stdin => self,
        }
    }

    /// A file (or standard output) the run writes.
    pub fn writes(mut self, output: &Output) -> Self {
        self.outputs.push(output.clone());
        self
    }

    /// A file the run writes, by path.
    pub fn writes_path(self, path: impl AsRef<Path>) -> Self {
        self.writes(&Output::Path(path.as_ref().to_path_buf()))
    }

    /// A file the run reads, when the option naming it was given.
    pub fn reads_if(self, path: Option<impl AsRef<Path>>) -> Self {
        match path {
            Some(p) => self.reads(p),
            None => self,
        }
    }

    /// A file the run writes, when the option naming it was given.
    pub fn writes_if(self, path: Option<impl AsRef<Path>>) -> Self {
        match path {
            Some(p) => self.writes_path(p),
            None => self,
        }
    }

    /// Refuses an output that is an input or another output.
    ///
    /// # Errors
    /// Naming the output and the file it would overwrite.
    pub fn check(&self) -> Result<()> {
        let empty = |p: &Path| p.as_os_str().is_empty();
        if self.inputs.iter().any(|p| empty(p))
            || self
                .outputs
                .iter()
                .any(|o| matches!(o, Output::Path(p) if empty(p)))
        {
            return Err(Error::parameter(
                "\"\"",
                "an empty file name; name a file, or `-` for a standard stream",
            ));
        }
        let inputs: Vec<(PathBuf, &PathBuf)> =
            self.inputs.iter().map(|p| (identity(p), p)).collect();
        let outputs: Vec<(Option<PathBuf>, &Output)> = self
            .outputs
            .iter()
            .map(|o| match o {
                Output::Stdout => (None, o),
                Output::Path(p) => (Some(identity(p)), o),
            })
            .collect();
        for (k, (key, output)) in outputs.iter().enumerate() {
            if let Some(key) = key
                && let Some((_, input)) = inputs.iter().find(|(i, _)| i == key)
            {
                return Err(Error::parameter(
                    output.to_string(),
                    format!(
                        "the output would overwrite the input {}; choose another output path",
                        input.display()
                    ),
                ));
            }
            if let Some((_, earlier)) = outputs[..k].iter().find(|(e, _)| e == key) {
                return Err(Error::parameter(
                    output.to_string(),
                    format!(
                        "given as two outputs (also as {earlier}); choose distinct output paths"
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Whether two paths name one file (after symlinks, `.` and `..`).
pub fn same_file(a: &Path, b: &Path) -> bool {
    identity(a) == identity(b)
}

/// What a path names, for comparing: the file it resolves to when it exists, else its
/// resolved directory and its name.
fn identity(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    match (absolute.parent(), absolute.file_name()) {
        (Some(dir), Some(name)) => dir
            .canonicalize()
            .map_or_else(|_| absolute.clone(), |d| d.join(name)),
        _ => absolute,
    }
}

/// Writes a file through a temporary sibling and a rename.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_files_atomic(&[(path.to_path_buf(), bytes)])
}

/// Writes several files whole: each through its temporary, and the renames only once all
/// are written, so a failure leaves none of them new.
pub fn write_files_atomic(files: &[(PathBuf, &[u8])]) -> Result<()> {
    let mut written = Vec::with_capacity(files.len());
    for (path, bytes) in files {
        let tmp = Temporary::beside(path, None);
        let mut f = std::fs::File::create(tmp.path()).map_err(|e| Error::io(path, e))?;
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(|e| Error::io(path, e))?;
        written.push((tmp, path));
    }
    written
        .into_iter()
        .try_for_each(|(tmp, path)| tmp.commit(path))
}

/// Temporary files of this process that exist now: what an interrupt removes.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Set by a command that ends itself cleanly on an interrupt (`capture` closes its
/// recording) instead of exiting at once.
static STOP_REQUEST: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Exit code of a run ended by SIGINT, SIGTERM or SIGHUP (128 + SIGINT, as shells report).
pub const INTERRUPTED_EXIT: i32 = 130;

/// Catches SIGINT, SIGTERM and SIGHUP once for the process: the temporary files are
/// removed, then the process exits with [`INTERRUPTED_EXIT`], or, when a stop flag was
/// registered with [`stop_on_interrupt`], the flag is set and the command ends itself.
///
/// # Errors
/// When the handler cannot be installed.
pub fn install_interrupt_handler() -> Result<()> {
    ctrlc::set_handler(|| {
        remove_live_temporaries();
        match STOP_REQUEST.get() {
            Some(flag) => flag.store(true, Ordering::SeqCst),
            None => std::process::exit(INTERRUPTED_EXIT),
        }
    })
    .map_err(|e| Error::device("signal handler", format!("cannot catch interrupts: {e}")))
}

/// Makes an interrupt set `flag` instead of ending the process.
pub fn stop_on_interrupt(flag: Arc<AtomicBool>) {
    let _ = STOP_REQUEST.set(flag);
}

fn remove_live_temporaries() {
    let live = LIVE.lock().unwrap_or_else(|e| e.into_inner());
    for path in live.iter() {
        remove_with_journal(path);
    }
}

/// Removes a temporary and the `-journal` SQLite (GeoPackage) leaves beside it.
fn remove_with_journal(path: &Path) {
    let _ = std::fs::remove_file(path);
    let mut journal = path.as_os_str().to_owned();
    journal.push("-journal");
    let _ = std::fs::remove_file(PathBuf::from(journal));
}

/// A temporary file beside an output: hidden, named after the output and this process
/// (`.NAME.PID.tmp`), removed when dropped or interrupted unless committed.
///
/// Creating one also removes the temporaries of the same output that killed runs (whose
/// process is gone) left behind, so a SIGKILL's debris lasts until the next run.
#[derive(Debug)]
pub struct Temporary {
    path: PathBuf,
}

impl Temporary {
    /// A temporary for `target`, ending in `.tmp` or, for writers that choose their format
    /// by extension, in `.tmp.EXTENSION`.
    pub fn beside(target: &Path, extension: Option<&str>) -> Self {
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        remove_stale_temporaries(target, &name);
        let suffix = extension.map(|e| format!(".{e}")).unwrap_or_default();
        Self::at(target.with_file_name(format!(".{name}.{}.tmp{suffix}", std::process::id())))
    }

    /// A temporary at `path` exactly (the sibling files of a temporary shapefile).
    pub fn at(path: PathBuf) -> Self {
        LIVE.lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(path.clone());
        Temporary { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Moves the finished file to `target`.
    ///
    /// # Errors
    /// When the rename fails; the temporary is removed then.
    pub fn commit(self, target: &Path) -> Result<()> {
        std::fs::rename(&self.path, target).map_err(|e| Error::io(target, e))
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        // After a commit the file is gone from this name and only the journal may remain.
        remove_with_journal(&self.path);
        let mut live = LIVE.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(k) = live.iter().position(|p| *p == self.path) {
            live.swap_remove(k);
        }
    }
}

/// Removes `.NAME.PID.tmp*` beside `target` whose process no longer runs.
fn remove_stale_temporaries(target: &Path, name: &str) {
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let prefix = format!(".{name}.");
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else {
            continue;
        };
        let Some((pid, tail)) = rest.split_once('.') else {
            continue;
        };
        let ours = tail.starts_with("tmp") && pid.bytes().all(|b| b.is_ascii_digit());
        if ours && pid != std::process::id().to_string() && !process_runs(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Whether process `pid` exists (Linux and other systems with `/proc`; elsewhere stale
/// temporaries are kept, which is safe).
fn process_runs(pid: &str) -> bool {
    !Path::new("/proc/self").exists() || Path::new("/proc").join(pid).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The temporaries' tests share the process-wide registry: one runs at a time.
    static REGISTRY: Mutex<()> = Mutex::new(());

    fn live(path: &Path) -> bool {
        LIVE.lock().unwrap().iter().any(|p| p == path)
    }

    #[test]
    fn a_temporary_is_removed_unless_committed() {
        let _one = REGISTRY.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.gpkg");
        let tmp = Temporary::beside(&target, Some("gpkg"));
        let name = tmp
            .path()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert_eq!(name, format!(".out.gpkg.{}.tmp.gpkg", std::process::id()));
        std::fs::write(tmp.path(), b"half").unwrap();
        let journal = PathBuf::from(format!("{}-journal", tmp.path().display()));
        std::fs::write(&journal, b"sqlite").unwrap();
        let path = tmp.path().to_path_buf();
        assert!(live(&path));
        drop(tmp);
        assert!(!path.exists() && !journal.exists() && !live(&path));

        let tmp = Temporary::beside(&target, None);
        std::fs::write(tmp.path(), b"whole").unwrap();
        let path = tmp.path().to_path_buf();
        tmp.commit(&target).unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        assert!(!path.exists() && !live(&path));
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_and_others_kept() {
        let _one = REGISTRY.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("survey.mcap");
        // No Linux PID reaches 2^22 + 1 (pid_max's ceiling is 2^22).
        let dead = dir.path().join(".survey.mcap.4194305.tmp");
        let dead_shp = dir.path().join(".survey.mcap.4194305.tmp.dbf");
        let running = dir
            .path()
            .join(format!(".survey.mcap.{}.tmp", std::process::id()));
        let parent = dir.path().join(".survey.mcap.1.tmp"); // init always runs
        let other = dir.path().join(".other.mcap.4194305.tmp");
        for p in [&dead, &dead_shp, &running, &parent, &other] {
            std::fs::write(p, b"x").unwrap();
        }
        drop(Temporary::beside(&target, None));
        assert!(!dead.exists() && !dead_shp.exists());
        assert!(parent.exists() && other.exists());
    }

    #[test]
    fn files_refuse_an_output_that_is_an_input_under_any_spelling() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.mcap");
        std::fs::write(&input, b"x").unwrap();
        let link = dir.path().join("link.mcap");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        let dotted = dir.path().join("sub/../in.mcap");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        for spelling in [&input, &link, &dotted] {
            let e = Files::new().reads(&input).writes_path(spelling).check();
            assert!(e.unwrap_err().to_string().contains("overwrite the input"));
        }
        let new = dir.path().join("sub/../new.mcap");
        let e = Files::new()
            .reads(&input)
            .writes_path(dir.path().join("new.mcap"))
            .writes_path(&new)
            .check();
        assert!(e.unwrap_err().to_string().contains("two outputs"));
        let e = Files::new()
            .writes(&Output::Stdout)
            .writes(&Output::Stdout)
            .check();
        assert!(e.is_err(), "standard output given twice");
        Files::new()
            .reads(&input)
            .writes_path(dir.path().join("new.mcap"))
            .writes(&Output::Stdout)
            .check()
            .unwrap();
    }
}
