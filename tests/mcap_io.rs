//! The survey file: schemas, round trips, determinism, and damaged files.

use crate::util::*;
use stopgo::io::mcap::{SCHEMAS, SurveyFile, topics};
use stopgo::model::{GnssFix, Station};
use stopgo::stage::{Products, StageSpec, assemble};

#[test]
fn every_schema_file_compiles_and_is_registered() {
    let dir = repo("schemas");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut registered: Vec<String> = SCHEMAS.iter().map(|s| s.name.to_string()).collect();
    registered.sort();
    assert_eq!(on_disk, registered, "schemas/ and the registry differ");
    for s in SCHEMAS {
        let v: serde_json::Value = serde_json::from_str(s.text).unwrap();
        jsonschema::validator_for(&v).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        assert_eq!(v["title"], s.name, "title of {}", s.name);
    }
}

#[test]
fn every_message_written_validates_against_its_schema() {
    let file = SurveyFile::from_bytes("tiny", &tiny_survey()).unwrap();
    let schemas: std::collections::BTreeSet<&str> = file
        .channels
        .iter()
        .map(|c| c.schema_name.as_str())
        .collect();
    assert_eq!(
        schemas.len(),
        SCHEMAS.len(),
        "the fixture covers every schema"
    );
    validate_file(&file);
}

#[test]
fn schemas_reject_what_they_should() {
    let mut bad = serde_json::to_value(fix(5, "a", stopgo::model::FixQuality::Single)).unwrap();
    bad["latitude"] = serde_json::json!(91.0);
    assert!(validate("foxglove.LocationFix", &bad).is_err());
    bad["latitude"] = serde_json::json!(45.0);
    bad["quality"] = serde_json::json!("excellent");
    assert!(validate("foxglove.LocationFix", &bad).is_err());
}

#[test]
fn round_trip_keeps_every_record() {
    let bytes = tiny_survey();
    let file = SurveyFile::from_bytes("tiny", &bytes).unwrap();
    assert!(file.truncated.is_none());
    let stations: Vec<Station> = file.decode(topics::STATIONS).unwrap();
    assert_eq!(stations.len(), 2);
    assert_eq!(stations[1].scan.as_ref().unwrap().ranges.len(), 360);
    let scan = stations[0].scan.as_ref().unwrap();
    let expected = scan_for_check(scan.stamp_ns);
    assert_eq!(scan.ranges, expected.ranges);
    assert_eq!(scan.angle_step, expected.angle_step, "angle step exact");
    let gnss = file.gnss().unwrap();
    assert_eq!(gnss.keys().collect::<Vec<_>>(), ["scanner", "target"]);
    let fixes: &Vec<GnssFix> = &gnss["scanner"];
    assert_eq!(
        fixes[0],
        fix(fixes[0].stamp_ns, "scanner", fixes[0].quality)
    );
    // Copying through a stage that replaces nothing keeps every message byte for byte.
    let copy = assemble(
        &file,
        &StageSpec::new("noop", &()).unwrap(),
        &Products::new(),
    )
    .unwrap();
    let again = SurveyFile::from_bytes("copy", &copy).unwrap();
    assert_eq!(again.messages, file.messages);
    assert_eq!(again.channels, file.channels);
    assert_eq!(again.provenance().unwrap().len(), 2);
    assert_eq!(again.provenance().unwrap()[1].stage, "noop");
}

#[test]
fn provenance_reads_back_as_the_record_it_wrote_and_refuses_inputs_that_are_no_file_names() {
    use stopgo::io::mcap::{PROVENANCE, Provenance};
    let written = Provenance::of(
        "register",
        serde_json::json!({"d_area": 0.05, "pairs": "loops"}),
        vec!["a.mcap".into(), "b b.mcap".into()],
    );
    let survey = |record: std::collections::BTreeMap<String, String>| {
        let mut w = stopgo::io::mcap::SurveyWriter::new().unwrap();
        w.metadata(PROVENANCE, record).unwrap();
        SurveyFile::from_bytes("p.mcap", &w.into_bytes().unwrap()).unwrap()
    };
    let read = survey(written.record()).provenance().unwrap();
    assert_eq!(read, vec![written.clone()]);
    let mut bad = written.record();
    bad.insert("inputs".into(), r#"{"not": "a list"}"#.into());
    let e = survey(bad).provenance().unwrap_err().to_string();
    assert!(
        e.contains("p.mcap") && e.contains("`inputs` is not a list of file names"),
        "{e}"
    );
}

fn scan_for_check(stamp: u64) -> stopgo::model::Scan {
    stopgo::model::Scan {
        range_sigma: vec![0.002; 360],
        ..scan(stamp, 360)
    }
}

#[test]
fn same_input_same_bytes() {
    assert_eq!(tiny_survey(), tiny_survey());
    let file = SurveyFile::from_bytes("tiny", &tiny_survey()).unwrap();
    let spec = StageSpec::new("noop", &serde_json::json!({"k": 1}))
        .unwrap()
        .replacing(&["/gnss/"]);
    let a = assemble(&file, &spec, &Products::new()).unwrap();
    let b = assemble(&file, &spec, &Products::new()).unwrap();
    assert_eq!(a, b);
    let replaced = SurveyFile::from_bytes("a", &a).unwrap();
    assert!(
        replaced.topics_under("/gnss/").is_empty(),
        "replaced prefix dropped"
    );
}

#[test]
fn truncated_file_keeps_what_came_before_the_cut() {
    let bytes = tiny_survey();
    let full = SurveyFile::from_bytes("tiny", &bytes).unwrap();
    // Cut inside the summary: every message survives.
    let cut = &bytes[..bytes.len() - 40];
    let file = SurveyFile::from_bytes("cut", cut).unwrap();
    assert!(file.truncated.is_some());
    assert_eq!(file.messages.len(), full.messages.len());
    // Cut in the middle of the (only) chunk: nothing complete before it, still no error.
    let cut = &bytes[..bytes.len() / 2];
    let file = SurveyFile::from_bytes("cut", cut).unwrap();
    assert!(file.truncated.is_some());
}

#[test]
fn not_an_mcap_is_refused_with_its_name() {
    let e = SurveyFile::from_bytes("notes.txt", b"hello").unwrap_err();
    assert!(e.to_string().starts_with("notes.txt: not an MCAP"), "{e}");
    let e = SurveyFile::from_bytes("empty.mcap", b"").unwrap_err();
    assert!(e.to_string().contains("empty file"), "{e}");
}
