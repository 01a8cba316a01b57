//! EuRoC MAV V1_02_medium (Burri et al., IJRR 2016): the IMU and the ground-truth attitude and gyro bias, loaded from
//! the project's compressed copy in `data/euroc_v1_02_medium/`, and the baselines that an attitude + gyro-bias filter
//! must beat (`ahrs`'s Mahony and Madgwick filters). It owns the quaternion convention used on this recording
//! ([w, x, y, z], body = IMU to world), reads nothing outside `data/` and prints nothing.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use ahrs::{Ahrs, Madgwick, Mahony};
use estimator_core::nalgebra::Vector4;
use estimator_core::rotation;
use flate2::read::MultiGzDecoder;

/// The IMU file: EuRoC's `mav0/imu0/data.csv`, gzip -9.
pub const IMU_FILE: &str = "imu0.csv.gz";
/// The ground truth: the time, attitude and gyro-bias columns of `state_groundtruth_estimate0/data.csv`, gzip -9.
pub const TRUTH_FILE: &str = "groundtruth.csv.gz";

/// A ground-truth quaternion further than this from unit norm means a wrong column, not rounding: the recording's
/// own quaternions, printed to 6 decimals, are off by at most 1.5e-4.
const MAX_QUATERNION_NORM_ERROR: f64 = 1e-3;

/// `truth_at` interpolates only between ground-truth samples at most this far apart (the recording's are 5 ms apart,
/// with no gaps); across a longer gap there is no truth.
const MAX_TRUTH_GAP: f64 = 0.02;

/// Two times closer than this are one sample time: much less than the 5 ms between samples, much more than the 256 ns
/// to which the recording's timestamps are rounded (they passed through f64 before they reached us).
const TIME_TOLERANCE: f64 = 1e-4;

/// One IMU sample: body (IMU) frame, gyro in rad/s, accelerometer specific force in m/s^2 (at rest it reads +9.81 along
/// the body axis that points up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Seconds since the first IMU sample.
    pub t: f64,
    /// The angular rate about the body axes \[rad/s\].
    pub gyro: [f64; 3],
    /// The specific force along the body axes \[m/s^2\].
    pub accel: [f64; 3],
}

/// One ground-truth sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Seconds since the first IMU sample (the same origin as `ImuSample::t`).
    pub t: f64,
    /// The attitude q_RS, [w, x, y, z], rotating body (IMU) vectors into the Vicon world frame R (z up); normalised on
    /// loading.
    pub q: [f64; 4],
    /// The gyro bias b_w in the body frame, rad/s: the gyro reads the true rate plus this.
    pub bias: [f64; 3],
}

/// The recording: every IMU sample and every ground-truth sample, both in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The IMU samples.
    pub imu: Vec<ImuSample>,
    /// The ground-truth samples.
    pub truth: Vec<TruthSample>,
    /// The first IMU timestamp, UNIX ns: the origin of every `t`.
    pub t0_ns: i64,
}

/// Returns the folder of the project's copy of V1_02_medium.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join("euroc_v1_02_medium")
}

/// Loads the recording from `data_dir()`.
///
/// Returns an error naming the file and line if a file is missing, a column is absent, a field does not parse, times
/// do not strictly increase, or a quaternion is far from unit norm.
pub fn load() -> Result<Recording, String> {
    load_from(&data_dir())
}

/// Loads the recording from `dir`, which holds `IMU_FILE` and `TRUTH_FILE`; see `load`.
pub fn load_from(dir: &Path) -> Result<Recording, String> {
    const IMU_COLUMNS: [&str; 7] =
        ["timestamp", "w_RS_S_x", "w_RS_S_y", "w_RS_S_z", "a_RS_S_x", "a_RS_S_y", "a_RS_S_z"];
    const TRUTH_COLUMNS: [&str; 8] =
        ["timestamp", "q_RS_w", "q_RS_x", "q_RS_y", "q_RS_z", "b_w_RS_S_x", "b_w_RS_S_y", "b_w_RS_S_z"];

    let imu_rows = read_rows(&dir.join(IMU_FILE), &IMU_COLUMNS)?;
    let truth_rows = read_rows(&dir.join(TRUTH_FILE), &TRUTH_COLUMNS)?;
    let t0_ns = imu_rows.first().map(|row| row.t_ns).ok_or_else(|| format!("{IMU_FILE}: no data rows"))?;
    // Subtract in integers first (i128: no stamps overflow it): as f64 the UNIX-ns stamps (~1.4e18) are only good to
    // 256 ns.
    let seconds = |t_ns: i64| (i128::from(t_ns) - i128::from(t0_ns)) as f64 / 1e9;

    let imu = imu_rows
        .iter()
        .map(|row| ImuSample {
            t: seconds(row.t_ns),
            gyro: [row.values[0], row.values[1], row.values[2]],
            accel: [row.values[3], row.values[4], row.values[5]],
        })
        .collect();
    let mut truth = Vec::with_capacity(truth_rows.len());
    for row in &truth_rows {
        let v = &row.values;
        let raw = [v[0], v[1], v[2], v[3]];
        let norm = dot4(&raw, &raw).sqrt();
        if (norm - 1.0).abs() > MAX_QUATERNION_NORM_ERROR {
            return Err(format!("{TRUTH_FILE} line {}: quaternion norm {norm}, not close to 1", row.line));
        }
        truth.push(TruthSample { t: seconds(row.t_ns), q: scale4(&raw, 1.0 / norm), bias: [v[4], v[5], v[6]] });
    }
    Ok(Recording { imu, truth, t0_ns })
}

