//! Readers of the two log layouts: the UTIAS MRCLAM files as distributed, and a documented
//! generic CSV layout. Both produce a time-sorted [`Log`].

use crate::log::{InputRow, Log, LogError, MeasurementRow, TruthRow, find, numeric_rows, read_text};
use std::collections::BTreeMap;
use std::path::Path;

/// Reads robot `robot` (1-5) of an MRCLAM dataset folder: `RobotN_Odometry.dat`,
/// `RobotN_Measurement.dat`, `Landmark_Groundtruth.dat`, `Barcodes.dat` and, when present,
/// `RobotN_Groundtruth.dat` (each may be gzipped). Measurements are mapped from barcodes to
/// subjects through `Barcodes.dat`; those of other robots (subjects 1-5) and of unknown barcodes
/// are counted and skipped.
pub fn read_mrclam(dir: &Path, robot: u32) -> Result<Log, LogError> {
    let mut log = Log::default();
    let barcodes_path = find(dir, "Barcodes.dat")?;
    let barcodes: BTreeMap<u32, u32> =
        numeric_rows(&barcodes_path, &read_text(&barcodes_path)?, None, 0, &["subject", "barcode"])?
            .into_iter()
            .map(|(_, r)| (r[1] as u32, r[0] as u32))
            .collect();
    let landmarks_path = find(dir, "Landmark_Groundtruth.dat")?;
    for (_, r) in
        numeric_rows(&landmarks_path, &read_text(&landmarks_path)?, None, 0, &["subject", "x", "y", "x std", "y std"])?
    {
        log.landmarks.insert(r[0] as u32, (r[1], r[2]));
    }
    let odometry = find(dir, &format!("Robot{robot}_Odometry.dat"))?;
    log.inputs = numeric_rows(&odometry, &read_text(&odometry)?, None, 0, &["time", "v", "omega"])?
        .into_iter()
        .map(|(_, r)| InputRow { t: r[0], v: r[1], omega: r[2] })
        .collect();
    let measurements = find(dir, &format!("Robot{robot}_Measurement.dat"))?;
    for (_, r) in
        numeric_rows(&measurements, &read_text(&measurements)?, None, 0, &["time", "barcode", "range", "bearing"])?
    {
        match barcodes.get(&(r[1] as u32)) {
            Some(&subject) if log.landmarks.contains_key(&subject) => {
                log.measurements.push(MeasurementRow { t: r[0], landmark: subject, range: r[2], bearing: r[3] })
            }
            Some(&subject) if subject <= 5 => log.report.other_robots += 1,
            _ => log.report.unknown_ids += 1,
        }
    }
    let truth = find(dir, &format!("Robot{robot}_Groundtruth.dat")).ok();
    if let Some(path) = &truth {
        log.truth = numeric_rows(path, &read_text(path)?, None, 0, &["time", "x", "y", "theta"])?
            .into_iter()
            .map(|(_, r)| TruthRow { t: r[0], x: r[1], y: r[2], phi: r[3] })
            .collect();
    }
    log.sort(&odometry, &measurements, truth.as_deref());
    log.validate()?;
    Ok(log)
}

/// Reads the generic CSV layout. Each file has a header line, then comma-separated rows:
///
/// - `inputs`: `time,v,omega` (time [s], speed [m/s], yaw rate [rad/s], held until the next row);
/// - `observations`: `time,landmark,range,bearing` (landmark id, range [m], bearing [rad]);
/// - `landmarks`: `id,x,y` [m];
/// - `truth` (optional): `time,x,y,phi`.
///
/// Observations of landmarks missing from the table are counted and skipped.
pub fn read_csv(inputs: &Path, observations: &Path, landmarks: &Path, truth: Option<&Path>) -> Result<Log, LogError> {
    let mut log = Log::default();
    for (_, r) in numeric_rows(landmarks, &read_text(landmarks)?, Some(','), 1, &["id", "x", "y"])? {
        log.landmarks.insert(r[0] as u32, (r[1], r[2]));
    }
    log.inputs = numeric_rows(inputs, &read_text(inputs)?, Some(','), 1, &["time", "v", "omega"])?
        .into_iter()
        .map(|(_, r)| InputRow { t: r[0], v: r[1], omega: r[2] })
        .collect();
    for (_, r) in
        numeric_rows(observations, &read_text(observations)?, Some(','), 1, &["time", "landmark", "range", "bearing"])?
    {
        let landmark = r[1] as u32;
        if log.landmarks.contains_key(&landmark) {
            log.measurements.push(MeasurementRow { t: r[0], landmark, range: r[2], bearing: r[3] });
        } else {
            log.report.unknown_ids += 1;
        }
    }
    if let Some(path) = truth {
        log.truth = numeric_rows(path, &read_text(path)?, Some(','), 1, &["time", "x", "y", "phi"])?
            .into_iter()
            .map(|(_, r)| TruthRow { t: r[0], x: r[1], y: r[2], phi: r[3] })
            .collect();
    }
    log.sort(inputs, observations, truth);
    log.validate()?;
    Ok(log)
}
