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
pub const KNOWN_CRASHES: &[KnownCrash] = &[
    KnownCrash {
        file: "bal/count-u64max.err.bal",
        class: Some(Class::HugeNumbers),
        owner: "collinear-solve src/bal.rs (parse_bal)",
        what: "panic: capacity overflow (the header guard's sum wraps; Vec::with_capacity(2^64 - 1))",
    },
    KnownCrash {
        file: "bal/count-wrapping.err.bal",
        class: Some(Class::HugeNumbers),
        owner: "collinear-solve src/bal.rs (parse_bal)",
        what: "panic: capacity overflow (counts below 2^64 whose guard sum wraps past usize::MAX)",
    },
    KnownCrash {
        file: "camera-file/deep-mrcal-200k.txt",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/mrcal.rs (read_camera_file -> parse_mrcal_cameramodel)",
        what: "abort: stack overflow on 200 000 nested `(`",
    },
    KnownCrash {
        file: "mrcal/deep-dict-200k.cameramodel",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/mrcal.rs (parse_mrcal_cameramodel)",
        what: "abort: stack overflow on 33 333 nested `{'a':`",
    },
    KnownCrash {
        file: "mrcal/deep-list-200k.cameramodel",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/mrcal.rs (parse_mrcal_cameramodel)",
        what: "abort: stack overflow on 200 000 nested `[`",
    },
    KnownCrash {
        file: "opencv-points-xml/deep-200k.xml",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/xml_subset.rs (parse_opencv_points)",
        what: "abort: stack overflow on 33 333 nested `<a>`",
    },
    KnownCrash {
        file: "opencv-points-yaml/deep-flow-200k.yml",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/yaml_subset.rs (parse_opencv_points)",
        what: "abort: stack overflow on 100 000 nested flow `[`",
    },
    KnownCrash {
        file: "opencv-yaml/deep-flow-200k.yml",
        class: Some(Class::DeepNesting),
        owner: "collinear-export src/yaml_subset.rs (parse_opencv_yaml)",
        what: "abort: stack overflow on 100 000 nested flow `[`",
    },
    KnownCrash {
        file: "target-spec/acircles-huge.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
    KnownCrash {
        file: "target-spec/aprilgrid-huge.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
    KnownCrash {
        file: "target-spec/charuco-huge.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
    KnownCrash {
        file: "target-spec/chessboard-65536.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
    KnownCrash {
        file: "target-spec/chessboard-huge.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
    KnownCrash {
        file: "target-spec/circles-huge.err.txt",
        class: Some(Class::HugeNumbers),
        owner: "collinear-io src/target.rs (parse_target_spec accepts any u32 grid) / collinear-sim src/board.rs (board_target builds every point)",
        what: "abort: memory allocation of 2147483648 bytes failed (u32::MAX points built under a 2 GiB limit)",
    },
];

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
