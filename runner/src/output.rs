//! The estimates CSV and the plots of a run.

use crate::run::RunResult;
use std::io::Write;
use std::path::Path;

/// Writes `time,event,<state>...,sigma_<state>...,landmark,nis,gate`: one `predict` row per
/// snapshot and one `update` row per measurement, with its NIS and gate decision.
pub fn write_estimates(path: &Path, r: &RunResult) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let sigmas: Vec<String> = r.names.iter().map(|n| format!("sigma_{n}")).collect();
    writeln!(out, "time,event,{},{},landmark,nis,gate", r.names.join(","), sigmas.join(","))?;
    for row in &r.rows {
        let values: Vec<String> = row.values.iter().chain(&row.sigmas).map(|v| format!("{v:.9}")).collect();
        let (event, update) = match row.update {
            Some((landmark, nis, accepted)) => {
                ("update", format!("{landmark},{nis:.6},{}", if accepted { "accepted" } else { "rejected" }))
            }
            None => ("predict", ",,".to_string()),
        };
        writeln!(out, "{:.6},{event},{},{update}", row.t, values.join(","))?;
    }
    out.flush()
}

pub use estimator_plots::{BandSeries, Panel, PlotResult};

/// The estimated path against the ground truth, with the landmarks.
pub fn plot_trajectory(path: &Path, r: &RunResult, landmarks: &[(f64, f64)], title: &str) -> PlotResult {
    let label = format!("{} EKF", r.filter.name());
    let paths = [
        estimator_plots::PathSeries {
            label: "ground truth (Vicon)",
            points: r.track.iter().map(|t| t.1).collect(),
            color: None,
        },
        estimator_plots::PathSeries { label: &label, points: r.track.iter().map(|t| t.0).collect(), color: Some(0) },
    ];
    estimator_plots::trajectory(path, title, &paths, landmarks)
}
