//! k-means clustering: k-means++ seeding, Hamerly's bounds, several restarts.
//!
//! Used to place the centres `c_m` of the receptive fields (Section IV, after the paper's reference 14).
//!
//! # Requirements
//! At least as many points as clusters; finite coordinates.
//!
//! # Algorithm
//! Each restart seeds with k-means++ (Arthur and Vassilvitskii, 2007) from its own
//! ChaCha8 stream derived from [`KMeansParams::seed`], then runs Lloyd iterations with
//! Hamerly's bounds (Hamerly, 2010): every point keeps an upper bound on the distance to
//! its centre and a lower bound on the distance to any other centre, so that the full scan
//! over the centres is skipped for most points once the clustering settles. The
//! assignment step is exact, so the iterates are those of plain Lloyd: the inertia never
//! increases. The restart with the lowest inertia wins (the earliest on ties).
//!
//! With [`KMeansParams::parallel`] the assignment step runs on the rayon pool; every
//! point is handled independently and the centre sums are taken in index order, so the
//! result is bit-identical whatever the number of threads.
//!
//! # Reference
//! G. Hamerly, "Making k-means even faster", SDM 2010.

use faer::{Mat, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{to_row_major, Error, Result};
use crate::lanes::{block_dist2, blocks, fill_lanes, to_lanes, LANES};

/// Parameters of [`kmeans`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KMeansParams {
    /// Number of clusters `K`.
    pub clusters: usize,
    /// Independent restarts (each with its own k-means++ seeding); the best is kept.
    pub restarts: usize,
    /// Maximum Lloyd iterations per restart.
    pub max_iterations: usize,
    /// Stop when the relative decrease of the inertia falls below this.
    pub tolerance: f64,
    /// Master seed; restart `r` uses the stream `derive_seed(seed, r)`.
    pub seed: u64,
    /// Run the assignment step on the rayon pool (results do not change).
    pub parallel: bool,
}

impl Default for KMeansParams {
    fn default() -> Self {
        Self {
            clusters: 8,
            restarts: 3,
            max_iterations: 100,
            tolerance: 1e-6,
            seed: 0,
            parallel: false,
        }
    }
}

impl KMeansParams {
    /// Validates the parameters against a data set of `samples` points.
    pub fn check(&self, samples: usize) -> Result<()> {
        if self.clusters == 0 {
            return Err(Error::InvalidParameter {
                name: "clusters",
                reason: "must be >= 1".into(),
            });
        }
        if self.restarts == 0 {
            return Err(Error::InvalidParameter {
                name: "restarts",
                reason: "must be >= 1".into(),
            });
        }
        if !(self.tolerance >= 0.0) {
            return Err(Error::InvalidParameter {
                name: "tolerance",
                reason: format!("must be >= 0, got {}", self.tolerance),
            });
        }
        if samples == 0 {
            return Err(Error::EmptyData { what: "k-means points" });
        }
        if self.clusters > samples {
            return Err(Error::TooManyModels { models: self.clusters, samples });
        }
        Ok(())
    }
}

/// A fitted clustering.
#[derive(Debug, Clone)]
pub struct KMeans {
    /// Centres, `K x d`, one per row.
    pub centres: Mat<f64>,
    /// Cluster of every point.
    pub labels: Vec<usize>,
    /// Sum of squared distances of the points to their centres.
    pub inertia: f64,
    /// Lloyd iterations of the winning restart.
    pub iterations: usize,
    /// Inertia after every iteration of the winning restart (non-increasing).
    pub inertia_history: Vec<f64>,
}