struct Row {
    line: u64,
    t_ns: i64,
    values: Vec<f64>,
}

/// Reads a gzipped CSV whose header names (before any "[unit]", '#' stripped) include `columns`, the first being the
/// integer ns timestamp; checks that timestamps strictly increase.
fn read_rows(path: &Path, columns: &[&str]) -> Result<Vec<Row>, String> {
    let name = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
    let file = File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    // Records end at '\n' and the trim takes a CRLF file's '\r': with csv's default CRLF terminator the '\n' of a
    // "\r\n" is counted on the next record, whose line number then lags by one.
    let mut reader = csv::ReaderBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .trim(csv::Trim::All)
        .from_reader(MultiGzDecoder::new(BufReader::new(file)));
    let header = reader.headers().map_err(|e| format!("{name} line 1: {e}"))?.clone();
    let header_name = |field: &str| field.trim_start_matches('#').split('[').next().unwrap_or("").trim().to_string();
    let index: Vec<usize> = columns
        .iter()
        .map(|&col| {
            header.iter().position(|h| header_name(h) == col).ok_or_else(|| format!("{name} line 1: no column `{col}`"))
        })
        .collect::<Result<_, _>>()?;

    let mut rows: Vec<Row> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| format!("{name}: {e}"))?;
        let line = record.position().map_or(0, |p| p.line());
        let field = |k: usize| record.get(index[k]).unwrap_or("");
        let parse_error =
            |k: usize| format!("{name} line {line}: column `{}`: cannot parse `{}`", columns[k], field(k));
        let t_ns = i64::from_str(field(0)).map_err(|_| parse_error(0))?;
        let values = (1..columns.len())
            .map(|k| f64::from_str(field(k)).ok().filter(|v| v.is_finite()).ok_or_else(|| parse_error(k)))
            .collect::<Result<Vec<f64>, String>>()?;
        if let Some(previous) = rows.last()
            && t_ns <= previous.t_ns
        {
            return Err(format!("{name} line {line}: timestamp {t_ns} does not follow {}", previous.t_ns));
        }
        rows.push(Row { line, t_ns, values });
    }
    Ok(rows)
}

/// Returns the ground truth at time `t`: the attitude slerped and the bias interpolated linearly between the two
/// samples around `t` (a sample itself when `t` falls on it).
///
/// Returns `None` if `t` is outside the ground truth's span, or the samples around it are more than 20 ms apart.
pub fn truth_at(truth: &[TruthSample], t: f64) -> Option<TruthSample> {
    let (first, last) = (truth.first()?, truth.last()?);
    if !(t >= first.t && t <= last.t) {
        return None;
    }
    let after = truth.partition_point(|s| s.t < t);
    if truth[after].t == t {
        return Some(truth[after]);
    }
    let (a, b) = (&truth[after - 1], &truth[after]);
    if b.t - a.t > MAX_TRUTH_GAP {
        return None;
    }
    let s = (t - a.t) / (b.t - a.t);
    let bias = [0, 1, 2].map(|k| a.bias[k] + s * (b.bias[k] - a.bias[k]));
    Some(TruthSample { t, q: slerp(&a.q, &b.q, s), bias })
}

/// Returns the Hamilton product a b of two quaternions [w, x, y, z]: the rotation b followed by a
/// (`estimator_core::rotation::multiply` on arrays).
pub fn quat_mul(a: &[f64; 4], b: &[f64; 4]) -> [f64; 4] {
    rotation::multiply(&Vector4::from(*a), &Vector4::from(*b)).into()
}

/// Returns the conjugate of q [w, x, y, z]: its inverse when q is a unit quaternion.
pub fn quat_conj(q: &[f64; 4]) -> [f64; 4] {
    rotation::conjugate(&Vector4::from(*q)).into()
}

/// Rotates v by the unit quaternion q: q v q^-1 (body to world when q is `TruthSample::q`).
pub fn rotate(q: &[f64; 4], v: &[f64; 3]) -> [f64; 3] {
    let r = quat_mul(&quat_mul(q, &[0.0, v[0], v[1], v[2]]), &quat_conj(q));
    [r[1], r[2], r[3]]
}

