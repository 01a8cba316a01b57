//! The models a user declares in their own crate: each parameter converges in simulation.

use examples::cases::{lidar_misalignment, pendulum_friction, unknown_speed};

#[test]
fn pendulum_friction_estimate_follows_a_change_only_with_q_above_zero() {
    let c = pendulum_friction::FrictionChange::default();
    let follows = pendulum_friction::run(&c).expect("finite run");
    let (k, sigma, truth) = follows.last();
    assert_eq!(truth, c.k_after);
    assert!((k - truth).abs() < 3.0 * sigma, "q > 0: k = {k} +- {sigma}, truth {truth}");
    assert!(follows.rmse_after(c.switch_at + 10.0) < 0.02, "{}", follows.rmse_after(c.switch_at + 10.0));
    let before = follows.times.iter().position(|&t| t >= c.switch_at - 0.1).expect("sampled");
    assert!((follows.estimates[before] - c.k_before).abs() < 0.02, "k before the change {}", follows.estimates[before]);

    let frozen = pendulum_friction::run(&pendulum_friction::FrictionChange { k_drift: 0.0, ..c }).expect("finite run");
    let (k0, sigma0, _) = frozen.last();
    assert!((k0 - c.k_after).abs() > 0.05, "q = 0 cannot follow the change: k = {k0}");
    assert!((k0 - c.k_after).abs() > 10.0 * sigma0, "and its sigma lies: {sigma0}");
}

#[test]
fn speed_is_estimated_without_a_speed_sensor() {
    let track = unknown_speed::run(3, 1.0).expect("finite run");
    let (v, sigma, truth) = track.last();
    assert!((v - truth).abs() < 3.0 * sigma, "v = {v} +- {sigma}, truth {truth}");
    assert!(sigma < 0.1 * track.sigmas[0], "the speed's variance shrank: {sigma} from {}", track.sigmas[0]);
    assert!(track.rmse_after(10.0) < 0.08, "RMS speed error {}", track.rmse_after(10.0));
}

#[test]
fn lidar_misalignment_is_estimated_with_the_gyro_bias() {
    let alpha_true = 2f64.to_radians();
    let tracks = lidar_misalignment::run(2, alpha_true).expect("finite run");
    let (a, sa, at) = tracks.alpha.last();
    assert!((a - at).abs() < 3.0 * sa, "alpha = {} +- {} deg", a.to_degrees(), sa.to_degrees());
    assert!(sa < 0.02 * tracks.alpha.sigmas[0], "alpha's sigma shrank from its 5 deg prior: {}", sa.to_degrees());
    let (b, sb, bt) = tracks.bias.last();
    assert!(
        (b - bt).abs() < 3.0 * sb && sb < 0.05f64.to_radians(),
        "b = {} +- {} deg/s",
        b.to_degrees(),
        sb.to_degrees()
    );
}