/// Clusters the rows of `data` (`N x d`).
///
/// ```
/// use nullspace_policy::kmeans::{kmeans, KMeansParams};
/// let data = faer::mat![[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.1, 5.0]];
/// let fit = kmeans(data.as_ref(), &KMeansParams { clusters: 2, ..Default::default() })?;
/// assert_eq!(fit.labels[0], fit.labels[1]);
/// assert_ne!(fit.labels[0], fit.labels[2]);
/// # Ok::<(), nullspace_policy::Error>(())
/// ```
pub fn kmeans(data: MatRef<'_, f64>, params: &KMeansParams) -> Result<KMeans> {
    let d = data.ncols();
    if d == 0 {
        return Err(Error::EmptyData { what: "k-means point dimension" });
    }
    params.check(data.nrows())?;
    let points = to_row_major("k-means points", data)?;
    let run = kmeans_row_major(&points, d, params);
    Ok(KMeans {
        centres: Mat::from_fn(params.clusters, d, |i, j| run.centres[i * d + j]),
        labels: run.labels,
        inertia: run.inertia,
        iterations: run.iterations,
        inertia_history: run.history,
    })
}

/// The result of one restart, on row-major storage.
pub(crate) struct Run {
    pub centres: Vec<f64>,
    pub labels: Vec<usize>,
    pub inertia: f64,
    pub iterations: usize,
    pub history: Vec<f64>,
}

/// k-means on row-major points (already validated).
pub(crate) fn kmeans_row_major(points: &[f64], d: usize, params: &KMeansParams) -> Run {
    let mut best: Option<Run> = None;
    for r in 0..params.restarts {
        let mut rng = ChaCha8Rng::seed_from_u64(nullspace_data::derive_seed(params.seed, r as u64));
        let run = lloyd_hamerly(points, d, params, &mut rng);
        if best.as_ref().is_none_or(|b| run.inertia < b.inertia) {
            best = Some(run);
        }
    }
    // `restarts >= 1` was checked, so `best` is set; fall back defensively anyway.
    best.unwrap_or_else(|| Run {
        centres: Vec::new(),
        labels: Vec::new(),
        inertia: f64::NAN,
        iterations: 0,
        history: Vec::new(),
    })
}

#[inline]
pub(crate) fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// k-means++ seeding: each new centre is a point drawn with probability proportional to
/// its squared distance to the nearest centre chosen so far.
fn seed_plus_plus(points: &[f64], d: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let n = points.len() / d;
    let mut centres = Vec::with_capacity(k * d);
    let first = rng.random_range(0..n);
    centres.extend_from_slice(&points[first * d..(first + 1) * d]);
    let point_lanes = to_lanes(points, d);
    let mut nearest = vec![f64::INFINITY; n];
    let mut blocks = PointBlocks::of(points, d);
    blocks.lower(&point_lanes, &centres[0..d], &mut nearest);
    for c in 1..k {
        let total: f64 = nearest.iter().sum();
        let pick = if total > 0.0 {
            let target = rng.random::<f64>() * total;
            let mut acc = 0.0;
            let mut pick = n - 1;
            for (i, &w) in nearest.iter().enumerate() {
                acc += w;
                if acc > target && w > 0.0 {
                    pick = i;
                    break;
                }
            }
            pick
        } else {
            // All points coincide with chosen centres: any point will do.
            rng.random_range(0..n)
        };
        centres.extend_from_slice(&points[pick * d..(pick + 1) * d]);
        blocks.lower(&point_lanes, &centres[c * d..(c + 1) * d], &mut nearest);
    }
    centres
}

/// The lane blocks of the points with, per block, its bounding box and the largest
/// `nearest` of its points: a new centre farther from the box than that cannot lower any
/// of them, so the block is skipped. Consecutive points (along a trajectory) lie close
/// together, so once a few dozen centres are placed most blocks are skipped.
struct PointBlocks {
    /// Per block, the lower then the upper corner (`2 d` values).
    boxes: Vec<f64>,
    /// Per block, the largest `nearest` of its points.
    top: Vec<f64>,
    d: usize,
}

impl PointBlocks {
    fn of(points: &[f64], d: usize) -> Self {
        let nb = (points.len() / d).div_ceil(LANES);
        let mut boxes = vec![0.0; nb * 2 * d];
        for (bx, block) in boxes.chunks_exact_mut(2 * d).zip(points.chunks(LANES * d)) {
            let (lo, hi) = bx.split_at_mut(d);
            lo.fill(f64::INFINITY);
            hi.fill(f64::NEG_INFINITY);
            for p in block.chunks_exact(d) {
                for j in 0..d {
                    lo[j] = lo[j].min(p[j]);
                    hi[j] = hi[j].max(p[j]);
                }
            }
        }
        Self { boxes, top: vec![f64::INFINITY; nb], d }
    }

