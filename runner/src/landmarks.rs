//! The landmark robot (`models::commanded`) on recorded logs, as a thin user of the replay: the
//! UTIAS MRCLAM files as distributed, or the generic CSV layout. This module only says where the
//! columns are and how the filter starts; merging, gating, lockouts, scoring and outputs are the
//! replay's.

use crate::config::{FilterKind, RunConfig};
use estimator_core::nalgebra::Vector2;
use estimator_core::{Ekf, Filter, InputNoise, ProcessNoise};
use estimator_replay::{KeyTable, Outputs, Replay, ReplayError, Report, Table};
use models::commanded::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicU64;

/// Where a landmark-robot log is.
#[derive(Debug, Clone)]
pub enum Layout {
    /// Robot `robot` (1-5) of an MRCLAM dataset folder: `RobotN_Odometry.dat`,
    /// `RobotN_Measurement.dat`, `Landmark_Groundtruth.dat`, `Barcodes.dat` and, when present,
    /// `RobotN_Groundtruth.dat`, each possibly gzipped.
    Mrclam {
        /// The dataset's folder.
        dir: PathBuf,
        /// The robot, 1 to 5.
        robot: u32,
    },
    /// The generic CSV layout: `time,v,omega`; `time,landmark,range,bearing`; `landmark,xa,ya`
    /// (or `id,x,y`); and optionally `time,x,y,phi`.
    Csv {
        /// The commands, `time,v,omega`.
        inputs: PathBuf,
        /// The landmark measurements, `time,landmark,range,bearing`.
        observations: PathBuf,
        /// The landmarks' positions, `landmark,xa,ya`.
        landmarks: PathBuf,
        /// The true poses, `time,x,y,phi`, if any.
        truth: Option<PathBuf>,
    },
}

/// Finds `name` or `name.gz` in `dir`.
pub fn find(dir: &Path, name: &str) -> Result<PathBuf, ReplayError> {
    let plain = dir.join(name);
    let gz = dir.join(format!("{name}.gz"));
    if plain.exists() && gz.exists() {
        Err(ReplayError::Io {
            path: plain,
            action: "cannot choose",
            source: std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("{name}.gz is there too; remove the one that is not the recording"),
            ),
        })
    } else if plain.exists() {
        Ok(plain)
    } else if gz.exists() {
        Ok(gz)
    } else {
        Err(ReplayError::Io {
            path: plain,
            action: "cannot open",
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file (nor .gz)"),
        })
    }
}

/// A file read twice (once for where to start) must be a file: a pipe would hold only the rest
/// the second time.
pub fn require_file(path: &Path) -> Result<(), ReplayError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if std::fs::metadata(path).is_ok_and(|m| m.file_type().is_fifo() || m.file_type().is_char_device()) {
            return Err(ReplayError::Io {
                path: path.to_path_buf(),
                action: "cannot read it twice",
                source: std::io::Error::other("a pipe or device; give a file"),
            });
        }
    }
    let _ = path;
    Ok(())
}

impl Layout {
    /// The inputs and the truth are read twice (once for where to start), so they must be files.
    pub fn check_files(&self) -> Result<(), ReplayError> {
        if let Layout::Csv { inputs, truth, .. } = self {
            for path in std::iter::once(inputs).chain(truth) {
                require_file(path)?;
            }
        }
        Ok(())
    }

    /// Every file of the log that exists, for the check that none lies inside the output folder.
    pub fn files(&self) -> Vec<PathBuf> {
        match self {
            Layout::Mrclam { dir, robot } => [
                format!("Robot{robot}_Odometry.dat"),
                format!("Robot{robot}_Measurement.dat"),
                format!("Robot{robot}_Groundtruth.dat"),
                "Landmark_Groundtruth.dat".into(),
                "Barcodes.dat".into(),
            ]
            .iter()
            .filter_map(|name| find(dir, name).ok())
            .collect(),
            Layout::Csv { inputs, observations, landmarks, truth } => {
                [inputs, observations, landmarks].into_iter().chain(truth).cloned().collect()
            }
        }
    }

