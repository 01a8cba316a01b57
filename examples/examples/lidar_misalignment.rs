//! An unknown rotation of the lidar against the chassis, estimated together with the gyro bias.

fn main() -> Result<(), estimator_core::EstimatorError> {
    let tracks = examples::cases::lidar_misalignment::run(1, 2f64.to_radians())?;
    let (b, bs, bt) = tracks.bias.last();
    let (a, s, t) = tracks.alpha.last();
    println!("gyro bias:      {:.4} +- {:.4} deg/s (truth {:.4})", b.to_degrees(), bs.to_degrees(), bt.to_degrees());
    println!("misalignment:   {:.4} +- {:.4} deg (truth {:.4})", a.to_degrees(), s.to_degrees(), t.to_degrees());
    Ok(())
}
