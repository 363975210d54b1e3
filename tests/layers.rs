//! The layering rule of ARCHITECTURE.md, read from the library's own paths: `model` is
//! plain data and names nothing above it; `io` (formats) and `algo` (estimation) build on
//! `model` and never on each other; `report` (presentation) may draw on both; `stage`
//! and the commands on everything.

use std::path::{Path, PathBuf};

/// The top-level modules each layer may name besides its own.
fn allowed(layer: &str) -> Option<&'static [&'static str]> {
    Some(match layer {
        "model" => &["error"],
        "io" => &["model", "error", "geo"],
        "algo" => &["model", "error", "geo"],
        "capture" => &["io", "model", "error"],
        "report" => &["algo", "io", "model", "error", "geo"],
        "geo" => &["error"],
        "error" => &[],
        // The crate root and the stage plumbing tie the layers together.
        "lib" | "stage" | "summary" => return None,
        _ => &[],
    })
}

/// The module path of a file under `src/lib`: `io/mcap/read.rs` is `[io, mcap, read]`,
/// a `mod.rs` its folder's.
fn module_path(relative: &Path) -> Vec<String> {
    let mut parts: Vec<String> = relative
        .iter()
        .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts
}

/// The crate's top-level modules a piece of code names, by `crate::` paths and by
/// `super::` chains that climb to the crate root. Comment lines are left out.
fn named_tops(module: &[String], text: &str) -> Vec<(usize, String)> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("//") {
            continue;
        }
        for (at, _) in line.match_indices("crate::") {
            out.push((k + 1, ident(&line[at + "crate::".len()..])));
        }
        for (at, _) in line.match_indices("super::") {
            // Only the first `super::` of a chain: count it and the ones that follow.
            if line[..at].ends_with("super::") {
                continue;
            }
            let mut rest = &line[at..];
            let mut levels = 0;
            while let Some(r) = rest.strip_prefix("super::") {
                levels += 1;
                rest = r;
            }
            // A `mod.rs` is its folder's module; a file's parent is one level up.
            if levels == module.len() {
                out.push((k + 1, ident(rest)));
            }
        }
    }
    out
}

/// The rule broken by one file, as "file:line names top".
fn violations(relative: &Path, text: &str) -> Vec<String> {
    let module = module_path(relative);
    let layer = module.first().cloned().unwrap_or_default();
    let Some(allowed) = allowed(&layer) else {
        return Vec::new();
    };
    named_tops(&module, text)
        .into_iter()
        .filter(|(_, top)| *top != layer && !allowed.contains(&top.as_str()))
        .map(|(line, top)| format!("{}:{line} ({layer}) names {top}", relative.display()))
        .collect()
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src/lib is readable") {
        let path = entry.expect("directory entry").path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// What `check` finds in each source file under `dir` (at least `at_least` of them), by
/// its path relative to `dir` and its text.
fn broken_in(
    dir: &str,
    at_least: usize,
    check: impl Fn(&Path, &str) -> Vec<String>,
) -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files = Vec::new();
    sources(&root, &mut files);
    files.sort();
    assert!(
        files.len() >= at_least,
        "the sources of {dir} were not found"
    );
    files
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).expect("source is UTF-8");
            check(f.strip_prefix(&root).expect("under its folder"), &text)
        })
        .collect()
}

#[test]
fn every_library_module_names_only_the_layers_below_it() {
    let broken = broken_in("src/lib", 50, violations);
    assert!(
        broken.is_empty(),
        "imports against the layers (ARCHITECTURE.md):\n{}",
        broken.join("\n")
    );
}

#[test]
fn the_layer_check_sees_crate_paths_and_super_chains_that_leave_the_layer() {
    let read = Path::new("io/mcap/read.rs");
    assert_eq!(
        violations(read, "use crate::algo::grid::Grid;\n"),
        ["io/mcap/read.rs:1 (io) names algo"]
    );
    assert_eq!(
        violations(
            read,
            "// use crate::algo::grid::Grid;\nlet g = super::super::super::algo::grid::build();\n"
        ),
        ["io/mcap/read.rs:2 (io) names algo"]
    );
    // Within the layer, or down to model: nothing to say.
    assert!(
        violations(
            read,
            "use super::super::raster::x;\nuse crate::model::Scan;\n"
        )
        .is_empty()
    );
    assert_eq!(
        violations(
            Path::new("algo/plan/mod.rs"),
            "use super::super::io::raster::Thresholds;\n"
        ),
        ["algo/plan/mod.rs:1 (algo) names io"]
    );
    assert!(violations(Path::new("stage.rs"), "use crate::algo::x;\n").is_empty());
}

/// Lines of the commands' sources (src/bin) that do a stage's work: name a channel,
/// decode one, or run a stage from a closure of their own instead of a `stage` module.
fn stage_work_in_commands(text: &str) -> Vec<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with("//"))
        .filter(|(_, l)| {
            l.contains("topics::")
                || l.contains(".decode(")
                || l.contains(".decode::<")
                || (l.contains("run_stage(") && l.contains('|'))
        })
        .map(|(k, _)| k + 1)
        .collect()
}

#[test]
fn the_commands_leave_the_channels_to_the_stages() {
    let broken = broken_in("src/bin", 10, |file, text| {
        stage_work_in_commands(text)
            .into_iter()
            .map(|line| format!("src/bin/{}:{line}", file.display()))
            .collect()
    });
    assert!(
        broken.is_empty(),
        "a command doing a stage's work (ARCHITECTURE.md, \"The way through the code\"):\n{}",
        broken.join("\n")
    );
}

#[test]
fn the_command_check_sees_channels_decoding_and_closures() {
    let text = "use stopgo::io::mcap::topics;\n\
                let s: Vec<Station> = survey.decode(topics::STATIONS)?;\n\
                let h = survey.decode::<GnssHeading>(&t)?;\n\
                let (r, o) = run_stage(&input, &output, side, spec, |survey| {\n\
                let (r, o) = run_stage(&input, &output, side, &params)?;\n\
                // survey.decode(topics::STATIONS) in a comment\n";
    assert_eq!(stage_work_in_commands(text), [2, 3, 4]);
}
