//! Regression inputs that still crash their reader, whose fix another crate owns.
//!
//! `tests/regressions.rs` replays every file under `corpus/regressions/<target>/` in a child
//! process: a listed file must still crash (else the test fails and asks to unlist it, so that
//! the list shrinks as fixes land), an unlisted one must exit cleanly. The in-process short run
//! switches off, per target, the mutation classes of that target's listed crashes; unlisting a
//! crash switches its class back on.

use crate::mutate::{Class, Profile};

/// One known crash.
#[derive(Clone, Copy, Debug)]
pub struct KnownCrash {
    /// The input, relative to `corpus/regressions/` (`<target>/<file>`).
    pub file: &'static str,
    /// The mutation class that reaches it, switched off in the in-process run of its target.
    pub class: Option<Class>,
    /// Who owns the fix (crate and file).
    pub owner: &'static str,
    /// What happens.
    pub what: &'static str,
}

/// The known crashes; see the module documentation and `docs/fuzzing.md` ("Known crashes").
///
/// Empty: the 14 crashes of issue 16 that the harness first listed here (BAL header counts,
/// deep nesting in the mrcal, OpenCV YAML/XML readers, unbounded board sizes) were fixed by
/// `harden-io` and `harden-export`; their inputs stay under `corpus/regressions/`.
pub const KNOWN_CRASHES: &[KnownCrash] = &[];

/// The known crash of this regression file, if listed.
pub fn known(file: &str) -> Option<&'static KnownCrash> {
    KNOWN_CRASHES.iter().find(|k| k.file == file)
}

/// The mutation classes switched off for a target in process: those of its known crashes.
pub fn gated_classes(target: &str) -> Vec<Class> {
    let mut classes: Vec<Class> = KNOWN_CRASHES
        .iter()
        .filter(|k| k.file.split('/').next() == Some(target))
        .filter_map(|k| k.class)
        .collect();
    classes.sort();
    classes.dedup();
    classes
}

/// The profile of a target's in-process run: everything but its gated classes.
pub fn in_process_profile(target: &str) -> Profile {
    Profile::without(&gated_classes(target))
}