/// Returns the angle in [0, pi] rad of the rotation a^-1 b between two unit quaternions; q and -q
/// are the same rotation (the norm of `rotation::log`, which takes the shorter way).
pub fn rotation_angle_between(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    rotation::log(&Vector4::from(quat_mul(&quat_conj(a), b))).norm()
}

/// Returns the spherical linear interpolation from a (s = 0) to b (s = 1) along the shorter arc.
pub fn slerp(a: &[f64; 4], b: &[f64; 4], s: f64) -> [f64; 4] {
    let mut cos = dot4(a, b);
    let b = if cos < 0.0 {
        cos = -cos;
        scale4(b, -1.0)
    } else {
        *b
    };
    let (wa, wb) = if cos > 1.0 - 1e-9 {
        // Nearly the same rotation: the normalised lerp is exact to rounding and avoids 0 / 0.
        (1.0 - s, s)
    } else {
        let angle = cos.acos();
        (((1.0 - s) * angle).sin() / angle.sin(), (s * angle).sin() / angle.sin())
    };
    let q = [0, 1, 2, 3].map(|k| wa * a[k] + wb * b[k]);
    scale4(&q, 1.0 / dot4(&q, &q).sqrt())
}

fn dot4(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

fn scale4(q: &[f64; 4], s: f64) -> [f64; 4] {
    q.map(|c| c * s)
}

/// An attitude estimate over the recording, one entry per IMU sample processed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Baseline {
    /// Seconds, the recording's origin.
    pub t: Vec<f64>,
    /// The estimated attitude [w, x, y, z], body to world.
    pub q: Vec<[f64; 4]>,
    /// The estimated gyro bias in the body frame, rad/s (NaN for a filter that has none).
    pub bias: Vec<[f64; 3]>,
}

/// The horizontal world direction that the synthetic magnetometer of the heading reference points to.
const HEADING_REFERENCE: [f64; 3] = [1.0, 0.0, 0.0];

/// Runs `ahrs::Mahony` over the IMU, started at the ground-truth attitude at the first ground-truth time (earlier IMU
/// samples are skipped), each step over the spacing to the previous sample (5 ms).
///
/// `kp` weighs the attitude error (rad/s per unit cross-product error), `ki` its integral. ahrs corrects the gyro by
/// `+ kp e + ki e_int`, so that the gyro's bias is `-ki e_int` once the error settles: that is `Baseline::bias`.
/// Gravity alone leaves yaw unobservable: with `heading = Some(rate_hz)` the filter is also given, at about that rate, a
/// synthetic magnetometer, the world x axis in the body frame of the ground truth (`update`; `update_imu` between, and
/// after the ground truth ends); a rate that is not positive and finite gives no reference.
/// Returns an empty `Baseline` if the recording has no ground truth.
pub fn mahony(rec: &Recording, kp: f64, ki: f64, heading: Option<f64>) -> Baseline {
    let Some((start, [w, x, y, z])) = start(rec) else { return Baseline::default() };
    let mut filter = Mahony::new(0.005, kp, ki);
    // nalgebra 0.34's quaternion coordinates are [x, y, z, w].
    *filter.quat.as_mut_unchecked() = [x, y, z, w].into();
    run(
        rec,
        start,
        [w, x, y, z],
        heading,
        &mut filter,
        |f, dt| *f.sample_period_mut() = dt,
        |f| (f.e_int() * -ki).into(),
    )
}

/// Runs `ahrs::Madgwick` with gain `beta` (rad/s) over the IMU, started and stepped as `mahony`, with the same optional
/// heading reference.
///
/// Madgwick's filter estimates no gyro bias (its gradient step only pulls the attitude toward the measured directions),
/// so `Baseline::bias` is NaN throughout. Returns an empty `Baseline` if the recording has no ground truth.
pub fn madgwick(rec: &Recording, beta: f64, heading: Option<f64>) -> Baseline {
    let Some((start, [w, x, y, z])) = start(rec) else { return Baseline::default() };
    let mut filter = Madgwick::new(0.005, beta);
    *filter.quat.as_mut_unchecked() = [x, y, z, w].into();
    run(rec, start, [w, x, y, z], heading, &mut filter, |f, dt| *f.sample_period_mut() = dt, |_| [f64::NAN; 3])
}

/// Returns the index of the first IMU sample at the first ground-truth time (to the timestamps' rounding) or after,
/// and the ground-truth attitude there.
fn start(rec: &Recording) -> Option<(usize, [f64; 4])> {
    let first = rec.truth.first()?;
    let start = rec.imu.partition_point(|s| s.t < first.t - TIME_TOLERANCE);
    let q = truth_at(&rec.truth, rec.imu.get(start)?.t).map_or(first.q, |g| g.q);
    Some((start, q))
}

