//! Outputs that are never half written and never written anywhere else.
//!
//! Every file goes to a temporary in the same folder, created exclusively under an unpredictable
//! name (`O_EXCL`, through [`tempfile`]: a link planted in the folder is never followed), and the
//! whole set is renamed into place when the run has succeeded. The commit holds a lock on the
//! folder, so two runs into one folder leave one run's complete set, never a mix; and it is all
//! or nothing: the files it replaces are kept aside until every rename has succeeded, and put
//! back if one fails. Files a run owns but did not produce this time (a parameter plot of a
//! filter without parameters) are removed in the same commit, so stale figures never sit beside
//! new numbers. A run that fails, or is interrupted (see [`remove_temporaries`]), leaves the
//! previous results as they were and no temporary behind.

use crate::error::ReplayError;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The temporaries of every live [`Outputs`] of this process, for [`remove_temporaries`]; a
/// temporary is created and registered under this lock, and a commit holds it throughout.
static TEMPORARIES: Mutex<Registry> = Mutex::new(Registry { paths: Vec::new(), closed: false, committed: false });

#[derive(Debug)]
struct Registry {
    paths: Vec<PathBuf>,
    /// [`remove_temporaries`] ran: the process is ending, and nothing more is staged or committed.
    closed: bool,
    /// Some commit of this process completed.
    committed: bool,
}

fn registry() -> std::sync::MutexGuard<'static, Registry> {
    TEMPORARIES.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// What an interruption left: whether a commit had already put this process's outputs in place.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interrupted {
    /// No output was committed: the folders are as they were before the run.
    NothingWritten,
    /// A commit had completed before the interruption: its outputs are in place, whole.
    Written,
}

/// Removes every temporary file that the outputs of this process have staged and not yet
/// committed, and refuses every later stage and commit. For a signal handler (Ctrl-C, SIGHUP,
/// SIGTERM) that ends the process: the run's partial files go with it, the previous results stay.
/// A commit under way finishes first (they share a lock), so the answer says which happened.
pub fn remove_temporaries() -> Interrupted {
    let mut registry = registry();
    registry.closed = true;
    for path in registry.paths.drain(..) {
        let _ = std::fs::remove_file(path);
    }
    if registry.committed { Interrupted::Written } else { Interrupted::NothingWritten }
}

fn interrupted(path: &Path) -> ReplayError {
    ReplayError::Io {
        path: path.to_path_buf(),
        action: "cannot write",
        source: std::io::Error::new(std::io::ErrorKind::Interrupted, "the run was interrupted"),
    }
}

/// The middle of a temporary's name, `.<name>.estimate-<pid>-<random>.partial`: what marks it
/// as this tool's.
const MARK: &str = "estimate-";

/// One staged file: where it is written, and where it goes at the commit.
#[derive(Debug)]
struct Staged {
    tmp: tempfile::TempPath,
    target: PathBuf,
}

