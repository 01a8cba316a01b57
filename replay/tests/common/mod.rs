//! What the replay's test files share: a temporary folder, the bias filter, and a good log.

// Each test file uses a part of it.
#![allow(dead_code)]

use estimator_replay::{KeyTable, Replay, ReplayError, Report, Settings, Table};
use models::commanded::*;
use std::path::{Path, PathBuf};

mod filters;
#[allow(unused_imports)]
pub use filters::{ekf, gyro_bias};

pub fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("replay-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A landmark at (5, 0); the robot drives along x at 0.5 m/s and sees it every 0.5 s.
pub fn good_log(d: &Path) {
    let mut inputs = String::from("time,v,omega\n");
    let mut obs = String::from("time,range,bearing,xa,ya\n");
    for k in 0..40 {
        let t = k as f64 * 0.25;
        inputs.push_str(&format!("{t},0.5,0.0\n"));
        if k % 2 == 1 {
            obs.push_str(&format!("{t},{},0.0,5.0,0.0\n", 5.0 - 0.5 * t));
        }
    }
    std::fs::write(d.join("inputs.csv"), inputs).expect("write");
    std::fs::write(d.join("obs.csv"), obs).expect("write");
}

/// The good log's files in `d` replayed through the bias filter with `settings`.
pub fn replay(d: &Path, settings: Settings) -> Result<Report, ReplayError> {
    Replay::new(ekf())
        .settings(settings)
        .inputs(d.join("inputs.csv"))?
        .observation(RangeBearing::observed(), d.join("obs.csv"))?
        .run(None)
}

/// Rewrites the file `name` in `d` line by line: `edit(i, line)` is line i's new text (`None`
/// drops it; line 0 is the header).
pub fn rewrite_lines(d: &Path, name: &str, edit: impl Fn(usize, &str) -> Option<String>) {
    let text = std::fs::read_to_string(d.join(name)).expect("read");
    let lines: Vec<String> = text.lines().enumerate().filter_map(|(i, l)| edit(i, l)).collect();
    std::fs::write(d.join(name), lines.join("\n") + "\n").expect("write");
}

/// The landmark table `text` (`landmark,xa,ya` rows), written to `landmarks.csv` in `d` and read.
pub fn landmarks(d: &Path, text: &str) -> Result<KeyTable<2>, ReplayError> {
    std::fs::write(d.join("landmarks.csv"), text).expect("write");
    KeyTable::read(Table::csv(&d.join("landmarks.csv"), Default::default())?, "landmark", &["xa", "ya"])
}

/// The inputs and the sightings `keyed.csv` in `d` replayed through the bias filter, each
/// sighting's landmark looked up in `keys` by its `landmark` column.
pub fn keyed_replay(d: &Path, keys: KeyTable<2>) -> Result<Report, ReplayError> {
    Replay::new(ekf())
        .inputs(d.join("inputs.csv"))?
        .observation_keyed(RangeBearing::observed(), d.join("keyed.csv"), "landmark", keys)?
        .run(None)
}
