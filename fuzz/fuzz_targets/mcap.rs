//! The survey reader every stage starts with, and the decoding of its channels.
#![no_main]

use libfuzzer_sys::fuzz_target;
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::model::{Constraint, Features, PoseRecord, Station};

fuzz_target!(|data: &[u8]| {
    if let Ok(survey) = SurveyFile::from_bytes("fuzz", data) {
        let _ = survey.decode::<Station>(topics::STATIONS);
        let _ = survey.decode::<Features>(topics::FEATURES);
        let _ = survey.decode::<Constraint>(topics::CONSTRAINTS);
        let _ = survey.decode::<PoseRecord>(topics::POSES);
        let _ = survey.provenance();
    }
});
