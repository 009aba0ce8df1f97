//! The block layout of the state and of the reduced camera system, built once per solve.
//!
//! Camera-side blocks ("c") are the intrinsics and pose blocks with at least one free
//! parameter; free points ("p") are eliminated. With `J = [Jc Jp]` the normal equations are
//!
//! ```text
//! [ U   W ] [dc]     [gc]       U = Jc^T Jc (+ priors),  W = Jc^T Jp,
//! [ W^T V ] [dp] = - [gp]       V = Jp^T Jp (+ priors), block diagonal 3x3 per point
//! ```
//!
//! and the reduced camera matrix `S = U - W V^-1 W^T` has a nonzero block `(b1, b2)` when the
//! two camera blocks share an observation or a point. `W` is stored per incidence
//! (camera block b, point j) as an `n_b x 3` block; `S` is stored per block row `b1` as the
//! blocks `(b1, b2)`, `b2 >= b1`, diagonal first, each row-major.
//!
//! Two assemblies of the Schur terms, both point-major (each point's W and Y are read while
//! they are in cache, not once per incidence from a store far larger than the cache) and both
//! with a summation order that does not depend on the thread count:
//!
//! - small S ([`PointMajor`]): the points are split into a fixed number of ranges (chosen
//!   from the problem size only), each range sums into its own copy of S, and the copies are
//!   added in range order;
//! - large S ([`RowGroups`]): the block rows are split into groups of cameras that see the
//!   same points (one task per group owns its rows, so no copies and no locks); each group
//!   sweeps the points that touch it in increasing order and adds the terms of its own rows.
//!   Every entry of S then receives its terms in increasing point order, whatever the number
//!   of groups, so the grouping may follow the thread count and the result is bit for bit
//!   the same.

use rayon::prelude::*;

use crate::error::BlockId;

/// A camera-side block of the reduced system.
#[derive(Clone, Debug)]
pub(crate) struct CamBlock {
    pub id: BlockId,
    /// Offset of its first parameter in the camera-side vector.
    pub offset: usize,
    /// Number of parameters: all six of a pose (fixed ones are pinned, not removed), the
    /// free ones of an intrinsics block (fixed ones are compacted out).
    pub size: usize,
}

/// An incidence of camera block `block` and free point `point`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Incidence {
    pub block: usize,
    pub point: usize,
    /// Offset of its `size x 3` block in the W (and Y) storage.
    pub w_off: usize,
}

/// Compressed lists: the items of list `i` are `items[start[i]..start[i + 1]]`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Csr<T> {
    pub start: Vec<usize>,
    pub items: Vec<T>,
}

impl<T: Copy> Csr<T> {
    fn from_lists(lists: Vec<Vec<T>>) -> Self {
        let mut start = Vec::with_capacity(lists.len() + 1);
        start.push(0);
        let mut items = Vec::new();
        for l in lists {
            items.extend(l);
            start.push(items.len());
        }
        Self { start, items }
    }
    pub fn get(&self, i: usize) -> &[T] {
        match (self.start.get(i), self.start.get(i + 1)) {
            (Some(&a), Some(&b)) => self.items.get(a..b).unwrap_or(&[]),
            _ => &[],
        }
    }
}

/// A block `(b1, b2)` of a row of S.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowBlock {
    pub b2: usize,
    pub off: usize,
}