    fn mrclam(dir: &Path, name: &str, columns: &[&str], counter: &Arc<AtomicU64>) -> Result<Table, ReplayError> {
        Table::whitespace(&find(dir, name)?, columns, counter.clone())
    }

    /// The commands, as columns `time,v,omega`.
    pub fn inputs(&self, counter: &Arc<AtomicU64>) -> Result<Table, ReplayError> {
        match self {
            Layout::Mrclam { dir, robot } => {
                Self::mrclam(dir, &format!("Robot{robot}_Odometry.dat"), &["time", "v", "omega"], counter)
            }
            Layout::Csv { inputs, .. } => Table::csv(inputs, counter.clone()),
        }
    }

    /// The sightings, `time,<key>,range,bearing`, and the name of the key column.
    pub fn observations(&self, counter: &Arc<AtomicU64>) -> Result<(Table, &'static str), ReplayError> {
        match self {
            Layout::Mrclam { dir, robot } => Ok((
                Self::mrclam(
                    dir,
                    &format!("Robot{robot}_Measurement.dat"),
                    &["time", "barcode", "range", "bearing"],
                    counter,
                )?,
                "barcode",
            )),
            Layout::Csv { observations, .. } => Ok((Table::csv(observations, counter.clone())?, "landmark")),
        }
    }

    /// The ground truth, `time,x,y,phi`, if there is one.
    pub fn truth(&self, counter: &Arc<AtomicU64>) -> Result<Option<Table>, ReplayError> {
        match self {
            Layout::Mrclam { dir, robot } => match find(dir, &format!("Robot{robot}_Groundtruth.dat")) {
                Ok(path) => Ok(Some(Table::whitespace(&path, &["time", "x", "y", "phi"], counter.clone())?)),
                Err(_) => Ok(None),
            },
            Layout::Csv { truth: Some(path), .. } => Table::csv(path, counter.clone()).map(Some),
            Layout::Csv { truth: None, .. } => Ok(None),
        }
    }

    /// The landmark positions by the key the sightings carry. For MRCLAM that is the barcode:
    /// `Barcodes.dat` maps subjects to barcodes, `Landmark_Groundtruth.dat` gives the landmark
    /// subjects' positions, and the barcodes of the robots (subjects 1-5) are ignored. A subject
    /// or barcode defined twice is an error naming the line.
    pub fn landmarks(&self) -> Result<KeyTable<2>, ReplayError> {
        let counter = Arc::new(AtomicU64::new(0));
        match self {
            Layout::Mrclam { dir, .. } => {
                let positions = KeyTable::read(
                    Self::mrclam(dir, "Landmark_Groundtruth.dat", &["subject", "xa", "ya", "x_std", "y_std"], &counter)
                        .map(|mut t| {
                            t.ignore("x_std");
                            t.ignore("y_std");
                            t
                        })?,
                    "subject",
                    &["xa", "ya"],
                )?;
                let mut barcodes = Self::mrclam(dir, "Barcodes.dat", &["subject", "barcode"], &counter)?;
                let mut keys = KeyTable::new();
                let mut seen_subjects = std::collections::BTreeMap::new();
                let mut seen_barcodes = std::collections::BTreeMap::new();
                while barcodes.advance()? {
                    let (subject, barcode) = (barcodes.integer(0)?, barcodes.integer(1)?);
                    let duplicate = |what: &str, value: i64, first: u64| ReplayError::Parse {
                        path: barcodes.path().to_path_buf(),
                        line: barcodes.line(),
                        message: format!("{what} {value} is already defined on line {first}"),
                    };
                    if let Some(first) = seen_subjects.insert(subject, barcodes.line()) {
                        return Err(duplicate("subject", subject, first));
                    }
                    if let Some(first) = seen_barcodes.insert(barcode, barcodes.line()) {
                        return Err(duplicate("barcode", barcode, first));
                    }
                    match positions.get(subject) {
                        Some(p) => {
                            keys.insert(barcode, *p);
                        }
                        None if (1..=5).contains(&subject) => keys.ignore(barcode),
                        None => {}
                    }
                }
                Ok(keys)
            }
            Layout::Csv { landmarks, .. } => {
                let mut table = Table::csv(landmarks, counter)?;
                table.rename("id", "landmark")?;
                table.rename("x", "xa")?;
                table.rename("y", "ya")?;
                KeyTable::read(table, "landmark", &["xa", "ya"])
            }
        }
    }
}