/// A set of output files staged in one folder and committed together.
#[derive(Debug)]
pub struct Outputs {
    dir: PathBuf,
    /// The folder did not exist before: a run that fails removes it again if it is still empty.
    created: bool,
    staged: Vec<Staged>,
    owned: Vec<String>,
    /// A test's injected failure: the rename of the staged file with this index fails.
    #[cfg(test)]
    fail_rename: Option<usize>,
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
        Ok(Outputs {
            dir: dir.to_path_buf(),
            created,
            staged: Vec::new(),
            owned: Vec::new(),
            #[cfg(test)]
            fail_rename: None,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Refuses an input that lies inside the output folder: a run replaces that folder's files,
    /// so it could overwrite its own log.
    pub fn refuse_input(&self, input: &Path) -> Result<(), ReplayError> {
        let (Ok(dir), Ok(file)) = (self.dir.canonicalize(), input.canonicalize()) else { return Ok(()) };
        if file.starts_with(&dir) {
            return Err(ReplayError::Io {
                path: input.to_path_buf(),
                action: "cannot read an input inside the output folder",
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    format!(
                        "a run replaces the files of {}; choose another output folder",
                        crate::error::shown(&self.dir)
                    ),
                ),
            });
        }
        Ok(())
    }

    /// Declares that this run owns `name`: if it is not staged by the time of the commit, an old
    /// file of that name is removed.
    pub fn own(&mut self, name: &str) {
        if !self.owned.iter().any(|n| n == name) {
            self.owned.push(name.to_string());
        }
    }

    /// A new temporary file for `name`, created exclusively; it becomes `dir/name` at the commit.
    fn stage(&mut self, name: &str) -> Result<(PathBuf, std::fs::File), ReplayError> {
        self.own(name);
        // Created and registered under the lock: an interruption either removes it or comes first.
        let mut registered = registry();
        if registered.closed {
            return Err(interrupted(&self.dir.join(name)));
        }
        let file = temporary(&self.dir, name).map_err(|source| ReplayError::Io {
            path: self.dir.join(name),
            action: "cannot create a temporary file for",
            source,
        })?;
        let (file, tmp) = file.into_parts();
        let path = tmp.to_path_buf();
        registered.paths.push(path.clone());
        drop(registered);
        remove_abandoned(&self.dir, name, &path);
        self.staged.push(Staged { tmp, target: self.dir.join(name) });
        Ok((path, file))
    }

    /// Draws a staged figure: `draw` renders it, and a failure names the file.
    pub fn draw(
        &mut self,
        name: &str,
        draw: impl FnOnce() -> Result<String, Box<dyn std::error::Error>>,
    ) -> Result<(), ReplayError> {
        let (tmp, file) = self.stage(name)?;
        let text = draw().map_err(|e| ReplayError::Output { path: self.dir.join(name), message: e.to_string() })?;
        let mut out = std::io::BufWriter::new(file);
        out.write_all(text.as_bytes()).map_err(|source| ReplayError::Io {
            path: tmp.clone(),
            action: "cannot write",
            source,
        })?;
        finish(&tmp, out)
    }

    /// Opens a staged file for buffered writing.
    pub fn create(&mut self, name: &str) -> Result<(PathBuf, std::io::BufWriter<std::fs::File>), ReplayError> {
        let (tmp, file) = self.stage(name)?;
        Ok((tmp, std::io::BufWriter::new(file)))
    }

    /// Renames every staged file into place and removes owned files that were not staged, all
    /// or nothing, under the folder's lock. Returns the final paths.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, ReplayError> {
        let _lock = lock(&self.dir)?;
        // Held to the end: a signal's cleanup waits for the commit rather than break it.
        let mut registered = registry();
        if registered.closed {
            return Err(interrupted(&self.dir));
        }
        // A folder where a file should go: refused before anything moves.
        for s in &self.staged {
            if s.target.is_dir() {
                return Err(ReplayError::Io {
                    path: s.target.clone(),
                    action: "cannot write the output",
                    source: std::io::Error::new(std::io::ErrorKind::IsADirectory, "a folder is in the way"),
                });
            }
        }
        // Owned and not produced this time (`swap` moves only what is a file).
        let stale: Vec<PathBuf> = self
            .owned
            .iter()
            .map(|n| self.dir.join(n))
            .filter(|p| !self.staged.iter().any(|s| &s.target == p))
            .collect();
        // The files replaced or removed, kept aside until the end: (where it was, where it is).
        let mut aside: Vec<(PathBuf, tempfile::TempPath)> = Vec::new();
        let mut placed: Vec<PathBuf> = Vec::new();
        let result = self.swap(&stale, &mut aside, &mut placed);
        if let Err(e) = result {
            // Put everything back as it was; a new file without an old one is removed.
            for path in placed.iter().rev() {
                if !aside.iter().any(|(p, _)| p == path) {
                    let _ = std::fs::remove_file(path);
                }
            }
            for (path, kept) in aside.into_iter().rev() {
                let _ = kept.persist(&path);
            }
            return Err(e);
        }
        // The old files go (the kept-aside temporaries delete themselves).
        drop(aside);
        self.created = false;
        registered.committed = true;
        forget(&mut registered, &self.staged);
        for s in self.staged.drain(..) {
            // Already renamed: nothing left to delete.
            let _ = s.tmp.keep();
        }
        Ok(placed)
    }