/// The loop the baselines share. ahrs is built on nalgebra 0.34 and the workspace on 0.35: ahrs's vectors and
/// quaternions are made from and read into plain arrays, their types never named.
///
/// ahrs's conventions match EuRoC's as they come, with no sign flips: its quaternion rotates body to world and moves by
/// q' = q (0, w) / 2 with w the gyro's body rates; it compares the normalised accelerometer with the world up seen
/// from the body (R^T e_z), so it wants the specific force, +g up at rest; it levels the magnetometer's world direction
/// into the x-z plane, so a reading of R^T e_x holds the heading at world x.
fn run<F: Ahrs<f64>>(
    rec: &Recording,
    start: usize,
    q0: [f64; 4],
    heading: Option<f64>,
    filter: &mut F,
    set_period: impl Fn(&mut F, f64),
    bias: impl Fn(&F) -> [f64; 3],
) -> Baseline {
    let mut out = Baseline::default();
    let Some(first) = rec.imu.get(start) else { return out };
    let heading = heading.filter(|rate| *rate > 0.0 && rate.is_finite());
    out.t.push(first.t);
    out.q.push(q0);
    out.bias.push(bias(filter));
    let mut next_heading = first.t;
    for pair in rec.imu[start..].windows(2) {
        let (previous, sample) = (&pair[0], &pair[1]);
        set_period(filter, sample.t - previous.t);
        let mut magnetometer = None;
        if let Some(rate) = heading
            && sample.t + TIME_TOLERANCE >= next_heading
        {
            while next_heading <= sample.t + TIME_TOLERANCE {
                next_heading += 1.0 / rate;
            }
            magnetometer = truth_at(&rec.truth, sample.t).map(|g| rotate(&quat_conj(&g.q), &HEADING_REFERENCE));
        }
        let gyro = sample.gyro.into();
        let accel = sample.accel.into();
        let updated = match magnetometer {
            Some(m) => filter.update(&gyro, &accel, &m.into()),
            None => filter.update_imu(&gyro, &accel),
        };
        // ahrs refuses a zero accelerometer or magnetometer reading without moving: integrate the gyro alone then.
        let q = match updated {
            Ok(q) => [q.w, q.i, q.j, q.k],
            Err(_) => {
                let q = filter.update_gyro(&gyro);
                [q.w, q.i, q.j, q.k]
            }
        };
        out.t.push(sample.t);
        out.q.push(q);
        out.bias.push(bias(filter));
    }
    out
}

/// Returns the root mean square, in rad, of the rotation angle between the estimate `q` at times `t` and the ground
/// truth, over the estimates that fall in the ground truth's span.
///
/// Returns NaN if none does.
pub fn attitude_rmse(rec: &Recording, t: &[f64], q: &[[f64; 4]]) -> f64 {
    let (sum, n) = t.iter().zip(q).filter_map(|(&t, q)| truth_at(&rec.truth, t).map(|g| (g, q))).fold(
        (0.0, 0usize),
        |(sum, n), (g, q)| {
            let angle = rotation_angle_between(&g.q, q);
            (sum + angle * angle, n + 1)
        },
    );
    if n == 0 { f64::NAN } else { (sum / n as f64).sqrt() }
}

/// The tilt error (angle between the estimated and the true world vertical in the body frame) and the heading error
/// (the twist about the world vertical of the world-frame error q_est q_true^-1), rad. The IMU's x axis points up, so
/// body z-y-x Euler yaw sits near its pitch = 90 deg singularity here and measures heading badly.
pub fn tilt_heading(truth: &[f64; 4], est: &[f64; 4]) -> (f64, f64) {
    let up = [0.0, 0.0, 1.0];
    let (a, b) = (rotate(&quat_conj(truth), &up), rotate(&quat_conj(est), &up));
    let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
    let d = quat_mul(est, &quat_conj(truth));
    let twist = 2.0 * d[3].atan2(d[0]);
    (cos.acos(), estimator_core::wrap_angle(twist))
}

/// The RMS tilt and heading errors (see [`tilt_heading`]) over the ground truth's span, in degrees.
pub fn rms_tilt_heading_deg(rec: &Recording, b: &Baseline) -> (f64, f64) {
    let (mut tilt, mut heading, mut n) = (0.0, 0.0, 0usize);
    for (&t, q) in b.t.iter().zip(&b.q) {
        if let Some(g) = truth_at(&rec.truth, t) {
            let (e_tilt, e_heading) = tilt_heading(&g.q, q);
            tilt += e_tilt * e_tilt;
            heading += e_heading * e_heading;
            n += 1;
        }
    }
    ((tilt / n as f64).sqrt().to_degrees(), (heading / n as f64).sqrt().to_degrees())
}