/// Where the filter starts: the time and the pose.
pub fn start(layout: &Layout, config: &RunConfig) -> Result<(Option<f64>, CommandedUnicycleState), ReplayError> {
    let counter = Arc::new(AtomicU64::new(0));
    let first_input = {
        let mut t = layout.inputs(&counter)?;
        let time = t.resolve(&["time"], &["v", "omega"])?[0].unwrap_or_default();
        if t.advance()? { Some(t.time(time)?) } else { None }
    };
    if let Some(p) = config.initial_pose {
        return Ok((first_input, CommandedUnicycleState { x: p.x, y: p.y, phi: p.phi }));
    }
    let Some(mut truth) = layout.truth(&counter)? else {
        return Err(ReplayError::Setting {
            setting: "initial_pose",
            message: "there is no truth to take the start pose from: give --initial-pose x,y,phi or \
                      [initial_pose] in the configuration"
                .into(),
        });
    };
    // The truth may name the parameters too (they are scored); only the pose is needed here.
    let cols = truth.resolve(&["time", "x", "y", "phi"], &["b", "s"])?;
    let col = |i: usize| cols[i].unwrap_or_default();
    // Start where both the commands and the truth exist: at the first truth row not before the
    // first command.
    // The rows are in time order (the replay refuses a file that is not), so the first such row
    // is the earliest.
    while truth.advance()? {
        let t = truth.time(col(0))?;
        if first_input.is_none_or(|t0| t >= t0) {
            let pose = CommandedUnicycleState {
                x: truth.number(col(1))?,
                y: truth.number(col(2))?,
                phi: truth.number(col(3))?,
            };
            return Ok((Some(t), pose));
        }
    }
    Err(ReplayError::Columns {
        path: truth.path().to_path_buf(),
        message: "no truth row at or after the first command, to start from".into(),
    })
}

/// Runs the configured filter over the log; with `outputs`, stages `estimates.csv` and
/// `parameters.svg` there.
pub fn run(
    layout: &Layout,
    config: &RunConfig,
    progress: bool,
    outputs: Option<&mut Outputs>,
) -> Result<Report, ReplayError> {
    run_with_landmarks(layout, config, progress, outputs, layout.landmarks()?)
}