/// Everything about the sparsity that does not change between iterations.
#[derive(Clone, Debug)]
pub(crate) struct Structure {
    pub blocks: Vec<CamBlock>,
    pub num_cam_params: usize,
    pub pose_cb: Vec<Option<usize>>,
    pub intr_cb: Vec<Option<usize>>,
    /// Problem point index -> free point index.
    pub point_fp: Vec<Option<usize>>,
    /// Free point index -> problem point index.
    pub free_points: Vec<usize>,
    /// Observations of each free point.
    pub point_obs: Csr<usize>,
    /// Incidences of each free point, contiguous in point order.
    pub point_inc: Csr<usize>,
    pub incidences: Vec<Incidence>,
    pub w_len: usize,
    /// Per observation: incidence of its pose block and of its intrinsics block (free point only).
    pub obs_inc: Vec<[Option<usize>; 2]>,
    /// Observations touching each camera block.
    pub block_obs: Csr<usize>,
    /// Blocks of each row of S, diagonal first then increasing b2.
    pub rows: Vec<Vec<RowBlock>>,
    pub row_len: Vec<usize>,
    /// Per observation with both camera blocks: the offset of (min, max) in row min.
    pub obs_pair_off: Vec<Option<usize>>,
    /// Point-major assembly of the Schur terms (small S): the points are split into
    /// `chunks` fixed ranges, each summing its terms into its own copy of S.
    pub point_major: Option<PointMajor>,
    /// Row-group assembly (large S): present exactly when `point_major` is not.
    pub row_groups: Option<RowGroups>,
}

/// Layout of the row-group Schur assembly of large reduced systems; see the module doc.
#[derive(Clone, Debug)]
pub(crate) struct RowGroups {
    /// Group of each camera block: the task that sums its row of S.
    pub owner: Vec<usize>,
    /// Position of each camera block among the blocks of its group (increasing block order).
    pub local: Vec<usize>,
    /// Number of blocks in each group.
    pub group_len: Vec<usize>,
    /// Free points with an incidence in each group, increasing.
    pub points: Csr<usize>,
    /// Per incidence `i1` (length incidences + 1): where its pair offsets start in `pair_off`.
    pub pair_start: Vec<usize>,
    /// For each incidence `i1` and each incidence `i2` of the same point whose block `b2` is
    /// not below the block `b1` of `i1`, in [`Structure::point_inc`] order: the offset of
    /// block `(b1, b2)` in row `b1` of S (a row of S never nears 2^32 entries).
    pub pair_off: Vec<u32>,
}

/// Layout of the point-major Schur assembly; see [`Structure::point_major`].
#[derive(Clone, Debug)]
pub(crate) struct PointMajor {
    /// Number of point ranges (a function of the problem only, never of the thread count).
    pub chunks: usize,
    /// Start of each block row in the concatenated storage of S (length blocks + 1).
    pub row_start: Vec<usize>,
    /// `pair_off[b1 * nb + b2]`: offset of block (b1, b2), b2 >= b1, in the concatenated
    /// storage (`u32::MAX` when the pair holds no block).
    pub pair_off: Vec<u32>,
}

/// Point-major assembly: at most this many f64 in all chunk copies of S ...
const POINT_MAJOR_BUDGET: usize = 1 << 20;
/// ... at most this many chunks, and at least this many (else row-major) ...
const POINT_MAJOR_MAX_CHUNKS: usize = 32;
const POINT_MAJOR_MIN_CHUNKS: usize = 4;
/// ... and at most this many camera blocks squared (the pair table).
const POINT_MAJOR_MAX_PAIRS: usize = 1 << 20;
/// Row groups per worker thread (load balance against re-reading the points a group shares
/// with its neighbours; the result does not depend on it).
const GROUPS_PER_THREAD: usize = 4;

pub(crate) struct ObsRef {
    pub intrinsics: usize,
    pub pose: usize,
    pub point: usize,
}

/// The offset of block `b2` in a row of S (`row` sorted by `b2`).
fn row_offset(row: &[RowBlock], b2: usize) -> Option<usize> {
    row.binary_search_by_key(&b2, |rb| rb.b2)
        .ok()
        .and_then(|i| row.get(i))
        .map(|rb| rb.off)
}

