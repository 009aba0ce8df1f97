//! Output folders written as one set, switched in by one atomic rename (docs/outputs.md).
//!
//! [`OutputSet::begin`] takes the lock `PARENT/.OUT.collinear-lock` (a second run into the same
//! folder fails at once), removes what killed runs left (`PARENT/.OUT.collinear-staging-*`) and
//! refuses a folder that holds files collinear did not write. The files go into the staging
//! folder `PARENT/.OUT.collinear-staging-PID` with a manifest ([`MANIFEST`]); [`OutputSet::commit`]
//! exchanges the staging folder with OUT (Linux `renameat2(RENAME_EXCHANGE)`, a plain rename
//! when OUT does not exist) and deletes the old set. Dropping an uncommitted set removes its
//! staging folder and leaves OUT as it was.

use std::ffi::OsString;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::paths::{resolve, within};

/// The manifest of a set: the command that wrote it, its run id and its files.
pub const MANIFEST: &str = ".collinear-set.json";

/// Test hook: milliseconds to wait between staging the whole set and switching it in, so a
/// test can kill a run or start a second one in that window. Not for users.
pub const PAUSE_HOOK: &str = "COLLINEAR_TEST_PAUSE_BEFORE_SWITCH_MS";

/// Names collinear writes, accepted in an output folder without a manifest (written by a
/// collinear from before manifests): these are replaced; anything else is refused.
const KNOWN_OUTPUTS: [&str; 14] = [
    "calibration.json",
    "camera.yml",
    "cameras.txt",
    "camera.cameramodel",
    "camchain.yaml",
    "basalt.json",
    "summary.txt",
    "report.html",
    "rig.json",
    "stereo.yml",
    "observations.json",
    "target.json",
    "truth.json",
    "spec.json",
];

/// One output folder being written.
pub struct OutputSet {
    /// OUT as the user named it, for messages.
    shown: PathBuf,
    /// OUT resolved (symbolic links followed): where the set goes.
    target: PathBuf,
    staging: PathBuf,
    /// Where the fallback moves the old set while the new one moves in.
    aside: PathBuf,
    command: String,
    staged: bool,
    _lock: Lock,
}

impl OutputSet {
    /// Checks `out` (its parent exists, it is a folder or absent, it is not the current
    /// folder), takes its lock, cleans up after killed runs and refuses a folder holding files
    /// collinear did not write. Writes nothing into OUT.
    pub fn begin(out: &Path, command: &str) -> anyhow::Result<OutputSet> {
        let target = resolve(out);
        let (Some(parent), Some(name)) = (target.parent(), target.file_name()) else {
            bail!(
                "the output folder {} has no parent folder; choose a folder inside another with -o",
                out.display()
            );
        };
        check_target(out, &target, parent)?;
        let sibling = |suffix: &str| {
            let mut n = OsString::from(".");
            n.push(name);
            n.push(suffix);
            parent.join(n)
        };
        let pid = std::process::id();
        let lock = Lock::take(&sibling(".collinear-lock"), out)?;
        let set = OutputSet {
            shown: out.to_path_buf(),
            staging: sibling(&format!(".collinear-staging-{pid}")),
            aside: sibling(&format!(".collinear-old-{pid}")),
            target: target.clone(),
            command: command.to_string(),
            staged: false,
            _lock: lock,
        };
        set.clean_stale(parent, name)?;
        set.refuse_foreign()?;
        Ok(set)
    }

    /// The staging folder (created on first use): write the set's files here.
    pub fn dir(&mut self) -> anyhow::Result<PathBuf> {
        if !self.staged {
            std::fs::create_dir(&self.staging).with_context(|| {
                format!("creating the staging folder {}", self.staging.display())
            })?;
            self.staged = true;
        }
        Ok(self.staging.clone())
    }

    /// Where `name` will be once the set is committed.
    pub fn final_path(&self, name: &str) -> PathBuf {
        self.shown.join(name)
    }

