//! Outputs that are never half written: every file goes to a temporary name in the same folder and
//! is renamed into place when the whole run has succeeded, so a failure (a full disk, a bad row, a
//! plot that cannot be drawn) leaves the previous results as they were. Files a run owns but did
//! not produce this time (a parameter plot of a filter without parameters) are removed, so stale
//! figures never sit beside new numbers.

use crate::error::ReplayError;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A set of output files staged in one folder and committed together.
#[derive(Debug)]
pub struct Outputs {
    dir: PathBuf,
    /// The folder did not exist before: a run that fails removes it again if it is still empty.
    created: bool,
    staged: Vec<(PathBuf, PathBuf)>,
    owned: Vec<String>,
}

impl Outputs {
    /// Stages outputs in `dir`, creating it if needed.
    pub fn new(dir: &Path) -> Result<Self, ReplayError> {
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|source| ReplayError::Io {
            path: dir.to_path_buf(),
            action: "cannot create the output folder",
            source,
        })?;
        remove_abandoned(dir);
        Ok(Outputs { dir: dir.to_path_buf(), created, staged: Vec::new(), owned: Vec::new() })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Declares that this run owns `name`: if it is not staged by the time of the commit, an old
    /// file of that name is removed.
    pub fn own(&mut self, name: &str) {
        if !self.owned.iter().any(|n| n == name) {
            self.owned.push(name.to_string());
        }
    }

    /// The temporary path to write `name` to; it becomes `dir/name` at the commit.
    pub fn stage(&mut self, name: &str) -> PathBuf {
        self.own(name);
        let tmp = self.dir.join(format!(".{name}.{}.partial", std::process::id()));
        self.staged.push((tmp.clone(), self.dir.join(name)));
        tmp
    }

    /// Draws a staged figure: `draw` writes to the temporary path, and a failure names it.
    pub fn draw(
        &mut self,
        name: &str,
        draw: impl FnOnce(&Path) -> Result<(), Box<dyn std::error::Error>>,
    ) -> Result<(), ReplayError> {
        let tmp = self.stage(name);
        draw(&tmp).map_err(|e| ReplayError::Output { path: tmp.clone(), message: e.to_string() })
    }

    /// Opens a staged file for buffered writing.
    pub fn create(&mut self, name: &str) -> Result<(PathBuf, std::io::BufWriter<std::fs::File>), ReplayError> {
        let tmp = self.stage(name);
        let file = std::fs::File::create(&tmp).map_err(|source| ReplayError::Io {
            path: tmp.clone(),
            action: "cannot create",
            source,
        })?;
        Ok((tmp, std::io::BufWriter::new(file)))
    }

    /// Renames every staged file into place and removes owned files that were not staged.
    /// Returns the final paths.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, ReplayError> {
        self.created = false;
        // First make sure every rename can succeed, so a blocked target leaves everything as it was.
        for (_, path) in &self.staged {
            if path.is_dir() {
                return Err(ReplayError::Io {
                    path: path.clone(),
                    action: "cannot write the output",
                    source: std::io::Error::new(std::io::ErrorKind::IsADirectory, "a folder is in the way"),
                });
            }
        }
        let mut done = Vec::new();
        while let Some((tmp, path)) = self.staged.first().cloned() {
            std::fs::rename(&tmp, &path).map_err(|source| ReplayError::Io {
                path: path.clone(),
                action: "cannot move the finished output into place",
                source,
            })?;
            self.staged.remove(0);
            done.push(path);
        }
        for name in &self.owned {
            let path = self.dir.join(name);
            if !done.contains(&path) && path.is_file() {
                std::fs::remove_file(&path).map_err(|source| ReplayError::Io {
                    path: path.clone(),
                    action: "cannot remove the stale output",
                    source,
                })?;
            }
        }
        Ok(done)
    }
}

impl Drop for Outputs {
    /// An uncommitted run leaves no temporary files behind.
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
        if self.created {
            // Only an empty folder is removed.
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// Removes the temporary files of runs that were killed before they could clean up (`kill`,
/// a power cut): `.<name>.<pid>.partial` whose process no longer exists. Where a process's
/// liveness cannot be told (no `/proc`), nothing is removed.
fn remove_abandoned(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    if !Path::new("/proc/self").exists() {
        return;
    }
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().to_string();
        let Some(stem) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".partial")) else { continue };
        let Some(pid) = stem.rsplit('.').next().and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Finishes a buffered file: flush and sync, so an error of a full disk surfaces here, named.
pub fn finish(path: &Path, out: std::io::BufWriter<std::fs::File>) -> Result<(), ReplayError> {
    let io = |source| ReplayError::Io { path: path.to_path_buf(), action: "cannot write", source };
    let file = out.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)
}