impl Structure {
    /// `intr_sizes[i]`: parameters of intrinsics block i in the reduced system;
    /// `intr_free[i]`, `pose_free[i]`, `point_free[i]`: whether the block has a free parameter.
    /// `allow_point_major`: false forces the row-group Schur assembly (tests).
    pub fn new(
        intr_sizes: &[usize],
        intr_free: &[bool],
        pose_free: &[bool],
        point_free: &[bool],
        obs: &[ObsRef],
        allow_point_major: bool,
    ) -> Structure {
        let mut blocks = Vec::new();
        let mut offset = 0;
        let mut intr_cb = vec![None; intr_sizes.len()];
        for (i, (&n, &free)) in intr_sizes.iter().zip(intr_free).enumerate() {
            if free {
                intr_cb[i] = Some(blocks.len());
                blocks.push(CamBlock {
                    id: BlockId::Intrinsics(i),
                    offset,
                    size: n,
                });
                offset += n;
            }
        }
        let mut pose_cb = vec![None; pose_free.len()];
        for (i, &free) in pose_free.iter().enumerate() {
            if free {
                pose_cb[i] = Some(blocks.len());
                blocks.push(CamBlock {
                    id: BlockId::Pose(i),
                    offset,
                    size: 6,
                });
                offset += 6;
            }
        }
        let num_cam_params = offset;
        let mut point_fp = vec![None; point_free.len()];
        let mut free_points = Vec::new();
        for (i, &free) in point_free.iter().enumerate() {
            if free {
                point_fp[i] = Some(free_points.len());
                free_points.push(i);
            }
        }
        let nb = blocks.len();
        let cb_of = |o: &ObsRef| -> [Option<usize>; 2] {
            [
                pose_cb.get(o.pose).copied().flatten(),
                intr_cb.get(o.intrinsics).copied().flatten(),
            ]
        };
        let mut point_obs_l = vec![Vec::new(); free_points.len()];
        let mut block_obs_l = vec![Vec::new(); nb];
        for (k, o) in obs.iter().enumerate() {
            if let Some(Some(j)) = point_fp.get(o.point) {
                point_obs_l[*j].push(k);
            }
            for b in cb_of(o).into_iter().flatten() {
                block_obs_l[b].push(k);
            }
        }
        // Incidences in point order.
        let mut incidences = Vec::new();
        let mut point_inc_l = vec![Vec::new(); free_points.len()];
        let mut obs_inc = vec![[None, None]; obs.len()];
        let mut w_len = 0;
        for (j, list) in point_obs_l.iter().enumerate() {
            let mut local: Vec<(usize, usize)> = Vec::new(); // (block, incidence)
            for &k in list {
                let Some(o) = obs.get(k) else { continue };
                for (slot, b) in cb_of(o).into_iter().enumerate() {
                    let Some(b) = b else { continue };
                    let inc = match local.iter().find(|(bb, _)| *bb == b) {
                        Some(&(_, inc)) => inc,
                        None => {
                            let inc = incidences.len();
                            incidences.push(Incidence {
                                block: b,
                                point: j,
                                w_off: w_len,
                            });
                            w_len += blocks.get(b).map_or(0, |cb| cb.size * 3);
                            local.push((b, inc));
                            point_inc_l[j].push(inc);
                            inc
                        }
                    };
                    if let Some(s) = obs_inc.get_mut(k) {
                        s[slot] = Some(inc);
                    }
                }
            }
        }
        let mut block_inc_l = vec![Vec::new(); nb];
        for (i, inc) in incidences.iter().enumerate() {
            block_inc_l[inc.block].push(i);
        }
        let block_obs = Csr::from_lists(block_obs_l);
        let block_inc = Csr::from_lists(block_inc_l);
        let point_inc = Csr::from_lists(point_inc_l);
        let pair_start = pair_starts(&incidences, &point_inc);
        // Row patterns of S: row b1 holds b2 >= b1 when an observation or a point links them.
        // One pass per row with a marker array (no global set of pairs); the pair offsets of
        // the row's incidences are taken right after, while their points are in cache.
        let patterns: Vec<RowPattern> = (0..nb)
            .into_par_iter()
            .map_init(
                || (vec![usize::MAX; nb], vec![0; nb]),
                |(mark, pos), b1| {
                    let mut cols = vec![b1];
                    mark[b1] = b1;
                    for &k in block_obs.get(b1) {
                        if let Some(o) = obs.get(k) {
                            for b2 in cb_of(o).into_iter().flatten() {
                                if b2 > b1 && mark[b2] != b1 {
                                    mark[b2] = b1;
                                    cols.push(b2);
                                }
                            }
                        }
                    }
                    for &i1 in block_inc.get(b1) {
                        for &i2 in point_inc.get(incidences[i1].point) {
                            let b2 = incidences[i2].block;
                            if b2 > b1 && mark[b2] != b1 {
                                mark[b2] = b1;
                                cols.push(b2);
                            }
                        }
                    }
                    cols.sort_unstable();
                    let n1 = blocks[b1].size;
                    let mut off = 0;
                    let mut row = Vec::with_capacity(cols.len());
                    for b2 in cols {
                        row.push(RowBlock { b2, off });
                        pos[b2] = off;
                        off += n1 * blocks[b2].size;
                    }
                    let mut work = off;
                    let mut pairs = Vec::new();
                    for &i1 in block_inc.get(b1) {
                        for &i2 in point_inc.get(incidences[i1].point) {
                            let b2 = incidences[i2].block;
                            if b2 >= b1 {
                                pairs.push(u32::try_from(pos[b2]).unwrap_or(u32::MAX));
                                work += n1 * blocks[b2].size;
                            }
                        }
                    }
                    RowPattern {
                        row,
                        len: off,
                        pairs,
                        work,
                    }
                },
            )
            .collect();
        let mut pair_off = vec![0; pair_start.last().copied().unwrap_or(0)];
        for (b1, pat) in patterns.iter().enumerate() {
            let mut src = pat.pairs.iter();
            for &i1 in block_inc.get(b1) {
                if let (Some(&p0), Some(&p1)) = (pair_start.get(i1), pair_start.get(i1 + 1)) {
                    for (d, &x) in pair_off[p0..p1].iter_mut().zip(&mut src) {
                        *d = x;
                    }
                }
            }
        }
        let work: Vec<usize> = patterns.iter().map(|p| p.work).collect();
        let row_len: Vec<usize> = patterns.iter().map(|p| p.len).collect();
        let rows: Vec<Vec<RowBlock>> = patterns.into_iter().map(|p| p.row).collect();
        let obs_pair_off = obs
            .iter()
            .map(|o| match cb_of(o) {
                [Some(a), Some(b)] => row_offset(&rows[a.min(b)], a.max(b)),
                _ => None,
            })
            .collect();
        let s_len: usize = row_len.iter().sum();
        let chunks = (POINT_MAJOR_BUDGET / s_len.max(1)).min(POINT_MAJOR_MAX_CHUNKS);
        let point_major = (allow_point_major
            && chunks >= POINT_MAJOR_MIN_CHUNKS
            && nb * nb <= POINT_MAJOR_MAX_PAIRS
            && !free_points.is_empty())
        .then(|| {
            let mut row_start = Vec::with_capacity(nb + 1);
            row_start.push(0);
            let mut pair_off = vec![u32::MAX; nb * nb];
            for (b1, row) in rows.iter().enumerate() {
                let base = row_start[b1];
                for rb in row {
                    // s_len * chunks <= POINT_MAJOR_BUDGET, so every offset fits in u32.
                    pair_off[b1 * nb + rb.b2] = u32::try_from(base + rb.off).unwrap_or(u32::MAX);
                }
                row_start.push(base + row_len[b1]);
            }
            PointMajor {
                chunks,
                row_start,
                pair_off,
            }
        });
        let row_groups = point_major.is_none().then(|| {
            let anchors: Vec<usize> = blocks
                .iter()
                .enumerate()
                .map(|(b, cb)| match cb.id {
                    BlockId::Pose(i) => i,
                    _ => block_obs
                        .get(b)
                        .first()
                        .and_then(|&k| obs.get(k))
                        .map_or(0, |o| o.pose),
                })
                .collect();
            row_groups(
                &incidences,
                &point_inc,
                pair_start,
                pair_off,
                &work,
                &anchors,
            )
        });
        Structure {
            row_groups,
            blocks,
            num_cam_params,
            pose_cb,
            intr_cb,
            point_fp,
            free_points,
            point_obs: Csr::from_lists(point_obs_l),
            point_inc,
            incidences,
            w_len,
            obs_inc,
            block_obs,
            rows,
            row_len,
            obs_pair_off,
            point_major,
        }
    }
}