    /// `nearest[i] = min(nearest[i], |p_i - c|^2)` over the points in lane layout, the
    /// values of a full pass bit for bit: a block is skipped only when its box distance,
    /// a lower bound on every distance the pass computes for it (the margin covers the
    /// rounding), exceeds its largest `nearest`.
    fn lower(&mut self, point_lanes: &[f64], c: &[f64], nearest: &mut [f64]) {
        struct Lower<'a> {
            blocks: &'a mut PointBlocks,
            lanes: &'a [f64],
            c: &'a [f64],
            nearest: &'a mut [f64],
        }
        impl pulp::WithSimd for Lower<'_> {
            type Output = ();
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _simd: S) {
                let Self { blocks, lanes, c, nearest } = self;
                let d = blocks.d;
                for (b, near) in nearest.chunks_mut(LANES).enumerate() {
                    let (lo, hi) = blocks.boxes[b * 2 * d..(b + 1) * 2 * d].split_at(d);
                    let mut gap2 = 0.0;
                    for j in 0..d {
                        let g = (lo[j] - c[j]).max(c[j] - hi[j]).max(0.0);
                        gap2 += g * g;
                    }
                    if gap2 > blocks.top[b] * (1.0 + 1e-9) {
                        continue;
                    }
                    let acc = block_dist2(lanes, d, b, c);
                    let mut top = 0.0f64;
                    for (v, a) in near.iter_mut().zip(acc) {
                        if a < *v {
                            *v = a;
                        }
                        top = top.max(*v);
                    }
                    blocks.top[b] = top;
                }
            }
        }
        pulp::Arch::new().dispatch(Lower { blocks: self, lanes: point_lanes, c, nearest });
    }
}

#[derive(Clone, Copy)]
struct PointState {
    label: usize,
    upper: f64,
    lower: f64,
}

/// Nearest and second-nearest centre of `p` among the `k` centres in lane layout:
/// (index, distance, second distance); ties go to the lower index.
#[inline]
fn scan(p: &[f64], centre_lanes: &[f64], k: usize, d: usize) -> (usize, f64, f64) {
    struct Nearest<'a> {
        p: &'a [f64],
        lanes: &'a [f64],
        k: usize,
        d: usize,
    }
    impl pulp::WithSimd for Nearest<'_> {
        type Output = (usize, f64, f64);
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
            let Self { p, lanes, k, d } = self;
            let (mut best, mut b1, mut b2) = (0, f64::INFINITY, f64::INFINITY);
            for b in 0..blocks(lanes, d) {
                let acc = block_dist2(lanes, d, b, p);
                // The block's smallest distance decides whether any lane can matter.
                let mut lo = f64::INFINITY;
                for &v in &acc {
                    lo = lo.min(v);
                }
                if lo >= b2 {
                    continue;
                }
                for (l, &v) in acc.iter().enumerate().take(k - b * LANES) {
                    if v < b1 {
                        b2 = b1;
                        b1 = v;
                        best = b * LANES + l;
                    } else if v < b2 {
                        b2 = v;
                    }
                }
            }
            (best, b1.sqrt(), b2.sqrt())
        }
    }
    pulp::Arch::new().dispatch(Nearest { p, lanes: centre_lanes, k, d })
}

/// One Hamerly assignment of one point; returns whether its label changed.
#[inline]
fn assign(
    p: &[f64],
    st: &mut PointState,
    centres: &[f64],
    centre_lanes: &[f64],
    half_sep: &[f64],
    d: usize,
) -> bool {
    let bound = half_sep[st.label].max(st.lower);
    if st.upper <= bound {
        return false;
    }
    st.upper = dist2(p, &centres[st.label * d..(st.label + 1) * d]).sqrt();
    if st.upper <= bound {
        return false;
    }
    let (best, b1, b2) = scan(p, centre_lanes, half_sep.len(), d);
    let changed = best != st.label;
    *st = PointState { label: best, upper: b1, lower: b2 };
    changed
}