    /// Writes one file of the set (a plain file name) into the staging folder.
    pub fn add(&mut self, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
        if name == MANIFEST || Path::new(name).file_name() != Some(name.as_ref()) {
            bail!("{name:?} cannot be an output file name");
        }
        let path = self.dir()?.join(name);
        write_synced(&path, bytes).with_context(|| {
            format!(
                "writing {} (nothing was written)",
                self.final_path(name).display()
            )
        })
    }

    /// Writes the manifest and switches the staged folder in for OUT in one rename; the old
    /// set is deleted.
    pub fn commit(mut self) -> anyhow::Result<()> {
        let staging = self.dir()?;
        let files = file_names(&staging)?;
        let manifest = serde_json::json!({
            "format": "collinear-output-set",
            "version": 1,
            "command": self.command,
            "run_id": run_id(),
            "files": files,
        });
        write_synced(
            &staging.join(MANIFEST),
            format!("{manifest:#}\n").as_bytes(),
        )
        .context("writing the set's manifest")?;
        sync_dir(&staging);
        test_pause(&self.shown);
        // Only a process that ignores the lock can have added files meanwhile: check again.
        self.refuse_foreign()?;
        switch(&staging, &self.target, &self.aside, true).with_context(|| {
            format!(
                "moving the new files into {} (nothing was written)",
                self.shown.display()
            )
        })?;
        // After an exchange the old set is at the staging path.
        let _ = std::fs::remove_dir_all(&staging);
        self.staged = false;
        if let Some(parent) = self.target.parent() {
            sync_dir(parent);
        }
        Ok(())
    }

    /// Removes the staging and set-aside folders of killed runs (under the lock, none is in
    /// use); a set moved aside by an interrupted fallback switch is first put back.
    fn clean_stale(&self, parent: &Path, name: &std::ffi::OsStr) -> anyhow::Result<()> {
        let prefix = |kind: &str| {
            let mut p = OsString::from(".");
            p.push(name);
            p.push(format!(".collinear-{kind}-"));
            p.into_encoded_bytes()
        };
        let (staging, aside) = (prefix("staging"), prefix("old"));
        let entries = std::fs::read_dir(parent)
            .with_context(|| format!("reading the folder {}", parent.display()))?;
        for entry in entries.filter_map(Result::ok) {
            let entry_name = entry.file_name();
            let bytes = entry_name.as_encoded_bytes();
            let path = entry.path();
            if bytes.starts_with(&aside) && !self.target.exists() {
                std::fs::rename(&path, &self.target).with_context(|| {
                    format!("restoring {} from an interrupted run", self.shown.display())
                })?;
                eprintln!(
                    "note: restored {} as an interrupted run left it",
                    self.shown.display()
                );
            } else if bytes.starts_with(&staging) || bytes.starts_with(&aside) {
                std::fs::remove_dir_all(&path).with_context(|| {
                    format!("removing {}, left by a killed run", path.display())
                })?;
            }
        }
        Ok(())
    }