/// The row groups: blocks ordered by anchor (a pose index: the pose itself, or the pose of an
/// intrinsics block's first observation, so that a camera's intrinsics join its pose), cut
/// into contiguous groups of about equal work (multiply-adds of the Schur terms of their rows).
fn row_groups(
    incidences: &[Incidence],
    point_inc: &Csr<usize>,
    pair_start: Vec<usize>,
    pair_off: Vec<u32>,
    work: &[usize],
    anchors: &[usize],
) -> RowGroups {
    let nb = work.len();
    let block_of = |i: usize| incidences.get(i).map_or(usize::MAX, |inc| inc.block);
    let groups = (GROUPS_PER_THREAD * rayon::current_num_threads()).clamp(1, nb.max(1));
    let mut order: Vec<usize> = (0..nb).collect();
    order.sort_by_key(|&b| (anchors.get(b).copied().unwrap_or(0), b));
    let total: usize = work.iter().sum();
    let mut owner = vec![0; nb];
    let mut done = 0;
    for &b in &order {
        // The group whose share of the total work this block's first multiply-add falls in.
        owner[b] = (done * groups / total.max(1)).min(groups - 1);
        done += work.get(b).copied().unwrap_or(0);
    }
    let mut group_len = vec![0; groups];
    let mut local = vec![0; nb];
    for b in 0..nb {
        local[b] = group_len[owner[b]];
        group_len[owner[b]] += 1;
    }
    let mut lists: Vec<Vec<usize>> = vec![Vec::new(); groups];
    for j in 0..point_inc.start.len().saturating_sub(1) {
        for &i in point_inc.get(j) {
            if let Some(list) = owner.get(block_of(i)).and_then(|&g| lists.get_mut(g)) {
                if list.last() != Some(&j) {
                    list.push(j);
                }
            }
        }
    }
    RowGroups {
        owner,
        local,
        group_len,
        points: Csr::from_lists(lists),
        pair_start,
        pair_off,
    }
}