fn lloyd_hamerly(points: &[f64], d: usize, params: &KMeansParams, rng: &mut ChaCha8Rng) -> Run {
    let n = points.len() / d;
    let k = params.clusters;
    let mut centres = seed_plus_plus(points, d, k, rng);
    let mut centre_lanes = to_lanes(&centres, d);
    let mut states: Vec<PointState> = points
        .chunks_exact(d)
        .map(|p| {
            let (label, upper, lower) = scan(p, &centre_lanes, k, d);
            PointState { label, upper, lower }
        })
        .collect();
    let mut half_sep = vec![0.0; k];
    let mut sums = vec![0.0; k * d];
    let mut counts = vec![0usize; k];
    let mut moved = vec![0.0; k];
    let mut newc = vec![0.0; d];
    let mut history = Vec::new();
    let mut iterations = 0;
    let mut previous = inertia_of(points, d, &centres, &states);
    history.push(previous);
    for _ in 0..params.max_iterations {
        iterations += 1;
        // Update step: centre sums in index order (deterministic whatever the threads).
        sums.iter_mut().for_each(|s| *s = 0.0);
        counts.iter_mut().for_each(|c| *c = 0);
        for (p, st) in points.chunks_exact(d).zip(&states) {
            counts[st.label] += 1;
            for (s, v) in sums[st.label * d..(st.label + 1) * d].iter_mut().zip(p) {
                *s += v;
            }
        }
        for c in 0..k {
            if counts[c] > 0 {
                for (v, s) in newc.iter_mut().zip(&sums[c * d..(c + 1) * d]) {
                    *v = s / counts[c] as f64;
                }
            } else {
                // Empty cluster: move it to the point farthest from its own centre.
                let far = (0..n)
                    .max_by(|&a, &b| states[a].upper.total_cmp(&states[b].upper))
                    .unwrap_or(0);
                newc.copy_from_slice(&points[far * d..(far + 1) * d]);
            }
            moved[c] = dist2(&centres[c * d..(c + 1) * d], &newc).sqrt();
            centres[c * d..(c + 1) * d].copy_from_slice(&newc);
        }
        // Bound maintenance after the move.
        let (mut m1, mut m1i, mut m2) = (0.0, 0, 0.0);
        for (c, &m) in moved.iter().enumerate() {
            if m > m1 {
                m2 = m1;
                m1 = m;
                m1i = c;
            } else if m > m2 {
                m2 = m;
            }
        }
        for st in states.iter_mut() {
            st.upper += moved[st.label];
            st.lower -= if st.label == m1i { m2 } else { m1 };
        }
        // Half the distance from each centre to its nearest other centre: the second
        // nearest of all centres, the first being the centre itself at distance 0 (or a
        // duplicate of it, also at 0), by the lane scan.
        fill_lanes(&centres, d, &mut centre_lanes);
        for c in 0..k {
            let (_, _, second) = scan(&centres[c * d..(c + 1) * d], &centre_lanes, k, d);
            half_sep[c] = 0.5 * second;
        }
        let changed: usize = if params.parallel {
            states
                .par_iter_mut()
                .zip(points.par_chunks_exact(d))
                .map(|(st, p)| usize::from(assign(p, st, &centres, &centre_lanes, &half_sep, d)))
                .sum()
        } else {
            states
                .iter_mut()
                .zip(points.chunks_exact(d))
                .map(|(st, p)| usize::from(assign(p, st, &centres, &centre_lanes, &half_sep, d)))
                .sum()
        };
        let inertia = inertia_of(points, d, &centres, &states);
        history.push(inertia);
        let converged = changed == 0
            || previous - inertia <= params.tolerance * previous.max(f64::MIN_POSITIVE);
        previous = inertia;
        if converged {
            break;
        }
    }
    let labels = states.iter().map(|s| s.label).collect();
    Run { centres, labels, inertia: previous, iterations, history }
}