    /// The moves of a commit, recorded in `aside` and `placed` so a failure can undo them.
    fn swap(
        &self,
        stale: &[PathBuf],
        aside: &mut Vec<(PathBuf, tempfile::TempPath)>,
        placed: &mut Vec<PathBuf>,
    ) -> Result<(), ReplayError> {
        let io = |path: &Path, action, source| ReplayError::Io { path: path.to_path_buf(), action, source };
        for path in self.staged.iter().map(|s| &s.target).chain(stale) {
            if !path.is_file() {
                continue;
            }
            // A fresh exclusive name to move the old file to; the rename replaces it.
            let keep = temporary(&self.dir, &file_name(path))
                .map_err(|e| io(path, "cannot set the old output aside", e))?
                .into_temp_path();
            std::fs::rename(path, &keep).map_err(|e| io(path, "cannot set the old output aside", e))?;
            aside.push((path.clone(), keep));
        }
        for (i, s) in self.staged.iter().enumerate() {
            #[cfg(test)]
            if self.fail_rename == Some(i) {
                return Err(io(
                    &s.target,
                    "cannot move the finished output into place",
                    std::io::Error::other("injected"),
                ));
            }
            let _ = i;
            // Widens the window in which another process's commit could interleave.
            #[cfg(test)]
            std::thread::sleep(std::time::Duration::from_millis(2));
            std::fs::rename(&s.tmp, &s.target)
                .map_err(|e| io(&s.target, "cannot move the finished output into place", e))?;
            placed.push(s.target.clone());
        }
        Ok(())
    }
}

impl Drop for Outputs {
    /// An uncommitted run leaves no temporary files behind.
    fn drop(&mut self) {
        forget(&mut registry(), &self.staged);
        // The staged TempPaths delete their files as they drop.
        self.staged.clear();
        if self.created {
            // Only an empty folder is removed.
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// A new temporary of `name` in `dir`, `.<name>.estimate-<pid>-<random>.partial`, created
/// exclusively, with the permissions of an ordinary new file (0666 less the umask) rather than
/// tempfile's private 0600, since it becomes the output.
fn temporary(dir: &Path, name: &str) -> std::io::Result<tempfile::NamedTempFile> {
    let prefix = format!(".{name}.{MARK}{}-", std::process::id());
    let mut b = tempfile::Builder::new();
    b.prefix(&prefix).suffix(".partial");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(0o666));
    }
    b.tempfile_in(dir)
}

/// Takes staged files out of the registry: committed (renamed) or dropped (deleted).
fn forget(registered: &mut Registry, staged: &[Staged]) {
    registered.paths.retain(|p| !staged.iter().any(|s| p.as_path() == s.tmp.as_ref() as &Path));
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())
}

/// The folder's lock, held for a commit: a concurrent run's commit waits for this one.
#[cfg(unix)]
fn lock(dir: &Path) -> Result<std::fs::File, ReplayError> {
    let io = |source| ReplayError::Io { path: dir.to_path_buf(), action: "cannot lock the output folder", source };
    // A directory's own descriptor: no lock file to plant a link at, nothing left behind.
    let handle = std::fs::File::open(dir).map_err(io)?;
    handle.lock().map_err(io)?;
    Ok(handle)
}

#[cfg(not(unix))]
fn lock(dir: &Path) -> Result<(), ReplayError> {
    let _ = dir;
    Ok(())
}

