//! The corpus of a target: the seeds collinear's writers produce plus the files under
//! `corpus/<target>/`; and the regression inputs under `corpus/regressions/<target>/`.

use std::path::{Path, PathBuf};

use crate::targets::Target;

/// The corpus folder of this crate.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus")
}

/// The files of a folder, sorted by name (none when it does not exist); `.md` and `.txt`
/// notes beside regression inputs are left out where `skip_notes`.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| !n.starts_with('.'))
        })
        .collect();
    out.sort();
    out
}

/// The corpus files of a target (hand-written seeds), by path.
pub fn corpus_files(target: &Target) -> Vec<PathBuf> {
    files(&root().join(target.name))
}

/// Seeds and corpus files of a target, seeds first.
pub fn load(target: &Target) -> Vec<Vec<u8>> {
    let mut all = (target.seeds)();
    for path in corpus_files(target) {
        if let Ok(bytes) = std::fs::read(&path) {
            all.push(bytes);
        }
    }
    all
}

/// The regression inputs of every target: (target name, path relative to
/// `corpus/regressions/`), sorted.
pub fn regressions() -> Vec<(String, String)> {
    let base = root().join("regressions");
    let mut out = Vec::new();
    for dir in std::fs::read_dir(&base).into_iter().flatten().flatten() {
        let path = dir.path();
        if !path.is_dir() {
            continue;
        }
        let Some(target) = path
            .file_name()
            .and_then(|n| n.to_str())
            .map(str::to_string)
        else {
            continue;
        };
        for file in files(&path) {
            if let Some(name) = file.file_name().and_then(|n| n.to_str()) {
                out.push((target.clone(), format!("{target}/{name}")));
            }
        }
    }
    out.sort();
    out
}
