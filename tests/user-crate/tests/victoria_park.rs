//! The replay page's user example (docs/replay.md) on the real Victoria Park log: the speed scale and steering offset
//! come out where a calibrated car would have them, and the GPS keeps the filter locked on.

#[path = "../examples/victoria_park.rs"]
mod example;

#[test]
fn victoria_park_speed_scale_and_steering_offset_from_gps() {
    let out = std::env::temp_dir().join(format!("victoria-park-{}", std::process::id()));
    let report = example::run(out.to_str().expect("utf-8 path")).expect("runs");
    let (k, sigma_k) = report.get("k").expect("estimated");
    let (delta0, sigma_d) = report.get("delta0").expect("estimated");
    // A wheel encoder within 5 % and a steering offset under 2 degrees, both known well.
    assert!((k - 1.0).abs() < 0.05 && sigma_k < 0.01, "k = {k} +- {sigma_k}");
    assert!(delta0.abs() < 0.035 && sigma_d < 0.005, "delta0 = {delta0} +- {sigma_d}");
    let gps = &report.streams[0];
    assert_eq!(gps.rows, 4466);
    assert!(gps.gated < gps.rows / 20, "{} of {} GPS fixes gated", gps.gated, gps.rows);
    assert!(report.lockouts.iter().all(|l| l.end.is_some()), "{:?}", report.lockouts);
    assert!(out.join("estimates.csv").exists() && out.join("parameters.svg").exists());
    std::fs::remove_dir_all(out).ok();
}
