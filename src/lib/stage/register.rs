//! `register`: station-to-station transforms from the scans, with the priors the survey
//! offers → `/constraints` and `/scan_covariance`.

use super::{Products, Stage, StageSpec, id_list, write_json};
use crate::algo::adjust::survey::survey_problem;
use crate::algo::register::{self, PriorSource, Priors, prior};
use crate::error::Result;
use crate::io::g2o::Graph;
use crate::io::mcap::{SurveyFile, topics};
use crate::model::{GnssHeading, Odometry, Station};
use serde::Serialize;

/// The registration's parameters and where its priors come from, as provenance records
/// them.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    #[serde(flatten)]
    pub register: register::Params,
    /// Register without odometry or GNSS priors.
    pub no_prior: bool,
    /// The odometry's noise; `None`: its shape scaled to the survey's own matches.
    pub odometry_noise: Option<prior::NoiseModel>,
}

/// The stations registered, the network's outcome and the priors it was given.
pub struct Outcome {
    pub stations: Vec<Station>,
    pub network: register::Outcome,
    pub priors: Priors,
}

impl Stage for Params {
    type Outcome = Outcome;

    fn spec(&self) -> Result<StageSpec> {
        Ok(StageSpec::new("register", self)?
            .replacing(&[topics::CONSTRAINTS, topics::SCAN_COVARIANCE]))
    }

    fn run(&self, survey: &SurveyFile) -> Result<(Products, Outcome)> {
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let priors = self.priors(survey, &stations)?;
        let network = register::register(&stations, &priors, &self.register);
        let mut products = Products::new();
        products.extend(topics::CONSTRAINTS, &network.constraints)?;
        products.extend(topics::SCAN_COVARIANCE, &network.scan_covariances)?;
        network_warnings(&network, &mut products);
        Ok((
            products,
            Outcome {
                stations,
                network,
                priors,
            },
        ))
    }
}

impl Params {
    /// The priors the survey offers: its odometry, else its GNSS (the first antenna's
    /// positions, the second's or the headings for the heading), else none.
    fn priors(&self, survey: &SurveyFile, stations: &[Station]) -> Result<Priors> {
        let odometry: Vec<Odometry> = survey.decode(topics::ODOM)?;
        let gnss = survey.gnss()?;
        Ok(if self.no_prior {
            Priors::none(stations.len())
        } else if !odometry.is_empty() {
            Priors {
                poses: prior::odometry_poses(stations, &odometry),
                source: PriorSource::Odometry,
                noise: self.odometry_noise.clone(),
            }
        } else if let Some((antenna, fixes)) = gnss.iter().next() {
            let headings: Vec<GnssHeading> = survey.decode(&topics::gnss_heading(antenna))?;
            let target = gnss.iter().nth(1).map(|(_, f)| f.as_slice());
            Priors {
                poses: prior::gnss_poses(stations, fixes, target, &headings),
                source: PriorSource::Gnss,
                noise: None,
            }
        } else {
            Priors::none(stations.len())
        })
    }
}

/// A network in several blocks (which, and between which stations a new set-up would
/// join them: data dropped from the datum's frame) and stations placed two ways.
fn network_warnings(outcome: &register::Outcome, products: &mut Products) {
    if outcome.blocks > 1 {
        let blocks: Vec<String> = (0..outcome.blocks)
            .map(|b| {
                let ids: Vec<u32> = outcome
                    .stations
                    .iter()
                    .filter(|s| s.block == b)
                    .map(|s| s.station)
                    .collect();
                format!("[{}]", id_list(&ids))
            })
            .collect();
        // Where the trolley went from one block to another: a station set up between
        // the two would see what both saw.
        let crossings: Vec<String> = outcome
            .stations
            .windows(2)
            .filter(|w| w[0].block != w[1].block)
            .map(|w| format!("{}–{}", w[0].station, w[1].station))
            .collect();
        products.warnings.push(format!(
            "the network falls into {} blocks that share no frame: {} (adjust holds each on its own); a station set up between stations {} would join them",
            outcome.blocks,
            blocks.join(" "),
            crossings.join(", ")
        ));
        products.dropped = outcome.stations.iter().filter(|s| s.block != 0).count() as u64;
    }
    let ambiguous: Vec<u32> = outcome
        .stations
        .iter()
        .filter(|s| s.ambiguous)
        .map(|s| s.station)
        .collect();
    if !ambiguous.is_empty() {
        products.warnings.push(format!(
            "stations {} could be placed two ways; the larger agreeing set was taken",
            id_list(&ambiguous)
        ));
    }
}

