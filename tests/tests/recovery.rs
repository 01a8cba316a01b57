//! The replay's lockout recovery on the lecture scenario without its stationary start: a heading
//! prior 60 or 90 degrees off with the lecture's 1 degree sigma locks the filter out at once. The
//! recovery's candidate relocalises and is adopted; without it nothing converges.
//! (`cargo run --release -p examples --example lecture_recovery` gives the 50-seed table.)

use estimator_core::FilterKind;
use estimator_replay::{Lockout, Settings};
use examples::lecture::{Tuning, converges_through_replay, deg, far_start};

#[test]
fn the_recovery_brings_back_a_filter_started_far_off_at_5_hz_and_1_hz() {
    let dir = std::env::temp_dir().join(format!("recovery-lecture-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let gated = Settings { gate_probability: Some(0.999), ..Settings::default() };
    let off = Settings { lockout: Some(Lockout { inflation: 1.0, ..Lockout::default() }), ..gated };
    let lecture_std = Tuning::lecture().pose_std.2;
    for period in [0.2, 1.0] {
        for error in [60.0, 90.0] {
            let (mut with, mut without) = (0, 0);
            for seed in 0..6 {
                let (data, e) = far_start(seed, period, deg(error));
                with += usize::from(
                    converges_through_replay(&data, &dir, e, lecture_std, gated, FilterKind::Extended).expect("runs"),
                );
                without += usize::from(
                    converges_through_replay(&data, &dir, e, lecture_std, off, FilterKind::Extended).expect("runs"),
                );
            }
            assert!(with >= 5, "{period} s lidar, {error} deg: {with} of 6 converge with the recovery");
            assert_eq!(without, 0, "{period} s lidar, {error} deg: {without} of 6 converge without it");
        }
    }
    std::fs::remove_dir_all(dir).ok();
}

/// With a heading sigma that owns up to the error (60 degrees for errors of 60 and 90), the
/// iterated filter converges ungated, no recovery needed, on the seeds where the lecture's 1
/// degree sigma does not.
#[test]
fn an_honest_heading_prior_converges_with_the_iterated_filter_where_an_overconfident_one_does_not() {
    let dir = std::env::temp_dir().join(format!("recovery-honest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let ungated = Settings { gate_probability: None, ..Settings::default() };
    let (lecture_std, honest) = (Tuning::lecture().pose_std.2, deg(60.0));
    let (mut overconfident, mut owned) = (0, 0);
    // Seeds of the 1 Hz, 90 degree case (`examples/filter_kinds.rs`, section 2).
    for seed in 0..8 {
        let (data, e) = far_start(seed, 1.0, deg(90.0));
        let converges =
            |std| converges_through_replay(&data, &dir, e, std, ungated, FilterKind::ITERATED).expect("runs");
        overconfident += usize::from(converges(lecture_std));
        owned += usize::from(converges(honest));
    }
    std::fs::remove_dir_all(dir).ok();
    assert_eq!(owned, 8, "{owned} of 8 converge from the honest prior");
    assert!(overconfident < 8, "{overconfident} of 8 converge from the overconfident one");
}