    /// Fails when OUT holds anything that is not collinear's (see [`foreign_entries`]).
    fn refuse_foreign(&self) -> anyhow::Result<()> {
        let foreign = foreign_entries(&self.target)?;
        if foreign.is_empty() {
            return Ok(());
        }
        let shown: Vec<&str> = foreign.iter().take(5).map(String::as_str).collect();
        bail!(
            "the output folder {} holds files collinear did not write ({}{}); collinear replaces its output folder as a whole, so choose an empty or new folder with -o (or move those files out) (nothing was written)",
            self.shown.display(),
            shown.join(", "),
            if foreign.len() > shown.len() {
                format!(", ... {} in all", foreign.len())
            } else {
                String::new()
            }
        )
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if self.staged {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// The parent exists, OUT is a folder or absent, and neither OUT nor the current folder is
/// inside the other's way (a swapped current folder would leave the shell in a deleted one).
fn check_target(out: &Path, target: &Path, parent: &Path) -> anyhow::Result<()> {
    if !parent.is_dir() {
        let shown = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(parent);
        bail!(
            "the folder {} (parent of the output {}) does not exist; create it first or choose another -o",
            shown.display(),
            out.display()
        );
    }
    if let Ok(meta) = std::fs::symlink_metadata(target) {
        if !meta.is_dir() {
            bail!(
                "the output {} exists and is not a folder; choose another -o",
                out.display()
            );
        }
    }
    if std::env::current_dir().is_ok_and(|cwd| within(&cwd, target)) {
        bail!(
            "the output folder {} is (or holds) the current folder; collinear replaces its output folder as a whole, so run from another folder or choose another -o",
            out.display()
        );
    }
    Ok(())
}

/// Entries of `dir` that are not of a collinear set: not in its manifest, or, without a
/// readable manifest, not a [`KNOWN_OUTPUTS`] name (nor an older collinear's staging folder).
fn foreign_entries(dir: &Path) -> anyhow::Result<Vec<String>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let listed: Option<Vec<String>> = std::fs::read_to_string(dir.join(MANIFEST))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .and_then(|v| serde_json::from_value(v.get("files")?.clone()).ok());
    let ours = |name: &str| match &listed {
        Some(files) => files.iter().any(|f| f == name),
        None => KNOWN_OUTPUTS.contains(&name) || name.starts_with(".collinear-staging-"),
    };
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("reading the folder {}", dir.display()))?;
    let mut foreign: Vec<String> = entries
        .filter_map(Result::ok)
        .map(|e| e.file_name())
        .filter(|n| n != MANIFEST && !n.to_str().is_some_and(ours))
        .map(|n| n.to_string_lossy().into_owned())
        .collect();
    foreign.sort();
    Ok(foreign)
}

/// The names of the files in `dir` (the staged set), sorted.
fn file_names(dir: &Path) -> anyhow::Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    let mut names = Vec::new();
    for entry in entries {
        let name = entry?.file_name();
        let Some(text) = name.to_str() else {
            bail!(
                "the staged output {:?} has a name that is not UTF-8",
                name.to_string_lossy()
            );
        };
        if text != MANIFEST {
            names.push(text.to_string());
        }
    }
    names.sort();
    Ok(names)
}

/// Process id and time: different for every run.
fn run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{}-{nanos}", std::process::id())
}

/// The test hook [`PAUSE_HOOK`].
fn test_pause(out: &Path) {
    let Some(ms) = std::env::var(PAUSE_HOOK)
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    else {
        return;
    };
    eprintln!(
        "test hook {PAUSE_HOOK}: {} staged, switching in {ms} ms",
        out.display()
    );
    std::thread::sleep(std::time::Duration::from_millis(ms));
}

fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// Makes a folder's entries durable (best effort: not every file system syncs folders).
fn sync_dir(dir: &Path) {
    if let Ok(folder) = File::open(dir) {
        let _ = folder.sync_all();
    }
}

/// Puts the folder `staged` at `target` in one step: a rename when `target` does not exist,
/// else an exchange (the old set ends up at `staged`). Where the system cannot exchange (or
/// `exchange` is false) the old set is renamed to `aside`, the new one in, and `aside` deleted:
/// between those two renames `target` is missing, and a run killed there leaves the old set at
/// `aside`, which the next run into `target` restores.
fn switch(staged: &Path, target: &Path, aside: &Path, exchange: bool) -> std::io::Result<()> {
    if std::fs::symlink_metadata(target).is_err() {
        return std::fs::rename(staged, target);
    }
    if exchange {
        match exchange_paths(staged, target) {
            Err(e) if unsupported(&e) => {}
            other => return other,
        }
    }
    std::fs::rename(target, aside)?;
    if let Err(e) = std::fs::rename(staged, target) {
        let _ = std::fs::rename(aside, target);
        return Err(e);
    }
    let _ = std::fs::remove_dir_all(aside);
    Ok(())
}

#[cfg(target_os = "linux")]
fn exchange_paths(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c =
        |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths; AT_FDCWD makes them relative to the
    // current folder as rename(2) would.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange_paths(_a: &Path, _b: &Path) -> std::io::Result<()> {
    Err(std::io::ErrorKind::Unsupported.into())
}