/// Writes the constraints as measured as a g2o pose graph: the format has no place for
/// what their scans share.
///
/// # Errors
/// When the constraints do not make a pose graph or the file cannot be written.
pub fn write_g2o(path: &str, outcome: &Outcome) -> Result<()> {
    let graph = survey_problem(
        &outcome.stations,
        &outcome.network.constraints,
        &[],
        &[],
        None,
    )?;
    let ids: Vec<u32> = outcome.stations.iter().map(|s| s.id).collect();
    let g = Graph::from_problem(&ids, &graph.problem);
    crate::io::path::write_file_atomic(
        std::path::Path::new(path),
        g.to_text(&graph.problem.poses).as_bytes(),
    )
}

/// Writes the network as JSON: each station's block and the constraints that hold it,
/// every rejected pair and hypothesis with why.
///
/// # Errors
/// When the file cannot be written.
pub fn write_report(path: &str, outcome: &Outcome) -> Result<()> {
    let n = &outcome.network;
    write_json(
        path,
        &serde_json::json!({
            "stations": n.stations,
            "blocks": n.blocks,
            "pairs_tried": n.pairs_tried,
            "constraints": n.constraints.len(),
            "odometry_noise": n.noise,
            "rejected": n.rejected,
        }),
    )
}

/// The one line `-v` prints: stations, pairs, constraints, blocks, what failed, the
/// stations held by one constraint, and the priors with their noise.
pub fn summary(outcome: &Outcome, params: &Params, reported: bool) -> String {
    let network = &outcome.network;
    let single: Vec<u32> = network
        .stations
        .iter()
        .filter(|s| s.block == 0 && s.constraints == 1)
        .map(|s| s.station)
        .collect();
    let (failed, contradicted): (Vec<_>, Vec<_>) = network
        .rejected
        .iter()
        .partition(|r| r.stage == "registration");
    format!(
        "register: {} stations, {} pairs tried, {} constraints, {} block{}; {} pairs gave no pose, {} hypotheses rejected by the network{}; {} station{} held by one constraint{}; priors from {}{}",
        outcome.stations.len(),
        network.pairs_tried,
        network.constraints.len(),
        network.blocks,
        if network.blocks == 1 { "" } else { "s" },
        failed.len(),
        contradicted.len(),
        if reported {
            " (listed in --report)"
        } else {
            ""
        },
        single.len(),
        if single.len() == 1 { "" } else { "s" },
        if single.is_empty() {
            String::new()
        } else {
            format!(" ({})", id_list(&single))
        },
        match outcome.priors.source {
            PriorSource::None => "none",
            PriorSource::Gnss => "GNSS",
            PriorSource::Odometry => "odometry",
        },
        match &network.noise {
            Some(n) if params.odometry_noise.is_none() => format!(
                " (noise estimated: σ_xy {:.3} m + {:.3}·d, σ_θ {:.4} rad + {:.3}·|turn| + {:.4}·d)",
                n.translation_m,
                n.translation_per_m,
                n.rotation_rad,
                n.rotation_per_rad,
                n.rotation_per_m
            ),
            _ => String::new(),
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provenance_records_where_the_priors_come_from() {
        let noise = prior::NoiseModel {
            translation_m: 0.05,
            translation_per_m: 0.01,
            rotation_rad: 0.01,
            rotation_per_rad: 0.05,
            rotation_per_m: 0.001,
        };
        let params = Params {
            register: register::Params::default(),
            no_prior: true,
            odometry_noise: Some(noise),
        };
        let recorded = params.spec().unwrap().parameters;
        assert_eq!(recorded["no_prior"], true);
        assert_eq!(recorded["odometry_noise"]["translation_m"], 0.05);
        assert_eq!(recorded["d_area"], register::Params::default().d_area);
    }
}