/// The bias estimate averaged over the last `window` seconds of the ground truth's span, rad/s.
pub fn late_bias(rec: &Recording, b: &Baseline, window: f64) -> [f64; 3] {
    let end = rec.truth.last().map_or(0.0, |g| g.t);
    let late: Vec<_> = b.t.iter().zip(&b.bias).filter(|(t, _)| **t > end - window && **t <= end).collect();
    [0, 1, 2].map(|k| late.iter().map(|(_, b)| b[k]).sum::<f64>() / late.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use estimator_core::nalgebra::{Quaternion, UnitQuaternion, Vector3};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;
    use std::io::Read;

    /// The recording, loaded once per test binary.
    fn recording() -> &'static Recording {
        static REC: std::sync::OnceLock<Recording> = std::sync::OnceLock::new();
        REC.get_or_init(|| load().expect("load the EuRoC slice"))
    }

    /// The data rows of a gzipped file split on commas, by hand: the loader's independent check.
    fn raw_rows(file: &str) -> Vec<Vec<String>> {
        let mut text = String::new();
        MultiGzDecoder::new(File::open(data_dir().join(file)).expect("open")).read_to_string(&mut text).expect("read");
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.trim_end_matches('\r').split(',').map(|f| f.trim().to_string()).collect())
            .collect()
    }

    fn norm3(v: &[f64; 3]) -> f64 {
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    fn angle3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
        ((a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm3(a) * norm3(b))).clamp(-1.0, 1.0).acos()
    }

    fn random_quaternion(rng: &mut StdRng) -> [f64; 4] {
        loop {
            let q: [f64; 4] = [0; 4].map(|_| rng.random_range(-1.0..1.0));
            let n = dot4(&q, &q).sqrt();
            if n > 0.1 && n <= 1.0 {
                return scale4(&q, 1.0 / n);
            }
        }
    }

    fn na(q: &[f64; 4]) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
    }

    fn from_na(q: &UnitQuaternion<f64>) -> [f64; 4] {
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn loader_matches_the_files_row_for_row() {
        let rec = recording();
        let (imu, truth) = (raw_rows(IMU_FILE), raw_rows(TRUTH_FILE));
        assert_eq!((rec.imu.len(), rec.truth.len()), (17100, 16702));
        assert_eq!((imu.len(), truth.len()), (17100, 16702));
        let t0: i64 = imu[0][0].parse().unwrap();
        assert_eq!(rec.t0_ns, t0);
        for (s, row) in rec.imu.iter().zip(&imu) {
            let ns: i64 = row[0].parse().unwrap();
            assert_eq!(s.t, (ns - t0) as f64 / 1e9);
            let v: Vec<f64> = row[1..].iter().map(|f| f.parse().unwrap()).collect();
            assert_eq!((s.gyro.to_vec(), s.accel.to_vec()), (v[..3].to_vec(), v[3..].to_vec()));
        }
        let mut worst_raw_norm = 0.0_f64;
        for (s, row) in rec.truth.iter().zip(&truth) {
            let ns: i64 = row[0].parse().unwrap();
            assert!((s.t - (ns - t0) as f64 / 1e9).abs() < 1e-12);
            let v: Vec<f64> = row[1..].iter().map(|f| f.parse().unwrap()).collect();
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
            worst_raw_norm = worst_raw_norm.max((n - 1.0).abs());
            assert!((0..4).all(|k| (s.q[k] - v[k] / n).abs() < 1e-15));
            assert_eq!(s.bias.to_vec(), v[4..7].to_vec());
            assert!((dot4(&s.q, &s.q).sqrt() - 1.0).abs() < 1e-12);
        }
        // The file's quaternions, printed to 6 decimals, are unit only to 1.5e-4 (3590 rows beyond 1e-5): the loader
        // normalises them.
        assert!(worst_raw_norm > 1e-4 && worst_raw_norm < 2e-4, "raw quaternion norm error {worst_raw_norm}");
        assert!(rec.imu.windows(2).all(|w| w[1].t > w[0].t));
        assert!(rec.truth.windows(2).all(|w| w[1].t > w[0].t));
        // The stamps passed through f64 upstream: spacings are 5 ms to within their 256 ns rounding.
        assert!(rec.imu.windows(2).all(|w| ((w[1].t - w[0].t) - 0.005).abs() < 3e-7));
        assert!((rec.truth[0].t - 0.995).abs() < 1e-6 && (rec.truth[16701].t - 84.5).abs() < 1e-6);
    }

    #[test]
    fn loader_reports_the_file_and_line_of_a_bad_field() {
        let dir = std::env::temp_dir().join(format!("euroc-loader-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let gz = |name: &str, text: &str| {
            use std::io::Write;
            let mut e = flate2::write::GzEncoder::new(File::create(dir.join(name)).unwrap(), Default::default());
            e.write_all(text.as_bytes()).unwrap();
            e.finish().unwrap();
        };
        let header = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],\
                      a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n";
        let truth = "#timestamp,q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z [],b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],\
                     b_w_RS_S_z [rad s^-1]\n10,1,0,0,0,0,0,0\n";
        gz(TRUTH_FILE, truth);
        gz(IMU_FILE, &format!("{header}0,0,0,0,0,0,9.8\r\n5,0,0,x0,0,0,9.8\r\n"));
        assert_eq!(load_from(&dir), Err("imu0.csv.gz line 3: column `w_RS_S_z`: cannot parse `x0`".to_string()));
        gz(IMU_FILE, &format!("{header}5,0,0,0,0,0,9.8\r\n5,0,0,0,0,0,9.8\r\n"));
        assert_eq!(load_from(&dir), Err("imu0.csv.gz line 3: timestamp 5 does not follow 5".to_string()));
        gz(IMU_FILE, &format!("{header}0,0,0,0,0,0,9.8\r\n"));
        let rec = load_from(&dir).unwrap();
        assert_eq!((rec.imu.len(), rec.truth[0].t), (1, 1e-8));
        gz(TRUTH_FILE, &truth.replace("10,1,0,0,0", "10,1.01,0,0,0"));
        assert_eq!(load_from(&dir), Err("groundtruth.csv.gz line 2: quaternion norm 1.01, not close to 1".to_string()));
        gz(TRUTH_FILE, &truth.replace("q_RS_y", "q_y"));
        assert_eq!(load_from(&dir), Err("groundtruth.csv.gz line 1: no column `q_RS_y`".to_string()));
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(load_from(&dir).unwrap_err().contains("imu0.csv.gz"));
    }

    #[test]
    fn gyro_at_rest_matches_the_ground_truth_bias() {
        let rec = recording();
        let first = rec.truth[0];
        // The 200th is 64 ns before the first truth: the same instant to the stamps' rounding, still at rest.
        let rest: Vec<&ImuSample> = rec.imu.iter().filter(|s| s.t < first.t).collect();
        assert_eq!(rest.len(), 200);
        // The figures data/README.md (and the shared copy's README) give: (-0.0017, 0.0202, 0.0778) rad/s.
        let readme = [-0.0017, 0.0202, 0.0778];
        for (k, readme) in readme.iter().enumerate() {
            let mean = rest.iter().map(|s| s.gyro[k]).sum::<f64>() / rest.len() as f64;
            assert!((mean - readme).abs() < 5e-5, "axis {k}: mean gyro {mean}, README {readme}");
            assert!((mean - first.bias[k]).abs() < 0.003, "axis {k}: mean gyro {mean}, b_w {}", first.bias[k]);
        }
    }

    #[test]
    fn frames_the_accelerometer_and_gyro_agree_with_the_ground_truth() {
        let rec = recording();
        // At rest the accelerometer reads +g along the body's up: the world z axis seen from the body.
        let rest: Vec<&ImuSample> = rec.imu.iter().filter(|s| s.t < rec.truth[0].t).collect();
        let mean = [0, 1, 2].map(|k| rest.iter().map(|s| s.accel[k]).sum::<f64>() / rest.len() as f64);
        let up = rotate(&quat_conj(&rec.truth[0].q), &[0.0, 0.0, 1.0]);
        // 0.43 deg apart, 9.800 m/s^2: the accelerometer bias b_a (0.14 m/s^2) allows 0.8 deg.
        assert!(angle3(&mean, &up) < 1f64.to_radians(), "{} deg", angle3(&mean, &up).to_degrees());
        assert!((norm3(&mean) - 9.81).abs() < 0.05);
        // Integrating the gyro minus b_w as body rates (q' = q (0, w) / 2) from the first truth follows the truth to
        // 0.72 deg over the 83.5 s; with the bias added instead, or the rates taken in the world frame, it is lost
        // within seconds.
        let mut q = rec.truth[0].q;
        let mut worst = 0.0_f64;
        let start = rec.imu.partition_point(|s| s.t < rec.truth[0].t - TIME_TOLERANCE);
        for w in rec.imu[start..].windows(2) {
            let Some(truth) = truth_at(&rec.truth, w[1].t) else { break };
            let rate = [0, 1, 2].map(|k| 0.5 * (w[0].gyro[k] + w[1].gyro[k]) - truth.bias[k]);
            let half = 0.5 * norm3(&rate) * (w[1].t - w[0].t);
            let s = if half > 0.0 { half.sin() / norm3(&rate) } else { 0.0 };
            q = quat_mul(&q, &[half.cos(), s * rate[0], s * rate[1], s * rate[2]]);
            worst = worst.max(rotation_angle_between(&q, &truth.q));
        }
        assert!(worst < 1.5f64.to_radians(), "dead reckoning {} deg off", worst.to_degrees());
    }

    /// The RMS angle, over the flight, between the accelerometer's direction and the true up: the gravity reference
    /// the baselines work from is this far off (the MAV's accelerations and rotor vibration).
    fn accelerometer_tilt_rms(rec: &Recording) -> f64 {
        let tilt: Vec<f64> = rec
            .imu
            .iter()
            .filter_map(|s| {
                truth_at(&rec.truth, s.t).map(|g| angle3(&s.accel, &rotate(&quat_conj(&g.q), &[0.0, 0.0, 1.0])))
            })
            .collect();
        (tilt.iter().map(|a| a * a).sum::<f64>() / tilt.len() as f64).sqrt()
    }

    #[test]
    fn mahony_bias_is_minus_ki_times_the_integral_on_a_synthetic_rest() {
        // Level, at rest, a known bias, the heading reference every sample: every axis observable, so the PI loop
        // (s^2 + kp s + ki = (s + 1)^2 with kp = 2, ki = 1) settles on exactly the bias within the 60 s.
        let bias = [0.01, -0.02, 0.03];
        let t: Vec<f64> = (0..12000).map(|k| k as f64 * 0.005).collect();
        let rec = Recording {
            imu: t.iter().map(|&t| ImuSample { t, gyro: bias, accel: [0.0, 0.0, 9.81] }).collect(),
            truth: t.iter().map(|&t| TruthSample { t, q: [1.0, 0.0, 0.0, 0.0], bias }).collect(),
            t0_ns: 0,
        };
        let run = mahony(&rec, 2.0, 1.0, Some(200.0));
        assert_eq!((run.t.len(), run.q.len(), run.bias.len()), (12000, 12000, 12000));
        assert_eq!(run.bias[0], [0.0; 3]);
        let last = run.bias[11999];
        assert!((0..3).all(|k| (last[k] - bias[k]).abs() < 1e-6), "{last:?}");
        assert!(rotation_angle_between(&run.q[11999], &[1.0, 0.0, 0.0, 0.0]) < 1e-6);
        // Without the heading reference the bias about the vertical (z here) is unobservable and stays at 0.
        let last = mahony(&rec, 2.0, 1.0, None).bias[11999];
        assert!((last[0] - bias[0]).abs() < 1e-6 && (last[1] - bias[1]).abs() < 1e-6 && last[2].abs() < 1e-12);
    }

    /// The mean of `values` over the last `window` seconds of the ground truth.
    fn late_mean(rec: &Recording, t: &[f64], values: &[[f64; 3]], window: f64) -> [f64; 3] {
        let end = rec.truth[rec.truth.len() - 1].t;
        let late: Vec<&[f64; 3]> =
            t.iter().zip(values).filter(|(t, _)| **t > end - window && **t <= end).map(|(_, v)| v).collect();
        [0, 1, 2].map(|k| late.iter().map(|v| v[k]).sum::<f64>() / late.len() as f64)
    }

    #[test]
    fn mahony_with_a_heading_reference_tracks_the_flight() {
        let rec = recording();
        // kp 0.5, ki 0.05: the lowest RMSE of the grid in `examples/euroc_baselines.rs` (kp 0.2..2, ki 0.01..0.1).
        let run = mahony(rec, 0.5, 0.05, Some(200.0));
        assert_eq!(run.t.len(), 17100 - 199);
        let rmse = attitude_rmse(rec, &run.t, &run.q);
        // Measured 3.37 deg (tilt 3.29, heading 0.72). The floor is the accelerometer, whose direction is 8.8 deg RMS
        // off the true up over the flight: the filter must average that down to well under half, and 4 deg leaves
        // 20 % over the measured figure for a change in ahrs's arithmetic, not for a change in the method.
        let accelerometer = accelerometer_tilt_rms(rec);
        assert!(rmse < 4f64.to_radians() && rmse < 0.5 * accelerometer, "RMSE {} deg", rmse.to_degrees());
        // Without the reference the heading drifts with the bias about the vertical (0.026 rad/s here): 72.8 deg.
        let free = mahony(rec, 0.5, 0.05, None);
        assert!(attitude_rmse(rec, &free.t, &free.q) > 45f64.to_radians());
        // The z bias over the last 10 s: 0.0672 against b_w 0.0758 rad/s. The accelerometer's non-gravity content
        // biases the integral (x and y end 0.004 and 0.013 off); 0.012 is the measured 0.0086 plus 40 %, against
        // 0.076 for an estimate that stayed at zero and 0.15 for one of the wrong sign.
        let b_w = rec.truth[rec.truth.len() - 1].bias;
        let late = late_mean(rec, &run.t, &run.bias, 10.0);
        assert!((late[2] - b_w[2]).abs() < 0.012, "z bias {} against {}", late[2], b_w[2]);
    }

    #[test]
    fn madgwick_with_a_heading_reference_tracks_the_flight_and_has_no_bias() {
        let rec = recording();
        // beta 0.1 rad/s: it must outrun the 0.079 rad/s gyro bias it cannot estimate (2 beta > |b_w|); measured 5.01
        // deg. Without the reference it drifts as Mahony does.
        let run = madgwick(rec, 0.1, Some(200.0));
        let rmse = attitude_rmse(rec, &run.t, &run.q);
        assert!(rmse < 6f64.to_radians(), "RMSE {} deg", rmse.to_degrees());
        assert!(run.bias.iter().all(|b| b.iter().all(|c| c.is_nan())));
        let free = madgwick(rec, 0.1, None);
        assert!(attitude_rmse(rec, &free.t, &free.q) > 45f64.to_radians());
    }

    #[test]
    fn quaternion_helpers_agree_with_nalgebra() {
        let mut rng = StdRng::seed_from_u64(7);
        for _ in 0..1000 {
            let (a, b) = (random_quaternion(&mut rng), random_quaternion(&mut rng));
            let v = [0; 3].map(|_| rng.random_range(-2.0..2.0));
            let s = rng.random_range(0.0..1.0);
            let product = from_na(&(na(&a) * na(&b)));
            assert!((0..4).all(|k| (quat_mul(&a, &b)[k] - product[k]).abs() < 1e-14));
            assert!((0..4).all(|k| (quat_conj(&a)[k] - from_na(&na(&a).conjugate())[k]).abs() < 1e-15));
            let rotated = na(&a) * Vector3::new(v[0], v[1], v[2]);
            assert!((0..3).all(|k| (rotate(&a, &v)[k] - rotated[k]).abs() < 1e-13));
            assert!((rotation_angle_between(&a, &b) - na(&a).angle_to(&na(&b))).abs() < 1e-7);
            assert!((rotation_angle_between(&a, &scale4(&b, -1.0)) - rotation_angle_between(&a, &b)).abs() < 1e-15);
            let mid = slerp(&a, &b, s);
            assert!(rotation_angle_between(&mid, &from_na(&na(&a).slerp(&na(&b), s))) < 1e-7);
            assert!(rotation_angle_between(&slerp(&a, &scale4(&b, -1.0), s), &mid) < 1e-7);
        }
        // Small angles keep their precision, where acos(|w|) would return 0 or 2e-8.
        let tiny = [1e-9_f64.cos(), 1e-9_f64.sin(), 0.0, 0.0];
        assert!((rotation_angle_between(&[1.0, 0.0, 0.0, 0.0], &tiny) - 2e-9).abs() < 1e-20);
        assert!((rotation_angle_between(&[1.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 1.0, 0.0]) - PI).abs() < 1e-15);
    }

    #[test]
    fn truth_at_interpolates_between_samples_and_is_none_outside() {
        let truth = &recording().truth;
        let (a, b) = (truth[100], truth[101]);
        assert_eq!(truth_at(truth, a.t), Some(a));
        let mid = truth_at(truth, 0.25 * a.t + 0.75 * b.t).unwrap();
        let expected = from_na(&na(&a.q).slerp(&na(&b.q), 0.75));
        assert!(rotation_angle_between(&mid.q, &expected) < 1e-9);
        assert!((0..3).all(|k| (mid.bias[k] - (0.25 * a.bias[k] + 0.75 * b.bias[k])).abs() < 1e-15));
        assert_eq!(truth_at(truth, truth[0].t - 1e-6), None);
        assert_eq!(truth_at(truth, truth[truth.len() - 1].t + 1e-6), None);
        assert_eq!(truth_at(truth, truth[truth.len() - 1].t), Some(truth[truth.len() - 1]));
        let gap = [a, TruthSample { t: a.t + 0.05, ..b }];
        assert_eq!(truth_at(&gap, a.t + 0.01), None);
        assert_eq!(truth_at(&[], 1.0), None);
    }

    #[test]
    fn attitude_rmse_is_the_rms_angle_to_the_truth() {
        let rec = recording();
        let t: Vec<f64> = rec.truth.iter().map(|g| g.t).collect();
        let q: Vec<[f64; 4]> = rec.truth.iter().map(|g| g.q).collect();
        assert!(attitude_rmse(rec, &t, &q) < 1e-7);
        // A 0.1 rad offset about the body x axis on the first half, 0.2 rad on the second: RMS sqrt(0.025).
        let half = q.len() / 2;
        let offset = |angle: f64| [(angle / 2.0).cos(), (angle / 2.0).sin(), 0.0, 0.0];
        let shifted: Vec<[f64; 4]> =
            q.iter().enumerate().map(|(i, g)| quat_mul(g, &offset(if i < half { 0.1 } else { 0.2 }))).collect();
        assert!((attitude_rmse(rec, &t, &shifted) - 0.025_f64.sqrt()).abs() < 1e-7);
        assert!(attitude_rmse(rec, &[100.0], &[q[0]]).is_nan());
    }
}