/// Per incidence `i1` (and one past the last): where its pair offsets start, in incidence
/// order; see [`RowGroups::pair_off`].
fn pair_starts(incidences: &[Incidence], point_inc: &Csr<usize>) -> Vec<usize> {
    let mut start = Vec::with_capacity(incidences.len() + 1);
    let mut total = 0;
    start.push(0);
    for inc in incidences {
        total += point_inc
            .get(inc.point)
            .iter()
            .filter(|&&i2| incidences.get(i2).is_some_and(|b| b.block >= inc.block))
            .count();
        start.push(total);
    }
    start
}

/// One row of S as found by the pattern pass, with the pair offsets of its incidences (in
/// [`Structure::point_inc`] order per incidence, incidences in block order) and its work.
struct RowPattern {
    row: Vec<RowBlock>,
    len: usize,
    pairs: Vec<u32>,
    work: usize,
}

/// Splits `data` into consecutive mutable chunks whose boundaries are `start` (as in [`Csr`]),
/// so that rayon can hand each chunk to one task.
pub(crate) fn split_by<'a, T>(mut data: &'a mut [T], start: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(start.len().saturating_sub(1));
    let mut pos = start.first().copied().unwrap_or(0);
    for &next in start.iter().skip(1) {
        let len = next.saturating_sub(pos).min(data.len());
        let (head, tail) = std::mem::take(&mut data).split_at_mut(len);
        out.push(head);
        data = tail;
        pos = next;
    }
    out
}
