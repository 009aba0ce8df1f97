//! The one check that a command's outputs destroy none of its inputs and none of each other,
//! and the one rule for image file names.
//!
//! A command lists its inputs and outputs in a [`PathPlan`] before any work. An output file
//! must not be an input or another output: the same path after resolving `.`, `..` and
//! symbolic links, or the same file (device and inode: a hard link). An output folder is
//! replaced as a whole (see `output_set`), so no input and no other output may be the folder
//! or lie inside it.
//!
//! Image names: collinear records an image by its file name as text (observations, results,
//! rig frames), so a file name that is not UTF-8 is refused with the fix (rename it) instead of
//! being recorded with its bytes replaced ([`image_name`]).

use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context};

/// What a command reads and writes, by role, with how the user named each (a flag or "image").
#[derive(Default)]
pub struct PathPlan {
    inputs: Vec<(PathBuf, String)>,
    output_files: Vec<(PathBuf, String)>,
    output_folders: Vec<(PathBuf, String)>,
}

impl PathPlan {
    pub fn new() -> Self {
        Self::default()
    }

    /// A file or folder the command reads.
    pub fn input(&mut self, path: &Path, what: &str) -> &mut Self {
        self.inputs.push((path.to_path_buf(), what.to_string()));
        self
    }

    /// An argument that is a file when such a file exists (`--target` takes a spec or a file).
    pub fn input_if_exists(&mut self, text: &str, what: &str) -> &mut Self {
        if Path::new(text).exists() {
            self.input(Path::new(text), what);
        }
        self
    }

    pub fn inputs(&mut self, paths: &[PathBuf], what: &str) -> &mut Self {
        for path in paths {
            self.input(path, what);
        }
        self
    }

    /// A file the command writes (replaced whole).
    pub fn output_file(&mut self, path: &Path, what: &str) -> &mut Self {
        self.output_files
            .push((path.to_path_buf(), what.to_string()));
        self
    }

    /// A folder the command replaces as a whole.
    pub fn output_folder(&mut self, path: &Path, what: &str) -> &mut Self {
        self.output_folders
            .push((path.to_path_buf(), what.to_string()));
        self
    }

    /// Fails, naming both paths and the fix, when an output would overwrite or remove an input
    /// or another output.
    pub fn check(&self) -> anyhow::Result<()> {
        for (i, (out, what)) in self.output_files.iter().enumerate() {
            for (input, input_what) in &self.inputs {
                if same_file(out, input) {
                    bail!(
                        "{what} {} is the {input_what} {} (the same file): writing it would destroy the input; choose another output path (nothing was written)",
                        out.display(),
                        input.display()
                    );
                }
            }
            for (other, other_what) in &self.output_files[i + 1..] {
                if same_file(out, other) {
                    bail!(
                        "{what} {} and {other_what} {} are the same file; give them different paths (nothing was written)",
                        out.display(),
                        other.display()
                    );
                }
            }
        }
        for (i, (folder, what)) in self.output_folders.iter().enumerate() {
            let others = self
                .inputs
                .iter()
                .map(|(p, w)| (p, w, "the input"))
                .chain(self.output_files.iter().map(|(p, w)| (p, w, "the output")))
                .chain(
                    self.output_folders
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| *j != i)
                        .map(|(_, (p, w))| (p, w, "the output")),
                );
            for (path, path_what, role) in others {
                if within(path, folder) {
                    bail!(
                        "{role} {path_what} {} is inside the output folder {what} {}, which collinear replaces as a whole; choose an output folder that holds none of the inputs and outputs (nothing was written)",
                        path.display(),
                        folder.display()
                    );
                }
            }
        }
        Ok(())
    }
}

/// `path` made absolute with its existing part's symbolic links resolved and `.` and `..`
/// removed; the part that does not exist yet is appended as written (it holds no links).
pub fn resolve(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|cwd| cwd.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    };
    let parts: Vec<Component> = absolute.components().collect();
    for k in (1..=parts.len()).rev() {
        let prefix: PathBuf = parts[..k].iter().collect();
        if let Ok(real) = std::fs::canonicalize(&prefix) {
            return normalise(real, &parts[k..]);
        }
    }
    normalise(PathBuf::new(), &parts)
}

