//! Checks that need two files: observations against the target they measure.

use std::path::Path;

use crate::{IoError, ObservationSet, Result, TargetField};

/// How many unknown (image, id) pairs an error lists.
const EXAMPLES: usize = 5;

/// Checks that every observed point id is one of the target's ([`TargetField::point_ids`]).
/// The error, [`IoError::UnknownPointIds`], names both files, counts the unknown
/// observations, describes the target's ids and lists the first few with their image.
pub fn check_observations_against_target(
    observations: &ObservationSet,
    observations_path: &Path,
    target: &TargetField,
    target_path: &Path,
) -> Result<()> {
    let known = target.point_ids();
    let mut count = 0usize;
    let mut examples = Vec::new();
    for image in &observations.images {
        for p in image.points.iter().filter(|p| !known.contains(&p.id)) {
            count += 1;
            if examples.len() < EXAMPLES {
                examples.push((image.name.clone(), p.id));
            }
        }
    }
    if count == 0 {
        return Ok(());
    }
    Err(IoError::UnknownPointIds {
        observations: observations_path.to_path_buf(),
        target: target_path.to_path_buf(),
        count,
        ids: describe_ids(&known),
        examples,
    })
}

/// "ids 0 to 53", "12 ids from 1001 to 1100" or "no points".
fn describe_ids(ids: &std::collections::HashSet<u32>) -> String {
    match (ids.iter().min(), ids.iter().max()) {
        (Some(&lo), Some(&hi)) if u64::from(hi - lo) + 1 == ids.len() as u64 => {
            format!("ids {lo} to {hi}")
        }
        (Some(lo), Some(hi)) => format!("{} ids from {lo} to {hi}", ids.len()),
        _ => "no points".into(),
    }
}