/// The errors by which a system or file system says it cannot exchange two paths.
fn unsupported(e: &std::io::Error) -> bool {
    #[cfg(unix)]
    if matches!(
        e.raw_os_error(),
        Some(libc::EINVAL | libc::ENOSYS | libc::ENOTSUP)
    ) {
        return true;
    }
    e.kind() == std::io::ErrorKind::Unsupported
}

/// An exclusive lock on a file beside OUT, held while the set is written and removed after.
struct Lock {
    path: PathBuf,
    _file: File,
}

impl Lock {
    /// Takes the lock without waiting: another run holding it is an error naming its pid.
    #[cfg(unix)]
    fn take(path: &Path, out: &Path) -> anyhow::Result<Lock> {
        use std::os::unix::io::AsRawFd;
        // A holder that just finished may remove the file between our open and our lock;
        // locking a removed file would lock nothing, so check and try again.
        for _ in 0..20 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(path)
                .with_context(|| format!("creating the lock file {}", path.display()))?;
            // SAFETY: the descriptor is open for the whole call.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
                let err = std::io::Error::last_os_error();
                if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
                    let pid = std::fs::read_to_string(path).unwrap_or_default();
                    let pid = pid.trim();
                    bail!(
                        "another collinear run is writing {} (pid {}); wait for it to finish or choose another -o",
                        out.display(),
                        if pid.is_empty() { "unknown" } else { pid }
                    );
                }
                return Err(err).with_context(|| format!("locking {}", path.display()));
            }
            if same_inode(&file, path) {
                file.set_len(0)?;
                writeln!(file, "{}", std::process::id())?;
                return Ok(Lock {
                    path: path.to_path_buf(),
                    _file: file,
                });
            }
        }
        bail!("could not lock {}; try again", path.display())
    }

    #[cfg(not(unix))]
    fn take(path: &Path, _out: &Path) -> anyhow::Result<Lock> {
        let file = File::create(path)
            .with_context(|| format!("creating the lock file {}", path.display()))?;
        Ok(Lock {
            path: path.to_path_buf(),
            _file: file,
        })
    }
}

