//! The limits on sizes read from user input (target specs, file headers, board options): one
//! table, so that every reader refuses the same sizes with the same numbers.

/// Most corners, circles, squares or tags along one side of a board.
pub const MAX_GRID_SIDE: u32 = 500;

/// Most points of one planar board (all of a board's corners or circle centres; 4 per
/// AprilGrid tag), and so most rows per image of a `corners.vnl`.
pub const MAX_TARGET_POINTS: u32 = 250_000;

/// Most pixels along one side of an image size read from a file.
pub const MAX_IMAGE_SIDE: u32 = 1_000_000;

/// How deep JSON may nest: serde_json's fixed recursion limit (collinear's own files nest
/// fewer than 10 levels).
pub const MAX_JSON_DEPTH: usize = 128;
