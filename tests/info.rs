//! `stopgo info`: golden output, pipes, and bad input through the real binary.

use crate::util::*;
use predicates::prelude::*;

fn fixture() -> std::path::PathBuf {
    repo("tests/fixtures/tiny.mcap")
}

#[test]
fn committed_fixture_is_the_generated_one() {
    let bytes = tiny_survey();
    if std::env::var_os("STOPGO_BLESS").is_some() {
        std::fs::write(fixture(), &bytes).unwrap();
    }
    assert_eq!(
        std::fs::read(fixture()).unwrap(),
        bytes,
        "STOPGO_BLESS=1 regenerates it"
    );
}

#[test]
fn text_summary_matches_golden() {
    let out = stopgo().arg("info").arg(fixture()).assert().success();
    let text = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    let text = text.replace(&fixture().display().to_string(), "tiny.mcap");
    golden("info-tiny.txt", &text);
}

#[test]
fn json_summary_matches_golden_and_has_the_keys() {
    let out = stopgo()
        .args(["info", "--json", "-"])
        .pipe_stdin(fixture())
        .unwrap()
        .assert()
        .success();
    let text = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(v["channels"].is_array());
    assert_eq!(v["stations"], 2);
    assert_eq!(v["scans"], 4);
    assert_eq!(v["time_span_s"], 22.0);
    assert!(v["crs"].is_null());
    assert_eq!(v["provenance"][0]["stage"], "ingest");
    assert_eq!(v["gnss"]["scanner"]["rtk-float"], 2);
    golden("info-tiny.json", &text);
}

#[test]
fn not_an_mcap_fails_with_file_name_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("notes.txt");
    std::fs::write(&p, "hello").unwrap();
    stopgo()
        .arg("info")
        .arg(&p)
        .assert()
        .code(1)
        .stderr(predicate::str::starts_with(format!(
            "error: {}: not an MCAP",
            p.display()
        )));
}

#[test]
fn missing_file_fails_with_its_name() {
    stopgo()
        .args(["info", "/nonexistent/survey.mcap"])
        .assert()
        .code(1)
        .stderr(predicate::str::contains(
            "/nonexistent/survey.mcap: No such file",
        ));
}

#[test]
fn truncated_file_is_summarised_with_a_warning_and_exit_3() {
    let bytes = tiny_survey();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.mcap");
    std::fs::write(&p, &bytes[..bytes.len() - 40]).unwrap();
    stopgo()
        .arg("info")
        .arg(&p)
        .assert()
        .code(3)
        .stdout(predicate::str::contains("Stations:  2"))
        .stderr(predicate::str::contains("warning:"));
}

/// A channel on a known topic with a schema that is not ours for it.
#[test]
fn unknown_schema_on_a_known_topic_is_named() {
    use stopgo::io::mcap::{ChannelInfo, SurveyWriter};
    let mut w = SurveyWriter::new().unwrap();
    let id = w
        .copy_channel(&ChannelInfo {
            topic: "/stations".into(),
            schema_name: "acme.Station".into(),
            schema_encoding: "jsonschema".into(),
            schema_data: b"{}".to_vec(),
            message_encoding: "json".into(),
            metadata: Default::default(),
        })
        .unwrap();
    w.write_raw(id, 0, 0, b"{}").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("odd.mcap");
    std::fs::write(&p, w.into_bytes().unwrap()).unwrap();
    stopgo()
        .arg("info")
        .arg(&p)
        .assert()
        .code(1)
        .stderr(predicate::str::contains(
            "channel /stations has schema 'acme.Station'",
        ));
}

/// A message that does not fit its schema is named by channel and record index.
#[test]
fn message_failing_its_schema_is_named_by_record() {
    use stopgo::io::mcap::{SurveyWriter, topics};
    let mut w = SurveyWriter::new().unwrap();
    w.write(topics::SCAN, &scan(0, 10)).unwrap();
    let id = w.channel(topics::SCAN, "foxglove.LaserScan").unwrap();
    w.write_raw(id, 1, 1, br#"{"timestamp":{"sec":0,"nsec":0}}"#)
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mcap");
    std::fs::write(&p, w.into_bytes().unwrap()).unwrap();
    stopgo()
        .arg("info")
        .arg(&p)
        .assert()
        .code(1)
        .stderr(predicate::str::contains(
            "/scan record 1: does not fit schema",
        ));
}

#[test]
fn broken_pipe_is_not_an_error() {
    // The reader closes its end before stopgo writes (stopgo waits for its slow stdin),
    // so the write meets a closed pipe; stopgo must still exit 0.
    let bin = assert_cmd::cargo::cargo_bin("stopgo");
    let script = format!(
        "(sleep 0.5; cat '{}') | '{}' info --json - | (exec 0<&-; sleep 1); echo ${{PIPESTATUS[1]}}",
        fixture().display(),
        bin.display()
    );
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(script)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "0");
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn help_lists_subcommands_and_examples() {
    stopgo()
        .arg("--help")
        .assert()
        .success()
        .stdout(predicate::str::contains("info"));
    stopgo()
        .args(["info", "--help"])
        .assert()
        .success()
        .stdout(predicate::str::contains("Examples:"));
}