#[cfg(unix)]
fn same_inode(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => (a.dev(), a.ino()) == (b.dev(), b.ino()),
        _ => false,
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Removed while still held; the descriptor closes (and unlocks) after this.
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("collinear-set-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn write_set(out: &Path, files: &[(&str, &str)]) -> anyhow::Result<()> {
        let mut set = OutputSet::begin(out, "test")?;
        for (name, text) in files {
            set.add(name, text.as_bytes())?;
        }
        set.commit()
    }

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_fresh_folder_gets_the_set_and_its_manifest_and_nothing_is_left_beside_it() {
        let parent = scratch("fresh");
        let out = parent.join("out");
        write_set(&out, &[("a.txt", "a"), ("b.txt", "b")]).unwrap();
        assert_eq!(listing(&out), [MANIFEST, "a.txt", "b.txt"]);
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(MANIFEST)).unwrap()).unwrap();
        assert_eq!(manifest["files"], serde_json::json!(["a.txt", "b.txt"]));
        assert_eq!(manifest["command"], "test");
        assert_eq!(listing(&parent), ["out"]);
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn a_rerun_replaces_the_set_and_a_stale_member_disappears() {
        let parent = scratch("rerun");
        let out = parent.join("out");
        write_set(&out, &[("calibration.json", "1"), ("camchain.yaml", "1")]).unwrap();
        write_set(&out, &[("calibration.json", "2")]).unwrap();
        assert_eq!(listing(&out), [MANIFEST, "calibration.json"]);
        assert_eq!(std::fs::read(out.join("calibration.json")).unwrap(), b"2");
        assert_eq!(listing(&parent), ["out"]);
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn foreign_files_are_refused_and_kept() {
        let parent = scratch("foreign");
        let out = parent.join("out");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("IMG_0001.jpg"), "user").unwrap();
        std::fs::write(out.join("calibration.json"), "old").unwrap();
        let err = write_set(&out, &[("calibration.json", "new")])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("IMG_0001.jpg") && err.contains("empty or new folder"),
            "{err}"
        );
        assert_eq!(listing(&out), ["IMG_0001.jpg", "calibration.json"]);
        assert_eq!(std::fs::read(out.join("calibration.json")).unwrap(), b"old");
        assert_eq!(listing(&parent), ["out"]);
        // A file added to a set after it was written is foreign too.
        std::fs::remove_file(out.join("IMG_0001.jpg")).unwrap();
        write_set(&out, &[("calibration.json", "new")]).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let err = write_set(&out, &[("calibration.json", "3")])
            .unwrap_err()
            .to_string();
        assert!(err.contains("notes.txt"), "{err}");
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn a_failure_while_staging_leaves_the_old_set_and_no_staging_folder() {
        let parent = scratch("fail");
        let out = parent.join("out");
        write_set(&out, &[("a.txt", "old"), ("b.txt", "old")]).unwrap();
        let before = listing(&out);
        let err = write_set(&out, &[("a.txt", "new"), (MANIFEST, "x")]).unwrap_err();
        assert!(err.to_string().contains("cannot be an output"), "{err}");
        assert_eq!(listing(&out), before);
        assert_eq!(std::fs::read(out.join("a.txt")).unwrap(), b"old");
        assert_eq!(listing(&parent), ["out"]);
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn a_second_writer_is_refused_while_the_first_holds_the_lock() {
        let parent = scratch("lock");
        let out = parent.join("out");
        let first = OutputSet::begin(&out, "test").unwrap();
        let err = OutputSet::begin(&out, "test").err().unwrap().to_string();
        assert!(
            err.contains("another collinear run is writing")
                && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        first.commit().unwrap();
        assert!(OutputSet::begin(&out, "test").is_ok());
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn staging_left_by_a_killed_run_is_removed_and_an_interrupted_fallback_is_undone() {
        let parent = scratch("stale");
        let out = parent.join("out");
        write_set(&out, &[("a.txt", "old")]).unwrap();
        std::fs::create_dir(parent.join(".out.collinear-staging-99999")).unwrap();
        std::fs::write(parent.join(".out.collinear-staging-99999/a.txt"), "half").unwrap();
        write_set(&out, &[("a.txt", "new")]).unwrap();
        assert_eq!(listing(&parent), ["out"]);
        // Killed between the fallback's two renames: OUT is missing, the old set aside.
        std::fs::rename(&out, parent.join(".out.collinear-old-4242")).unwrap();
        let set = OutputSet::begin(&out, "test").unwrap();
        assert_eq!(std::fs::read(out.join("a.txt")).unwrap(), b"new");
        drop(set);
        assert_eq!(listing(&parent), ["out"]);
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn the_fallback_switch_replaces_the_set_too() {
        let parent = scratch("fallback");
        let (target, staged, aside) = (parent.join("out"), parent.join("new"), parent.join("old"));
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("a.txt"), "old").unwrap();
        std::fs::create_dir(&staged).unwrap();
        std::fs::write(staged.join("b.txt"), "new").unwrap();
        switch(&staged, &target, &aside, false).unwrap();
        assert_eq!(listing(&target), ["b.txt"]);
        assert_eq!(listing(&parent), ["out"]);
        std::fs::remove_dir_all(parent).unwrap();
    }

    #[test]
    fn an_older_collinear_folder_without_manifest_is_replaced() {
        let parent = scratch("older");
        let out = parent.join("out");
        std::fs::create_dir(&out).unwrap();
        for name in ["rig.json", "stereo.yml", "camchain.yaml"] {
            std::fs::write(out.join(name), "old").unwrap();
        }
        std::fs::create_dir(out.join(".collinear-staging-77")).unwrap();
        write_set(&out, &[("calibration.json", "new")]).unwrap();
        assert_eq!(listing(&out), [MANIFEST, "calibration.json"]);
        std::fs::remove_dir_all(parent).unwrap();
    }
}