/// [`run`] with the landmark table already read (it is read once, for the filter and the plot).
pub fn run_with_landmarks(
    layout: &Layout,
    config: &RunConfig,
    progress: bool,
    outputs: Option<&mut Outputs>,
    keys: KeyTable<2>,
) -> Result<Report, ReplayError> {
    layout.check_files()?;
    let settings = config.settings(progress)?;
    let (start, pose) = start(layout, config)?;
    let settings = estimator_replay::Settings { start, ..settings };
    let (p, b, s) = (config.pose_std, config.bias, config.scale);
    let input_noise =
        InputNoise::Density(CommandedUnicycleInput { v: config.input_noise.v, omega: config.input_noise.omega });
    let noise = CommandedUnicycleNoise {
        range_bearing: RangeBearing { range: config.measurement_std.range, bearing: config.measurement_std.bearing },
    };
    let params = CommandedUnicycleParams { b: b.mean, s: s.mean };
    let filter_error = |e| ReplayError::Filter { context: format!("filter {}", config.filter.name()), source: e };
    let CommandedUnicycleState { x, y, phi } = pose;
    match config.filter {
        FilterKind::Plain => {
            let ekf = PlainEkf::new(PlainEkfInit {
                mean: PlainEkfAugmented { x, y, phi },
                std: PlainEkfAugmented { x: p.x, y: p.y, phi: p.phi },
                process_noise: ProcessNoise::default(),
                input_noise,
                params,
                measurement_noise: noise,
            })
            .map_err(filter_error)?;
            replay(ekf, layout, settings, outputs, keys)
        }
        FilterKind::Bias => {
            let ekf = BiasEkf::new(BiasEkfInit {
                mean: BiasEkfAugmented { x, y, phi, b: b.mean },
                std: BiasEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: b.std },
                process_noise: ProcessNoise::Density(BiasEkfAugmented { b: b.walk, ..Default::default() }),
                input_noise,
                params,
                measurement_noise: noise,
            })
            .map_err(filter_error)?;
            replay(ekf, layout, settings, outputs, keys)
        }
        FilterKind::BiasScale => {
            let ekf = BiasScaleEkf::new(BiasScaleEkfInit {
                mean: BiasScaleEkfAugmented { x, y, phi, b: b.mean, s: s.mean },
                std: BiasScaleEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: b.std, s: s.std },
                process_noise: ProcessNoise::Density(BiasScaleEkfAugmented {
                    b: b.walk,
                    s: s.walk,
                    ..Default::default()
                }),
                input_noise,
                params,
                measurement_noise: noise,
            })
            .map_err(filter_error)?;
            replay(ekf, layout, settings, outputs, keys)
        }
    }
}

fn replay<F, const N: usize>(
    ekf: Ekf<F, 3, 2, 2, N, N>,
    layout: &Layout,
    settings: estimator_replay::Settings,
    outputs: Option<&mut Outputs>,
    keys: KeyTable<2>,
) -> Result<Report, ReplayError>
where
    F: Filter<3, 2, 2, N, N, Model = CommandedUnicycle> + 'static,
{
    let replay = Replay::new(ekf).settings(settings);
    let counter = replay.counter();
    let (observations, key) = layout.observations(&counter)?;
    let mut replay = replay
        .inputs_from(layout.inputs(&counter)?)?
        .observation_from::<RangeBearing, 2, 2>(observations, Some((key, keys)))?;
    if let Some(truth) = layout.truth(&counter)? {
        replay = replay.truth_from(truth)?;
    }
    replay.run(outputs)
}

/// The landmark positions, for the trajectory plot.
pub fn landmark_positions(keys: &KeyTable<2>) -> Vec<(f64, f64)> {
    keys.iter().map(|(_, p): (i64, &Vector2<f64>)| (p[0], p[1])).collect()
}

/// The estimated path against the truth, with the landmarks, staged as `trajectory.svg`.
pub fn plot_trajectory(
    outputs: &mut Outputs,
    report: &Report,
    landmarks: &[(f64, f64)],
    title: &str,
) -> Result<(), ReplayError> {
    let label = format!("{} EKF", report.filter);
    // The track holds the truth's components in the filter's order: x, y first when present.
    let has_xy = report.truth_columns.starts_with(&[0, 1]);
    let truth = if has_xy { report.track.iter().map(|p| (p.truth[0], p.truth[1])).collect() } else { Vec::new() };
    let paths = [
        estimator_plots::PathSeries { label: "ground truth", points: truth, color: None },
        estimator_plots::PathSeries {
            label: &label,
            points: report.path.iter().map(|(_, v)| (v[0], v[1])).collect(),
            color: Some(0),
        },
    ];
    outputs.draw("trajectory.svg", || estimator_plots::trajectory_svg(title, &paths, landmarks))
}