/// Writes a line, naming the file on failure.
pub fn line(path: &Path, out: &mut impl Write, text: std::fmt::Arguments) -> Result<(), ReplayError> {
    out.write_fmt(text).and_then(|_| out.write_all(b"\n")).map_err(|source| ReplayError::Io {
        path: path.to_path_buf(),
        action: "cannot write",
        source,
    })
}

/// Keeps at most `cap` evenly spaced items of a stream of any length: when full, every other item
/// is dropped and the stride doubles. Plots and tracks stay bounded however long the log.
#[derive(Debug, Clone)]
pub struct Decimator<T> {
    items: Vec<T>,
    cap: usize,
    stride: usize,
    seen: usize,
}

impl<T> Decimator<T> {
    /// At most `cap` items (at least 2).
    pub fn new(cap: usize) -> Self {
        Decimator { items: Vec::new(), cap: cap.max(2), stride: 1, seen: 0 }
    }

    /// Offers the next item of the stream.
    pub fn push(&mut self, item: T) {
        if self.seen.is_multiple_of(self.stride) {
            if self.items.len() == self.cap {
                let mut keep = false;
                self.items.retain(|_| {
                    keep = !keep;
                    keep
                });
                self.stride *= 2;
                if !self.seen.is_multiple_of(self.stride) {
                    self.seen += 1;
                    return;
                }
            }
            self.items.push(item);
        }
        self.seen += 1;
    }

    /// The kept items, in stream order.
    pub fn items(&self) -> &[T] {
        &self.items
    }

    /// Takes the kept items.
    pub fn into_items(self) -> Vec<T> {
        self.items
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimator_keeps_evenly_spaced_items_within_its_cap() {
        let mut d = Decimator::new(8);
        for i in 0..1000 {
            d.push(i);
        }
        let items = d.items();
        assert!(items.len() <= 8 && items.len() >= 4, "{items:?}");
        assert_eq!(items[0], 0);
        let steps: Vec<i32> = items.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(steps.iter().all(|&s| s == steps[0]), "uneven: {items:?}");
        let mut small = Decimator::new(8);
        for i in 0..5 {
            small.push(i);
        }
        assert_eq!(small.items(), &[0, 1, 2, 3, 4]);
    }

    #[test]
    fn a_failed_run_leaves_old_outputs_and_no_temporaries() {
        let dir = std::env::temp_dir().join(format!("replay-outputs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join("a.csv"), "old").expect("write");
        {
            let mut out = Outputs::new(&dir).expect("outputs");
            let (tmp, mut w) = out.create("a.csv").expect("create");
            line(&tmp, &mut w, format_args!("new")).expect("write");
            finish(&tmp, w).expect("finish");
            // Dropped without a commit: the run failed.
        }
        assert_eq!(std::fs::read_to_string(dir.join("a.csv")).expect("read"), "old");
        assert_eq!(std::fs::read_dir(&dir).expect("dir").count(), 1, "a temporary file was left behind");
        // A committed run replaces it and removes the owned file it did not produce.
        std::fs::write(dir.join("b.svg"), "stale").expect("write");
        let mut out = Outputs::new(&dir).expect("outputs");
        out.own("b.svg");
        let (tmp, mut w) = out.create("a.csv").expect("create");
        line(&tmp, &mut w, format_args!("new")).expect("write");
        finish(&tmp, w).expect("finish");
        out.commit().expect("commit");
        assert_eq!(std::fs::read_to_string(dir.join("a.csv")).expect("read"), "new\n");
        assert!(!dir.join("b.svg").exists(), "stale plot left beside new results");
        // A folder where an output should go: nothing is replaced, no temporary is left.
        std::fs::create_dir_all(dir.join("c.svg")).expect("dir");
        let mut out = Outputs::new(&dir).expect("outputs");
        for name in ["a.csv", "c.svg"] {
            let (tmp, mut w) = out.create(name).expect("create");
            line(&tmp, &mut w, format_args!("newer")).expect("write");
            finish(&tmp, w).expect("finish");
        }
        assert!(out.commit().unwrap_err().to_string().contains("c.svg"));
        assert_eq!(std::fs::read_to_string(dir.join("a.csv")).expect("read"), "new\n");
        assert_eq!(std::fs::read_dir(&dir).expect("dir").count(), 2, "a temporary file was left behind");
        // A killed run's temporary file is removed by the next run; a live process's is kept.
        std::fs::write(dir.join(".a.csv.4000000000.partial"), "killed").expect("write");
        let live = dir.join(format!(".a.csv.{}.partial", std::process::id()));
        std::fs::write(&live, "running").expect("write");
        drop(Outputs::new(&dir).expect("outputs"));
        assert!(!dir.join(".a.csv.4000000000.partial").exists(), "an abandoned temporary was left");
        assert!(live.exists());
        std::fs::remove_file(live).expect("remove");
        // A folder made for a run that fails is not left behind.
        let fresh = dir.join("fresh");
        drop(Outputs::new(&fresh).expect("outputs"));
        assert!(!fresh.exists(), "an empty output folder was left by a failed run");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