fn inertia_of(points: &[f64], d: usize, centres: &[f64], states: &[PointState]) -> f64 {
    points
        .chunks_exact(d)
        .zip(states)
        .map(|(p, st)| dist2(p, &centres[st.label * d..(st.label + 1) * d]))
        .sum()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, StandardNormal};

    fn blobs(seed: u64, per: usize, centres: &[[f64; 3]]) -> (Mat<f64>, Vec<usize>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut rows = Vec::new();
        let mut truth = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            for _ in 0..per {
                let mut r = [0.0; 3];
                for (j, v) in r.iter_mut().enumerate() {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    *v = centre[j] + 0.05 * e;
                }
                rows.push(r);
                truth.push(c);
            }
        }
        (Mat::from_fn(rows.len(), 3, |i, j| rows[i][j]), truth)
    }

    #[test]
    fn recovers_well_separated_clusters() {
        let cs =
            [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 3.0], [3.0, 3.0, 3.0]];
        let (data, truth) = blobs(1, 40, &cs);
        let fit =
            kmeans(data.as_ref(), &KMeansParams { clusters: 5, restarts: 4, ..Default::default() })
                .unwrap();
        // Same partition up to relabelling: a bijection between true and found labels.
        let mut map = [usize::MAX; 5];
        for (t, l) in truth.iter().zip(&fit.labels) {
            if map[*t] == usize::MAX {
                map[*t] = *l;
            }
            assert_eq!(map[*t], *l);
        }
        let mut found = map.to_vec();
        found.sort_unstable();
        found.dedup();
        assert_eq!(found.len(), 5);
        // Each centre within a few noise widths of a true centre.
        for c in 0..5 {
            let best = cs
                .iter()
                .map(|t| (0..3).map(|j| (fit.centres[(c, j)] - t[j]).powi(2)).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            assert!(best < 0.01, "centre {c} off by {best}");
        }
    }

    #[test]
    fn inertia_never_increases_and_is_deterministic() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let data = Mat::from_fn(600, 4, |_, _| rng.random::<f64>());
        let p = KMeansParams {
            clusters: 30,
            restarts: 2,
            max_iterations: 200,
            tolerance: 0.0,
            seed: 5,
            parallel: false,
        };
        let a = kmeans(data.as_ref(), &p).unwrap();
        for w in a.inertia_history.windows(2) {
            assert!(w[1] <= w[0] * (1.0 + 1e-12), "inertia rose: {w:?}");
        }
        let b = kmeans(data.as_ref(), &p).unwrap();
        assert_eq!(a.labels, b.labels);
        assert_eq!(a.inertia.to_bits(), b.inertia.to_bits());
        // Parallel assignment on 1 or 3 threads gives the same bits.
        let par = KMeansParams { parallel: true, ..p.clone() };
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let c = pool.install(|| kmeans(data.as_ref(), &par)).unwrap();
            assert_eq!(a.labels, c.labels);
            assert_eq!(a.centres, c.centres);
        }
        // A different seed explores differently (the seed is used).
        let other = kmeans(data.as_ref(), &KMeansParams { seed: 6, ..p }).unwrap();
        assert_ne!(a.inertia.to_bits(), other.inertia.to_bits());
    }

    #[test]
    fn hamerly_matches_brute_force_assignment() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let data = Mat::from_fn(500, 3, |_, _| rng.random::<f64>());
        let fit = kmeans(
            data.as_ref(),
            &KMeansParams {
                clusters: 25,
                max_iterations: 500,
                tolerance: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        // At convergence every point sits with its nearest centre.
        for i in 0..500 {
            let p: Vec<f64> = (0..3).map(|j| data[(i, j)]).collect();
            let cs: Vec<f64> = (0..25)
                .flat_map(|c| (0..3).map(move |j| (c, j)))
                .map(|(c, j)| fit.centres[(c, j)])
                .collect();
            let db = cs.chunks_exact(3).map(|c| dist2(&p, c)).fold(f64::INFINITY, f64::min);
            let dl = dist2(&p, &cs[fit.labels[i] * 3..fit.labels[i] * 3 + 3]);
            assert!(dl <= db + 1e-12);
        }
    }

    /// The scalar nearest / second-nearest scan the lane version replaced.
    fn scalar_scan(p: &[f64], centres: &[f64], d: usize) -> (usize, f64, f64) {
        let (mut best, mut b1, mut b2) = (0, f64::INFINITY, f64::INFINITY);
        for (c, centre) in centres.chunks_exact(d).enumerate() {
            let v = dist2(p, centre);
            if v < b1 {
                b2 = b1;
                b1 = v;
                best = c;
            } else if v < b2 {
                b2 = v;
            }
        }
        (best, b1.sqrt(), b2.sqrt())
    }

    #[test]
    fn lane_scan_equals_the_scalar_scan_bit_for_bit_with_ties() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let d = 9;
        for k in [1usize, 2, 15, 16, 17, 50] {
            // Every centre twice (a tie for nearest and second nearest), on a coarse grid
            // so that exact ties between different centres occur too.
            let mut cs: Vec<f64> =
                (0..k.div_ceil(2) * d).map(|_| f64::from(rng.random_range(0..3u8))).collect();
            cs.extend_from_within(..);
            cs.truncate(k * d);
            let lanes = to_lanes(&cs, d);
            for _ in 0..40 {
                let p: Vec<f64> = (0..d).map(|_| f64::from(rng.random_range(0..3u8))).collect();
                let (a, a1, a2) = scan(&p, &lanes, k, d);
                let (b, b1, b2) = scalar_scan(&p, &cs, d);
                assert_eq!((a, a1.to_bits(), a2.to_bits()), (b, b1.to_bits(), b2.to_bits()));
            }
        }
    }

    #[test]
    fn seeding_is_unchanged_by_the_lane_layout() {
        // k-means++ against a straightforward scalar version of the same draws.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (n, d, k) = (1000, 9, 40);
        let uniform: Vec<f64> = (0..n * d).map(|_| rng.random::<f64>()).collect();
        // A random walk: consecutive points are close, so the block pruning skips most
        // blocks once some centres are placed.
        let mut walk = vec![0.0; n * d];
        for i in d..n * d {
            walk[i] = walk[i - d] + 0.05 * (rng.random::<f64>() - 0.5);
        }
        for pts in [uniform, walk] {
            seeding_matches_the_scalar_version(&pts, n, d, k);
        }
    }

    fn seeding_matches_the_scalar_version(pts: &[f64], n: usize, d: usize, k: usize) {
        let got = seed_plus_plus(pts, d, k, &mut ChaCha8Rng::seed_from_u64(1));
        let mut r = ChaCha8Rng::seed_from_u64(1);
        let first = r.random_range(0..n);
        let mut want = pts[first * d..(first + 1) * d].to_vec();
        let mut near: Vec<f64> = pts.chunks_exact(d).map(|p| dist2(p, &want[..d])).collect();
        for c in 1..k {
            let total: f64 = near.iter().sum();
            let target = r.random::<f64>() * total;
            let (mut acc, mut pick) = (0.0, n - 1);
            for (i, &w) in near.iter().enumerate() {
                acc += w;
                if acc > target && w > 0.0 {
                    pick = i;
                    break;
                }
            }
            want.extend_from_slice(&pts[pick * d..(pick + 1) * d]);
            for (p, v) in pts.chunks_exact(d).zip(near.iter_mut()) {
                *v = v.min(dist2(p, &want[c * d..(c + 1) * d]));
            }
        }
        assert_eq!(got, want);
    }

    #[test]
    fn bad_input_is_typed() {
        let data = faer::mat![[0.0, 1.0], [1.0, f64::NAN]];
        assert!(matches!(
            kmeans(data.as_ref(), &KMeansParams { clusters: 1, ..Default::default() }),
            Err(Error::NonFinite { row: 1, col: 1, .. })
        ));
        let data = faer::mat![[0.0, 1.0], [1.0, 2.0]];
        assert!(matches!(
            kmeans(data.as_ref(), &KMeansParams { clusters: 3, ..Default::default() }),
            Err(Error::TooManyModels { models: 3, samples: 2 })
        ));
        let empty = Mat::<f64>::zeros(0, 2);
        assert!(matches!(
            kmeans(empty.as_ref(), &KMeansParams::default()),
            Err(Error::EmptyData { .. })
        ));
    }
}
