//! The lecture scenario without its stationary start, the heading prior 60 or 90 degrees off (its
//! sigma the lecture's 1 degree: an overconfident start), the lidar at 5 Hz or 1 Hz, through
//! `estimator-replay` gated at 0.999: how many of 50 seeds converge (final position within 0.1 m,
//! bias within 3 sigma) with the replay's recovery, without it, and ungated; and ungated with the
//! iterated EKF's update.
//!
//! `cargo run --release -p examples --example lecture_recovery [seeds]`

use estimator_core::FilterKind;
use estimator_replay::{Lockout, Settings};
use examples::lecture::{Tuning, converges_through_replay, deg, far_start};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seeds: u64 = std::env::args().nth(1).map_or(Ok(50), |s| s.parse())?;
    let dir = std::env::temp_dir().join(format!("lecture-recovery-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let gated = Settings { gate_probability: Some(0.999), ..Settings::default() };
    let ungated = Settings { gate_probability: None, ..Settings::default() };
    let lecture_std = Tuning::lecture().pose_std.2;
    let configurations = [
        ("recovery", gated, FilterKind::Extended),
        (
            "no recovery",
            Settings { lockout: Some(Lockout { inflation: 1.0, ..Lockout::default() }), ..gated },
            FilterKind::Extended,
        ),
        ("ungated", ungated, FilterKind::Extended),
        ("ungated, iterated", ungated, FilterKind::ITERATED),
        ("recovery, iterated", gated, FilterKind::ITERATED),
    ];
    println!("| lidar | heading error | {} |", configurations.map(|c| c.0).join(" | "));
    println!("|---|---|{}", "---|".repeat(configurations.len()));
    for period in [0.2, 1.0] {
        for error in [60.0, 90.0] {
            let mut converged = [0; 5];
            for seed in 0..seeds {
                let (data, e) = far_start(seed, period, deg(error));
                for (c, (_, settings, update)) in configurations.iter().enumerate() {
                    converged[c] +=
                        usize::from(converges_through_replay(&data, &dir, e, lecture_std, *settings, *update)?);
                }
            }
            let cells: Vec<String> = converged.iter().map(|&n| format!("{n} of {seeds}")).collect();
            println!("| {:.0} Hz | {error:.0} deg | {} |", 1.0 / period, cells.join(" | "));
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}