/// `base` followed by `parts`, with `.` dropped and `..` taking off the last component.
fn normalise(mut out: PathBuf, parts: &[Component]) -> PathBuf {
    for component in parts {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// Device and inode of an existing file or folder (symbolic links followed).
#[cfg(unix)]
fn identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn identity(_path: &Path) -> Option<(u64, u64)> {
    None
}

/// Whether `a` and `b` name one file: one resolved path, or one device and inode.
pub fn same_file(a: &Path, b: &Path) -> bool {
    if resolve(a) == resolve(b) {
        return true;
    }
    matches!((identity(a), identity(b)), (Some(x), Some(y)) if x == y)
}

/// Whether `path` is `folder` or lies inside it (by resolved paths, and by the identity of
/// each existing folder above `path`).
pub fn within(path: &Path, folder: &Path) -> bool {
    let (path, folder) = (resolve(path), resolve(folder));
    if path.starts_with(&folder) {
        return true;
    }
    let Some(target) = identity(&folder) else {
        return false;
    };
    path.ancestors().any(|a| identity(a) == Some(target))
}

/// The file name of an image as text. A name that is not UTF-8 is refused, with its lossy
/// form and the fix, rather than recorded with its bytes replaced.
pub fn image_name(path: &Path) -> anyhow::Result<String> {
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file; give an image file", path.display()))?;
    match name.to_str() {
        Some(text) => Ok(text.to_string()),
        None => bail!(
            "the image file name {:?} ({}) is not valid UTF-8; collinear records images by name as text, so rename the file (e.g. with only ASCII letters, digits, '-', '_' and '.')",
            name.to_string_lossy(),
            path.display()
        ),
    }
}

/// [`image_name`] of every path: the first that is refused stops the command before any work.
pub fn check_image_names(paths: &[PathBuf]) -> anyhow::Result<()> {
    for path in paths {
        image_name(path)?;
    }
    Ok(())
}

/// Refuses two inputs that `output_name` maps to one output name, naming both and the name,
/// then `remedy`: before anything is written.
pub fn check_distinct_output_names<'a>(
    inputs: impl IntoIterator<Item = &'a PathBuf>,
    output_name: impl Fn(&Path) -> anyhow::Result<String>,
    remedy: &str,
) -> anyhow::Result<()> {
    let mut seen: std::collections::HashMap<String, &PathBuf> = std::collections::HashMap::new();
    for path in inputs {
        let name = output_name(path)?;
        if let Some(first) = seen.insert(name.clone(), path) {
            bail!(
                "{} and {} would both be written as {name}; {remedy}",
                first.display(),
                path.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("collinear-paths-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn an_output_that_is_an_input_by_any_name_is_refused() {
        let dir = scratch("same");
        let input = dir.join("calibration.json");
        std::fs::write(&input, "{}").unwrap();
        std::fs::create_dir(dir.join("sub")).unwrap();
        std::os::unix::fs::symlink(&input, dir.join("link.json")).unwrap();
        std::fs::hard_link(&input, dir.join("hard.json")).unwrap();
        let aliases = [
            input.clone(),
            dir.join("./calibration.json"),
            dir.join("sub/../calibration.json"),
            dir.join("link.json"),
            dir.join("hard.json"),
        ];
        for alias in &aliases {
            let err = PathPlan::new()
                .input(&input, "result")
                .output_file(alias, "-o")
                .check()
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("calibration.json") && err.contains("-o"),
                "{err}"
            );
        }
        assert!(PathPlan::new()
            .input(&input, "result")
            .output_file(&dir.join("report.html"), "-o")
            .check()
            .is_ok());
        let err = PathPlan::new()
            .output_file(&dir.join("x.json"), "-o")
            .output_file(&dir.join("sub/../x.json"), "--write-target")
            .check()
            .unwrap_err()
            .to_string();
        assert!(err.contains("--write-target"), "{err}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn an_output_folder_holding_an_input_is_refused() {
        let dir = scratch("folder");
        let image = dir.join("img.png");
        std::fs::write(&image, "png").unwrap();
        std::os::unix::fs::symlink(&dir, dir.with_extension("link")).unwrap();
        for out in [dir.clone(), dir.join("."), dir.with_extension("link")] {
            let err = PathPlan::new()
                .input(&image, "image")
                .output_folder(&out, "-o")
                .check()
                .unwrap_err()
                .to_string();
            assert!(err.contains("img.png") && err.contains("inside"), "{err}");
        }
        assert!(PathPlan::new()
            .input(&image, "image")
            .output_folder(&dir.join("out"), "-o")
            .check()
            .is_ok());
        std::fs::remove_file(dir.with_extension("link")).unwrap();
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_non_utf8_image_name_is_refused_with_its_lossy_form() {
        use std::os::unix::ffi::OsStrExt;
        let name = std::ffi::OsStr::from_bytes(b"caf\xe9.png");
        let err = image_name(&Path::new("/x").join(name))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("caf\u{FFFD}.png") && err.contains("rename"),
            "{err}"
        );
        assert_eq!(
            image_name(Path::new("/x/left01.png")).unwrap(),
            "left01.png"
        );
    }

    #[test]
    fn resolve_removes_dots_beyond_the_existing_part() {
        let dir = scratch("resolve");
        let real = std::fs::canonicalize(&dir).unwrap();
        assert_eq!(resolve(&dir.join("a/../b/./c")), real.join("b/c"));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