/// Removes the temporaries of `name` left by runs of this tool that were killed before they could
/// clean up (`kill -9`, a power cut): `.<name>.estimate-<pid>-<random>.partial`, a plain file (not
/// a link) with the owner of `ours` (the temporary just made), whose process no longer exists.
/// Where a process's liveness cannot be told (no `/proc`), nothing is removed.
fn remove_abandoned(dir: &Path, name: &str, ours: &Path) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if !Path::new("/proc/self").exists() {
            return;
        }
        let (Ok(entries), Ok(mine)) = (std::fs::read_dir(dir), std::fs::symlink_metadata(ours)) else { return };
        let prefix = format!(".{name}.{MARK}");
        for entry in entries.flatten() {
            let file = entry.file_name().to_string_lossy().to_string();
            let Some(rest) = file.strip_prefix(&prefix).and_then(|n| n.strip_suffix(".partial")) else { continue };
            let Some((pid, random)) = rest.split_once('-') else { continue };
            let (Ok(pid), true) =
                (pid.parse::<u32>(), random.len() == 6 && random.chars().all(|c| c.is_ascii_alphanumeric()))
            else {
                continue;
            };
            let Ok(meta) = std::fs::symlink_metadata(entry.path()) else { continue };
            if meta.is_file()
                && meta.uid() == mine.uid()
                && pid != std::process::id()
                && !Path::new(&format!("/proc/{pid}")).exists()
            {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    #[cfg(not(unix))]
    let _ = (dir, name, ours);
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
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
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
        // A folder made for a run that fails is not left behind.
        let fresh = dir.join("fresh");
        drop(Outputs::new(&fresh).expect("outputs"));
        assert!(!fresh.exists(), "an empty output folder was left by a failed run");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `remove_temporaries` removes every temporary of the process, the other tests' too: it runs
    /// alone (write), the others beside each other (read).
    static SERIAL: std::sync::RwLock<()> = std::sync::RwLock::new(());

    fn folder(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("replay-outputs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    fn write(out: &mut Outputs, name: &str, text: &str) {
        let (tmp, mut w) = out.create(name).expect("create");
        line(&tmp, &mut w, format_args!("{text}")).expect("write");
        finish(&tmp, w).expect("finish");
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).expect("dir").flatten().map(|e| e.file_name().to_string_lossy().into()).collect();
        v.sort();
        v
    }

    /// Links planted at the old, predictable temporary names, and at the outputs' own names, point
    /// outside the folder: a run writes through none of them. The temporaries are not named after
    /// the process alone, and the outputs are plain files.
    #[cfg(unix)]
    #[test]
    fn planted_links_are_never_followed() {
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
        let dir = folder("links");
        let victim = dir.join("victim");
        std::fs::create_dir_all(&victim).expect("dir");
        let out = dir.join("out");
        std::fs::create_dir_all(&out).expect("dir");
        let pid = std::process::id();
        for (k, name) in ["a.csv", "b.svg"].iter().enumerate() {
            std::fs::write(victim.join(format!("{k}")), "precious").expect("write");
            std::os::unix::fs::symlink(victim.join(format!("{k}")), out.join(format!(".{name}.{pid}.partial")))
                .expect("link");
            std::fs::write(victim.join(format!("final{k}")), "precious").expect("write");
            std::os::unix::fs::symlink(victim.join(format!("final{k}")), out.join(name)).expect("link");
        }
        let mut o = Outputs::new(&out).expect("outputs");
        let (tmp, mut w) = o.create("a.csv").expect("create");
        let tmp_name = tmp.file_name().expect("name").to_string_lossy().to_string();
        assert!(
            tmp_name.starts_with(&format!(".a.csv.estimate-{pid}-")) && tmp_name.ends_with(".partial"),
            "{tmp_name}"
        );
        line(&tmp, &mut w, format_args!("new")).expect("write");
        finish(&tmp, w).expect("finish");
        o.draw("b.svg", || Ok("<svg/>".to_string())).expect("draw");
        o.commit().expect("commit");
        for k in 0..2 {
            assert_eq!(std::fs::read_to_string(victim.join(format!("{k}"))).expect("read"), "precious");
            assert_eq!(std::fs::read_to_string(victim.join(format!("final{k}"))).expect("read"), "precious");
        }
        for name in ["a.csv", "b.svg"] {
            assert!(std::fs::symlink_metadata(out.join(name)).expect("meta").is_file(), "{name} is not a plain file");
        }
        assert_eq!(std::fs::read_to_string(out.join("a.csv")).expect("read"), "new\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A rename that fails halfway (EBUSY, injected here) puts back every file it replaced and
    /// removes what it placed: the folder is as it was, with no temporary left.
    #[test]
    fn a_rename_failing_halfway_leaves_the_old_set_whole() {
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
        let dir = folder("halfway");
        let mut o = Outputs::new(&dir).expect("outputs");
        o.own("stale.svg");
        for name in ["a.csv", "b.svg"] {
            write(&mut o, name, "old");
        }
        o.commit().expect("commit");
        std::fs::write(dir.join("stale.svg"), "old").expect("write");
        let before = names(&dir);
        // c.svg is new: placed before the failure at 1 and 2, it must go again.
        for fail in 0..3 {
            let mut o = Outputs::new(&dir).expect("outputs");
            o.own("stale.svg");
            for name in ["c.svg", "a.csv", "b.svg"] {
                write(&mut o, name, "new");
            }
            o.fail_rename = Some(fail);
            let e = o.commit().expect_err("injected").to_string();
            assert!(e.contains("cannot move the finished output into place"), "{e}");
            assert_eq!(names(&dir), before, "after a failure at rename {fail}");
            for name in ["a.csv", "b.svg", "stale.svg"] {
                assert!(std::fs::read_to_string(dir.join(name)).expect("read").starts_with("old"), "{name}");
            }
        }
        // Without the failure the new set replaces the old, and the stale file goes.
        let mut o = Outputs::new(&dir).expect("outputs");
        o.own("stale.svg");
        for name in ["a.csv", "b.svg", "c.svg"] {
            write(&mut o, name, "new");
        }
        assert_eq!(o.commit().expect("commit").len(), 3);
        assert_eq!(names(&dir), ["a.csv", "b.svg", "c.svg"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    const CONCURRENT: [&str; 3] = ["estimates.csv", "parameters.svg", "trajectory.svg"];

    /// One run of the test below, in a process of its own (this test binary, run again).
    #[test]
    #[ignore = "a child process of concurrent_commits_leave_one_runs_whole_set"]
    fn concurrent_child() {
        let (Ok(dir), Ok(tag)) = (std::env::var("OUTPUTS_DIR"), std::env::var("OUTPUTS_TAG")) else { return };
        let mut o = Outputs::new(Path::new(&dir)).expect("outputs");
        for name in CONCURRENT {
            write(&mut o, name, &tag);
        }
        o.commit().expect("commit");
    }

    /// Runs (processes) committing into one folder at once leave one run's whole set, never a mix.
    #[test]
    fn concurrent_commits_leave_one_runs_whole_set() {
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
        let dir = folder("concurrent");
        let exe = std::env::current_exe().expect("test binary");
        for round in 0..12 {
            let children: Vec<_> = ["A", "B"]
                .into_iter()
                .map(|tag| {
                    std::process::Command::new(&exe)
                        .args(["--exact", "outputs::tests::concurrent_child", "--ignored", "--test-threads=1"])
                        .env("OUTPUTS_DIR", &dir)
                        .env("OUTPUTS_TAG", format!("{tag}{round}"))
                        .stdout(std::process::Stdio::null())
                        .spawn()
                        .expect("spawn")
                })
                .collect();
            for mut c in children {
                assert!(c.wait().expect("wait").success());
            }
            let tags: Vec<String> =
                CONCURRENT.iter().map(|n| std::fs::read_to_string(dir.join(n)).expect("read")).collect();
            assert!(tags.iter().all(|t| *t == tags[0]), "round {round}: a mix {tags:?}");
            assert_eq!(names(&dir).len(), 3, "a temporary was left: {:?}", names(&dir));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The start-up cleanup removes only this tool's temporaries of the name being written, whose
    /// process is gone: not a user's file that looks like one, not a link, not a live run's.
    #[cfg(unix)]
    #[test]
    fn cleanup_removes_only_this_tools_abandoned_temporaries() {
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
        let dir = folder("cleanup");
        let dead = 4_000_000_000u32;
        let pid = std::process::id();
        let abandoned = format!(".a.csv.estimate-{dead}-Ab12Cd.partial");
        let keep = [
            format!(".a.csv.{dead}.partial"),                // the old pattern: maybe a user's
            format!(".a.csv.estimate-{pid}-Ab12Cd.partial"), // this live process
            format!(".a.csv.estimate-{dead}-toolongname.partial"),
            format!(".b.csv.estimate-{dead}-Ab12Cd.partial"), // another output's, not written now
            "notes.partial".to_string(),
        ];
        for name in keep.iter().chain([&abandoned]) {
            std::fs::write(dir.join(name), "x").expect("write");
        }
        let link = format!(".a.csv.estimate-{dead}-Zz99Zz.partial");
        std::os::unix::fs::symlink(dir.join("notes.partial"), dir.join(&link)).expect("link");
        let mut o = Outputs::new(&dir).expect("outputs");
        let (tmp, w) = o.create("a.csv").expect("create");
        finish(&tmp, w).expect("finish");
        assert!(!dir.join(&abandoned).exists(), "the abandoned temporary was left");
        for name in keep.iter().chain([&link]) {
            assert!(std::fs::symlink_metadata(dir.join(name)).is_ok(), "{name} was removed");
        }
        drop(o);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// What a signal handler calls: the staged temporaries of every live `Outputs` go, the
    /// committed outputs stay, the answer says whether a commit had completed, and nothing is
    /// staged or committed after it.
    #[test]
    fn remove_temporaries_removes_the_staged_files_and_closes() {
        let _serial = SERIAL.write().unwrap_or_else(|e| e.into_inner());
        let reopen = || {
            let mut r = registry();
            (r.closed, r.committed) = (false, false);
        };
        reopen();
        let dir = folder("signal");
        let mut first = Outputs::new(&dir).expect("outputs");
        let (a, w) = first.create("a.csv").expect("create");
        finish(&a, w).expect("finish");
        assert_eq!(remove_temporaries(), Interrupted::NothingWritten);
        assert!(!a.exists(), "a staged temporary survived");
        let e = first.create("b.csv").expect_err("closed").to_string();
        assert!(e.contains("the run was interrupted"), "{e}");
        assert!(first.commit().expect_err("closed").to_string().contains("the run was interrupted"));
        assert!(names(&dir).is_empty(), "{:?}", names(&dir));
        reopen();
        // One run committed, another staged: only the staged one's temporary goes.
        let mut done = Outputs::new(&dir).expect("outputs");
        write(&mut done, "a.csv", "done");
        let mut staged = Outputs::new(&dir).expect("outputs");
        let (tmp, w) = staged.create("b.csv").expect("create");
        finish(&tmp, w).expect("finish");
        done.commit().expect("commit");
        assert!(tmp.exists());
        assert_eq!(remove_temporaries(), Interrupted::Written);
        assert!(!tmp.exists(), "the other run's temporary survived");
        assert_eq!(std::fs::read_to_string(dir.join("a.csv")).expect("read"), "done\n");
        drop(staged);
        reopen();
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// An input inside the output folder is refused; one beside it is not.
    #[test]
    fn an_input_inside_the_output_folder_is_refused() {
        let _serial = SERIAL.read().unwrap_or_else(|e| e.into_inner());
        let dir = folder("input");
        std::fs::create_dir_all(dir.join("out/sub")).expect("dir");
        for f in ["out/sub/log.csv", "log.csv"] {
            std::fs::write(dir.join(f), "time\n").expect("write");
        }
        let o = Outputs::new(&dir.join("out")).expect("outputs");
        let e = o.refuse_input(&dir.join("out/sub/../sub/log.csv")).expect_err("inside").to_string();
        assert!(e.contains("log.csv: cannot read an input inside the output folder"), "{e}");
        o.refuse_input(&dir.join("log.csv")).expect("beside it");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
