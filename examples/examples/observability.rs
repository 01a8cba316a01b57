//! The lecture's observability questions answered from the filter's own Jacobians: the
//! observability Gramian over time windows (stationary, driving, no landmark in view), its
//! verdicts beside the runtime rule "sigma halves", the smallest singular value over time, and
//! the RTS smoother's b and Lx against the filter's.

use clap::Parser;
use estimator_core::offline::observability::{Verdict, gramian, over_time};
use estimator_core::offline::smoother::smooth;
use estimator_plots::{BandSeries, Panel, bands};
use examples::lecture::{Case, Scenario, Tuning, bias_filter, bias_offset_filter, record, run_case};
use std::path::PathBuf;

#[derive(Parser)]
#[command(about = "Observability Gramian and RTS smoother on the lecture's cases")]
struct Args {
    /// Folder for the plots.
    #[arg(long, default_value = "out/observability")]
    out: PathBuf,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn label(v: Verdict) -> &'static str {
    match v {
        Verdict::Observable => "observable",
        Verdict::Weak => "weak",
        Verdict::NotObservable => "NOT observable",
        Verdict::Known => "known",
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    let tuning = Tuning::lecture();
    let mut curves = Vec::new();
    println!(
        "{:<34} {:<12} {:>16} {:>16} {:>22}",
        "scenario (case 3: b and Lx)", "window [s]", "Gramian b", "Gramian Lx", "runtime rule b, Lx"
    );
    for (name, scenario) in
        [("lecture", Scenario::lecture(args.seed)), ("no landmark in view", Scenario::unobservable(args.seed))]
    {
        let data = scenario.simulate();
        let recording = record(bias_offset_filter(&data, &tuning)?, &data, &tuning)?;
        // The runtime rule on the whole run: did sigma halve?
        let run = run_case(Case::BiasOffset, &data, &tuning)?;
        let rule: Vec<&str> = run
            .params
            .iter()
            .map(|p| match p.observable() {
                Some(true) => "halved",
                Some(false) => "did not halve",
                None => "-",
            })
            .collect();
        let end = scenario.stationary + scenario.driving;
        // Case 2 (b only) over the whole run, beside case 3's windows.
        let case2 = record(bias_filter(&data, &tuning)?, &data, &tuning)?;
        let run2 = run_case(Case::Bias, &data, &tuning)?;
        let v2 = gramian(&case2, 0.0, end)?.verdicts();
        println!(
            "{:<34} {:<12} {:>16} {:>16} {:>22}",
            format!("{name} (case 2: b only)"),
            format!("0-{end:.0}"),
            label(v2[3]),
            "-",
            match run2.params[0].observable() {
                Some(true) => "halved",
                Some(false) => "did not halve",
                None => "-",
            }
        );
        for (from, to) in [(0.0, scenario.stationary - 1.0), (scenario.stationary, end), (0.0, end)] {
            let o = gramian(&recording, from, to)?;
            let v = o.verdicts();
            println!(
                "{name:<34} {:<12} {:>16} {:>16} {:>22}",
                format!("{from:.0}-{to:.0}"),
                label(v[3]),
                label(v[4]),
                if (from, to) == (0.0, end) { rule.join(", ") } else { String::new() }
            );
        }
        println!("\n{name}, stationary window:\n{}", gramian(&recording, 0.0, scenario.stationary - 1.0)?.report());
        let windows = over_time(&recording, 5.0, 1.0);
        curves.push((
            name,
            windows.iter().map(|o| o.to).collect::<Vec<_>>(),
            windows.iter().map(|o| o.smallest_singular_value()).collect::<Vec<_>>(),
        ));
        if name == "lecture" {
            let smoothed = smooth(&recording)?;
            let (first, last) = (&smoothed[0], &recording.points[recording.points.len() - 1]);
            let truth = data.sim.params[0];
            println!(
                "RTS smoother at t = 0: b = {:.4} +- {:.4} deg/s, Lx = {:.4} +- {:.4} m; the filter at the end: b = {:.4} +- {:.4}, Lx = {:.4} +- {:.4}; truth b = {:.4}, Lx = {:.4}\n",
                first.mean[3].to_degrees(),
                first.std()[3].to_degrees(),
                first.mean[4],
                first.std()[4],
                last.mean[3].to_degrees(),
                last.covariance[(3, 3)].sqrt().to_degrees(),
                last.mean[4],
                last.covariance[(4, 4)].sqrt(),
                truth.b.to_degrees(),
                truth.d
            );
            let times: Vec<f64> = smoothed.iter().map(|s| s.time).step_by(20).collect();
            let pick = |i: usize, smoothed_too: bool| -> (Vec<f64>, Vec<f64>) {
                if smoothed_too {
                    smoothed.iter().step_by(20).map(|s| (s.mean[i], s.std()[i])).unzip()
                } else {
                    recording.points.iter().step_by(20).map(|p| (p.mean[i], p.covariance[(i, i)].sqrt())).unzip()
                }
            };
            let panel = |i: usize, title: &str, unit: &str, truth: f64, scale: f64| {
                let series = [(false, "filter", 0), (true, "RTS smoother", 1)]
                    .into_iter()
                    .map(|(s, label, color)| {
                        let (e, sd) = pick(i, s);
                        BandSeries {
                            label,
                            times: &times,
                            estimates: e.iter().map(|v| v * scale).collect(),
                            sigmas: sd.iter().map(|v| v * scale).collect(),
                            color,
                        }
                    })
                    .collect();
                Panel {
                    title: title.to_string(),
                    y_label: unit.to_string(),
                    series,
                    reference: Some(("truth".to_string(), times.iter().map(|&t| (t, truth * scale)).collect())),
                }
            };
            bands(
                &args.out.join("smoother.svg"),
                &[
                    panel(3, "gyro bias b: filter and RTS smoother", "b [deg/s]", truth.b, 1f64.to_degrees()),
                    panel(4, "lidar offset Lx: filter and RTS smoother", "Lx [m]", truth.d, 1.0),
                ],
            )?;
        }
    }
    let panels: Vec<Panel> = curves
        .iter()
        .map(|(name, times, values)| Panel {
            title: format!("smallest singular value of the scaled Gramian, 5 s windows: {name}"),
            y_label: "sigma_min".to_string(),
            series: vec![BandSeries {
                label: "smallest singular value",
                times,
                estimates: values.clone(),
                sigmas: vec![0.0; values.len()],
                color: 0,
            }],
            reference: None,
        })
        .collect();
    bands(&args.out.join("observability.svg"), &panels)?;
    println!("plots in {}", args.out.display());
    Ok(())
}
