//! Gaussian receptive fields of the local models (eq. 19).
//!
//! `w_m(x) = exp(-1/2 (x - c_m)^T D^-1 (x - c_m))` with one diagonal `D` shared by all
//! models. Internally states are standardised, `z_j = (x_j - mean_j) / std_j` (sample
//! mean and standard deviation of the training states, a constant dimension gets
//! `std_j = 1`), so that `D = diag(h^2 std_j^2)` and `w_m = exp(-|z - c_m|^2 / (2 h^2))`.
//!
//! # Width rule
//! The width `h` is in units of the per-dimension data spread ([`WidthRule::Spread`]), or
//! proportional to the typical spacing of the centres ([`WidthRule::Spacing`]: `h` = factor
//! x median distance from a centre to its nearest other centre, in standardised units).
//!
//! # Allocation
//! Centres come from k-means on the standardised states. [`Allocation::Coverage`] is the
//! paper's rule (Section V-B): start from k-means with `N / samples_per_model` centres,
//! then, while some training sample has weight below `threshold` (0.7 in the paper) from
//! every model, add a centre at the least-covered sample (farthest-point insertion). The
//! final set covers every training sample with weight at least `threshold` by
//! construction. [`Allocation::Fixed`] uses exactly the k-means centres.

use std::cell::OnceCell;
use std::collections::BinaryHeap;

use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::error::{to_row_major, Error, Result};
use crate::kdtree::KdTree;
use crate::kmeans::{dist2, kmeans_row_major, KMeansParams};
use crate::lanes::{block_dist2, blocks, to_lanes, LANES};

/// How many local models to use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Allocation {
    /// Exactly this many k-means centres.
    Fixed {
        /// Number of local models `K`.
        models: usize,
    },
    /// k-means with `ceil(N / samples_per_model)` centres, then centres added until every
    /// training sample has weight at least `threshold` from some model.
    Coverage {
        /// Training samples per k-means centre before the coverage pass.
        samples_per_model: f64,
        /// Required maximum weight of every sample (the paper: 0.7).
        threshold: f64,
    },
}

/// How wide the receptive fields are.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum WidthRule {
    /// `h` in units of each dimension's standard deviation.
    Spread(f64),
    /// `h` = factor x median nearest-centre distance (standardised units).
    Spacing(f64),
}

/// Parameters of [`ReceptiveFields::allocate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldParams {
    /// Number of local models.
    pub allocation: Allocation,
    /// Width rule.
    pub width: WidthRule,
    /// k-means settings (its `clusters` field is set from the allocation).
    pub kmeans: KMeansParams,
    /// Weights below this are negligible: such samples are skipped in a model's fit.
    pub cutoff: f64,
}

/// Default training samples per k-means centre of [`Allocation::Coverage`].
pub const DEFAULT_SAMPLES_PER_MODEL: f64 = 100.0;
/// Default width `h` of [`WidthRule::Spread`] (standard deviations).
pub const DEFAULT_WIDTH: f64 = 0.6;

impl Default for FieldParams {
    fn default() -> Self {
        Self {
            allocation: Allocation::Coverage {
                samples_per_model: DEFAULT_SAMPLES_PER_MODEL,
                threshold: 0.7,
            },
            width: WidthRule::Spread(DEFAULT_WIDTH),
            kmeans: KMeansParams {
                // The coverage pass fills whatever k-means leaves uncovered, so a rough
                // clustering is enough (k-means dominated a Table II trial at 30
                // iterations).
                restarts: 1,
                max_iterations: 5,
                tolerance: 1e-3,
                ..Default::default()
            },
            cutoff: 1e-2,
        }
    }
}

impl FieldParams {
    /// The default fields with `models` k-means centres, or (`None`) the coverage rule of
    /// Section V-B from `samples_per_model` samples per centre, and k-means seeded by
    /// `seed` (the options of `nullspace learn-policy` and of the Python `learn_policy`).
    pub fn with_models(models: Option<usize>, samples_per_model: f64, seed: u64) -> Self {
        let defaults = Self::default();
        let allocation = match models {
            Some(models) => Allocation::Fixed { models },
            None => Allocation::Coverage { samples_per_model, threshold: 0.7 },
        };
        Self { allocation, kmeans: KMeansParams { seed, ..defaults.kmeans.clone() }, ..defaults }
    }

    /// Validates the parameters.
    pub fn check(&self) -> Result<()> {
        match self.allocation {
            Allocation::Fixed { models: 0 } => {
                return Err(Error::InvalidParameter {
                    name: "allocation.models",
                    reason: "must be >= 1".into(),
                })
            }
            Allocation::Coverage { samples_per_model, threshold } => {
                if !(samples_per_model >= 1.0) {
                    return Err(Error::InvalidParameter {
                        name: "allocation.samples_per_model",
                        reason: format!("must be >= 1, got {samples_per_model}"),
                    });
                }
                if !(threshold > 0.0 && threshold < 1.0) {
                    return Err(Error::InvalidParameter {
                        name: "allocation.threshold",
                        reason: format!("must be in (0, 1), got {threshold}"),
                    });
                }
            }
            _ => {}
        }
        let (WidthRule::Spread(h) | WidthRule::Spacing(h)) = self.width;
        if !(h > 0.0 && h.is_finite() && width_is_usable(h)) {
            return Err(Error::InvalidParameter {
                name: "width",
                reason: format!("must be > 0 with h^2 a normal finite number, got {h}"),
            });
        }
        if !(self.cutoff > 0.0 && self.cutoff < 1.0) {
            return Err(Error::InvalidParameter {
                name: "cutoff",
                reason: format!("must be in (0, 1), got {}", self.cutoff),
            });
        }
        Ok(())
    }
}

/// What allocation did (no wall-clock times: the fields are part of a policy file, which
/// must not change between two runs on the same data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldReport {
    /// Centres placed by k-means.
    pub kmeans_models: usize,
    /// Centres added by the coverage pass.
    pub added_models: usize,
    /// Smallest over training samples of the largest model weight.
    pub min_max_weight: f64,
    /// k-means inertia (standardised units).
    pub kmeans_inertia: f64,
    /// k-means iterations.
    pub kmeans_iterations: usize,
}

/// The receptive fields: centres and a shared diagonal width.
///
/// Deserialising checks the fields for consistency and rebuilds the derived lane layout
/// of the centres, so a deserialised value is always ready to use (or an error).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredFields")]
pub struct ReceptiveFields {
    pub(crate) dim: usize,
    pub(crate) offset: Vec<f64>,
    pub(crate) scale: Vec<f64>,
    /// Centres in standardised coordinates, row-major `K x dim`.
    pub(crate) centres: Vec<f64>,
    pub(crate) width: f64,
    pub(crate) cutoff: f64,
    pub(crate) report: FieldReport,
    /// The centres again, in the layout of the distance scans. Derived from `centres`:
    /// not stored in files, rebuilt by [`Self::rebuild`].
    #[serde(skip)]
    pub(crate) layout: Layout,
}

/// The centres in blocks of [`LANES`] stored dimension-major (`lanes[(b d + j) LANES +
/// l]` is dimension `j` of the centre in slot `b LANES + l`; the last block is padded with
/// infinitely distant centres), in the leaf order of a k-d tree over the centres, so that
/// the centres of a block lie close together and a block's bounding box lets a scan skip
/// it when the box is beyond the cut-off radius.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Layout {
    pub(crate) lanes: Vec<f64>,
    /// Model index of every slot (padding slots: `u32::MAX`, never reported).
    ids: Vec<u32>,
    /// Per block, the lower then the upper corner of its centres' bounding box (`2 d`
    /// values).
    boxes: Vec<f64>,
}

impl Layout {
    fn of(centres: &[f64], d: usize) -> Self {
        let order = KdTree::build(centres, d).order().to_vec();
        let sorted: Vec<f64> =
            order.iter().flat_map(|&m| centres[m * d..(m + 1) * d].iter().copied()).collect();
        let lanes = to_lanes(&sorted, d);
        let nb = blocks(&lanes, d);
        let mut ids = vec![u32::MAX; nb * LANES];
        for (slot, &m) in order.iter().enumerate() {
            ids[slot] = m as u32;
        }
        let mut boxes = vec![0.0; nb * 2 * d];
        for (b, bx) in boxes.chunks_exact_mut(2 * d).enumerate() {
            let (lo, hi) = bx.split_at_mut(d);
            lo.fill(f64::INFINITY);
            hi.fill(f64::NEG_INFINITY);
            for c in sorted.chunks_exact(d).skip(b * LANES).take(LANES) {
                for j in 0..d {
                    lo[j] = lo[j].min(c[j]);
                    hi[j] = hi[j].max(c[j]);
                }
            }
        }
        Self { lanes, ids, boxes }
    }

    /// Whether block `b` may hold a centre within squared distance `r2` of some point of
    /// the box `lo..hi` (a point when `lo == hi`). The box distance is a lower bound on
    /// every distance the scan computes for the block; the margin covers its rounding, so
    /// a skipped block has no centre the full scan would have reported.
    #[inline(always)]
    fn reaches(&self, b: usize, d: usize, lo: &[f64], hi: &[f64], r2: f64) -> bool {
        let bx = &self.boxes[b * 2 * d..(b + 1) * 2 * d];
        let (blo, bhi) = bx.split_at(d);
        let mut gap2 = 0.0;
        for j in 0..d {
            let g = (blo[j] - hi[j]).max(lo[j] - bhi[j]).max(0.0);
            gap2 += g * g;
        }
        !(gap2 > r2 * (1.0 + 1e-9))
    }
}

/// The stored form of [`ReceptiveFields`]: the same fields in the same order, without
/// the derived lane layout.
#[derive(Deserialize)]
struct StoredFields {
    dim: usize,
    offset: Vec<f64>,
    scale: Vec<f64>,
    centres: Vec<f64>,
    width: f64,
    cutoff: f64,
    report: FieldReport,
}

impl TryFrom<StoredFields> for ReceptiveFields {
    type Error = String;
    fn try_from(s: StoredFields) -> std::result::Result<Self, String> {
        let StoredFields { dim, offset, scale, centres, width, cutoff, report } = s;
        let mut f =
            Self { dim, offset, scale, centres, width, cutoff, report, layout: Layout::default() };
        // Check before rebuilding: the lane layout divides by the dimension.
        f.validate()?;
        f.rebuild();
        Ok(f)
    }
}

/// States per tile of [`ReceptiveFields::scan_many`]: consecutive states (neighbours
/// along a trajectory) share one bounding box and its list of reachable blocks.
const SCAN_ROWS: usize = 16;

/// One state against all centres (the body of [`ReceptiveFields::scan`]). A `WithSimd`
/// implementation rather than a closure, so that the loop is inlined into, and compiled
/// for, the instruction set `pulp` dispatches to.
struct ScanOne<'a, F> {
    fields: &'a ReceptiveFields,
    z: &'a [f64],
    r2: f64,
    f: F,
}

impl<F: FnMut(usize, f64)> pulp::WithSimd for ScanOne<'_, F> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        let Self { fields, z, r2, mut f } = self;
        let layout = &fields.layout;
        let mut dmin = f64::INFINITY;
        for b in 0..fields.lane_blocks() {
            if !layout.reaches(b, fields.dim, z, z, r2) {
                continue;
            }
            let acc = block_dist2(&layout.lanes, fields.dim, b, z);
            for v in acc {
                dmin = dmin.min(v);
            }
            fields.emit(b, &acc, r2, &mut f);
        }
        dmin
    }
}

/// Many states against all centres (the body of [`ReceptiveFields::scan_many`]).
struct ScanMany<'a, F> {
    fields: &'a ReceptiveFields,
    zs: &'a [f64],
    r2: f64,
    f: F,
}

impl<F: FnMut(usize, usize, f64)> pulp::WithSimd for ScanMany<'_, F> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self { fields, zs, r2, mut f } = self;
        let d = fields.dim;
        let layout = &fields.layout;
        let n = zs.len() / d;
        let nb = fields.lane_blocks();
        let mut near: Vec<usize> = Vec::with_capacity(nb);
        let (mut lo, mut hi) = (vec![0.0; d], vec![0.0; d]);
        for i0 in (0..n).step_by(SCAN_ROWS) {
            let i1 = (i0 + SCAN_ROWS).min(n);
            // The tile's bounding box; only the blocks it reaches are scanned.
            lo.fill(f64::INFINITY);
            hi.fill(f64::NEG_INFINITY);
            for z in zs[i0 * d..i1 * d].chunks_exact(d) {
                for j in 0..d {
                    lo[j] = lo[j].min(z[j]);
                    hi[j] = hi[j].max(z[j]);
                }
            }
            near.clear();
            near.extend((0..nb).filter(|&b| layout.reaches(b, d, &lo, &hi, r2)));
            for i in i0..i1 {
                let z = &zs[i * d..(i + 1) * d];
                for &b in &near {
                    if layout.reaches(b, d, z, z, r2) {
                        let acc = block_dist2(&layout.lanes, d, b, z);
                        fields.emit(b, &acc, r2, |m, v| f(i, m, v));
                    }
                }
            }
        }
    }
}

/// Non-negligible weights, grouped by model (compressed rows).
#[derive(Debug, Clone, PartialEq)]
pub struct WeightTable {
    offsets: Vec<usize>,
    samples: Vec<u32>,
    weights: Vec<f64>,
    max_weight: Vec<f64>,
}

impl WeightTable {
    /// Samples and weights of model `m` (samples in increasing order).
    pub fn model(&self, m: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.offsets[m], self.offsets[m + 1]);
        (&self.samples[a..b], &self.weights[a..b])
    }
    /// Number of models.
    pub fn models(&self) -> usize {
        self.offsets.len() - 1
    }
    /// Largest weight of every sample over all models.
    pub fn max_weight(&self) -> &[f64] {
        &self.max_weight
    }
    /// Total number of stored (sample, model) pairs.
    pub fn pairs(&self) -> usize {
        self.samples.len()
    }
}

impl ReceptiveFields {
    /// Places the receptive fields on the training states `x` (`N x n`).
    ///
    /// # Errors
    /// Empty or non-finite data, invalid parameters, more models than samples.
    pub fn allocate(x: MatRef<'_, f64>, params: &FieldParams) -> Result<Self> {
        let mut one = Self::allocate_widths(x, params, &[params.width])?;
        one.pop().ok_or(Error::EmptyData { what: "widths" })
    }

    /// [`Self::allocate`] once for each of `widths` (in place of `params.width`), equal to
    /// it field for field: the k-means run does not depend on the width, so it is shared,
    /// and only the coverage pass and the width rule run per width.
    ///
    /// # Errors
    /// As [`Self::allocate`], for any of the widths.
    pub fn allocate_widths(
        x: MatRef<'_, f64>,
        params: &FieldParams,
        widths: &[WidthRule],
    ) -> Result<Vec<Self>> {
        for &width in widths {
            FieldParams { width, ..params.clone() }.check()?;
        }
        let (n, d) = (x.nrows(), x.ncols());
        if n == 0 {
            return Err(Error::EmptyData { what: "states x" });
        }
        if d == 0 {
            return Err(Error::EmptyData { what: "state dimension" });
        }
        let raw = to_row_major("states x", x)?;
        let (offset, scale) = standardisation(&raw, d);
        let z = standardise_all(&raw, d, &offset, &scale);
        let k0 = match params.allocation {
            Allocation::Fixed { models } => models,
            Allocation::Coverage { samples_per_model, .. } => {
                ((n as f64 / samples_per_model).ceil() as usize).clamp(1, n)
            }
        };
        if k0 > n {
            return Err(Error::TooManyModels { models: k0, samples: n });
        }
        let km = KMeansParams { clusters: k0, ..params.kmeans.clone() };
        km.check(n)?;
        let run = kmeans_row_major(&z, d, &km);
        // The coverage passes of all widths search the same samples: one tree serves them.
        let tree = OnceCell::new();
        let place =
            |rule: WidthRule| Self::finish(&z, d, &offset, &scale, &run, rule, params, &tree);
        Ok(widths.iter().map(|&rule| place(rule)).collect())
    }

    /// The fields of one width from a k-means run on the standardised states `z`; `tree`
    /// is the k-d tree over `z` of the coverage pass, built by the first that needs it.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        z: &[f64],
        d: usize,
        offset: &[f64],
        scale: &[f64],
        run: &crate::kmeans::Run,
        rule: WidthRule,
        params: &FieldParams,
        tree: &OnceCell<KdTree>,
    ) -> Self {
        let k0 = run.centres.len() / d;
        let mut centres = run.centres.clone();
        let width = match rule {
            WidthRule::Spread(h) => h,
            WidthRule::Spacing(f) => f * median_spacing(&centres, d).max(1e-12),
        };
        // Distance of every sample to its labelled centre: an upper bound on the
        // distance to the nearest one (exact at k-means convergence).
        let mut near: Vec<f64> = z
            .chunks_exact(d)
            .zip(&run.labels)
            .map(|(p, &l)| dist2(p, &centres[l * d..(l + 1) * d]))
            .collect();
        let mut added = 0;
        if let Allocation::Coverage { threshold, .. } = params.allocation {
            // w >= threshold  <=>  |z - c|^2 <= 2 h^2 ln(1/threshold).
            let limit = 2.0 * width * width * (1.0 / threshold).ln();
            added = cover(z, d, &mut centres, &mut near, limit, tree);
        }
        let dmax = near.iter().copied().fold(0.0, f64::max);
        let report = FieldReport {
            kmeans_models: k0,
            added_models: added,
            min_max_weight: (-0.5 * dmax / (width * width)).exp(),
            kmeans_inertia: run.inertia,
            kmeans_iterations: run.iterations,
        };
        let mut fields = Self {
            dim: d,
            offset: offset.to_vec(),
            scale: scale.to_vec(),
            centres,
            width,
            cutoff: params.cutoff,
            report,
            layout: Layout::default(),
        };
        fields.rebuild();
        fields
    }

    /// Rebuilds the derived lane layout of the centres (after construction and after
    /// deserialisation).
    pub(crate) fn rebuild(&mut self) {
        self.layout = Layout::of(&self.centres, self.dim);
    }

    /// Calls `f(m, |z - c_m|^2)` for every centre with squared distance below `r2` (in
    /// the layout's order, not in increasing `m`), and returns the smallest squared
    /// distance of the centres it looked at: the smallest of all when that is below `r2`
    /// (always for `r2 = inf`), else some value of at least `r2`. No allocation.
    ///
    /// A scan over blocks of [`LANES`] centres: the inner loop runs over the centres of a
    /// block, so it vectorises, and a block whose bounding box is beyond `r2` is skipped
    /// (the centres of a block are neighbours in a k-d tree, so its box is small). Each
    /// distance is summed over dimensions in order, so it equals [`dist2`] bit for bit.
    ///
    /// The loop is compiled for the best instruction set the processor offers (AVX2 on
    /// most x86-64 machines, chosen at run time through `pulp`); the arithmetic is the
    /// same IEEE operations in the same order whatever the width.
    #[inline]
    pub(crate) fn scan(&self, z: &[f64], r2: f64, f: impl FnMut(usize, f64)) -> f64 {
        pulp::Arch::new().dispatch(ScanOne { fields: self, z, r2, f })
    }

    /// [`Self::scan`] for many standardised states `zs` (row-major): calls `f(i, m, v)`
    /// for every pair with `v < r2`. For each model the states come in increasing order.
    /// Tiled: a tile of consecutive states scans only the blocks its bounding box reaches,
    /// and each state of it only those its own position reaches.
    pub(crate) fn scan_many(&self, zs: &[f64], r2: f64, f: impl FnMut(usize, usize, f64)) {
        pulp::Arch::new().dispatch(ScanMany { fields: self, zs, r2, f });
    }

    /// Number of lane blocks of the distance scan.
    #[inline(always)]
    fn lane_blocks(&self) -> usize {
        blocks(&self.layout.lanes, self.dim)
    }

    /// Calls `f(m, v)` for the centres of lane block `b` with `v < r2`, in order.
    #[inline(always)]
    fn emit(&self, b: usize, acc: &[f64; LANES], r2: f64, mut f: impl FnMut(usize, f64)) {
        let mut any = false;
        for v in acc {
            any |= *v < r2;
        }
        if any {
            for (l, &v) in acc.iter().enumerate() {
                // Padding lanes are infinitely far, so they never pass.
                if v < r2 {
                    f(self.layout.ids[b * LANES + l] as usize, v);
                }
            }
        }
    }

    /// Number of local models `K`.
    pub fn len(&self) -> usize {
        self.centres.len() / self.dim
    }
    /// Whether there are no models (never true for allocated fields).
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }
    /// State dimension `n`.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// The allocation report.
    pub fn report(&self) -> &FieldReport {
        &self.report
    }
    /// Width `h` in standardised units.
    pub fn width(&self) -> f64 {
        self.width
    }
    /// Centre `c_m` in the original state coordinates.
    pub fn centre(&self, m: usize) -> Vec<f64> {
        (0..self.dim)
            .map(|j| self.offset[j] + self.scale[j] * self.centres[m * self.dim + j])
            .collect()
    }
    /// Diagonal of `D` in the original state coordinates (eq. 19).
    pub fn widths(&self) -> Vec<f64> {
        self.scale.iter().map(|s| (self.width * s).powi(2)).collect()
    }
    /// `w_m(x)` of eq. 19.
    pub fn weight(&self, m: usize, x: &[f64]) -> f64 {
        let d2: f64 = (0..self.dim)
            .map(|j| {
                let z = (x[j] - self.offset[j]) / self.scale[j];
                (z - self.centres[m * self.dim + j]).powi(2)
            })
            .sum();
        (-0.5 * d2 / (self.width * self.width)).exp()
    }

    /// Squared standardised radius beyond which weights are below the cutoff.
    pub(crate) fn radius2(&self) -> f64 {
        2.0 * self.width * self.width * (1.0 / self.cutoff).ln()
    }

    /// Standardises one state into `z` (no allocation).
    #[inline]
    pub(crate) fn standardise_into(&self, x: &[f64], z: &mut [f64]) {
        for j in 0..self.dim {
            z[j] = (x[j] - self.offset[j]) / self.scale[j];
        }
    }

    /// Standardises every state of `raw` (row-major, `dim` columns).
    pub(crate) fn standardise_rows(&self, raw: &[f64]) -> Vec<f64> {
        standardise_all(raw, self.dim, &self.offset, &self.scale)
    }

    /// The non-negligible weights (>= cutoff) of every sample of `x` (`N x n`), grouped by
    /// model.
    pub fn weights(&self, x: MatRef<'_, f64>) -> Result<WeightTable> {
        if x.ncols() != self.dim {
            return Err(Error::DimensionMismatch {
                what: "states x columns",
                expected: self.dim,
                found: x.ncols(),
            });
        }
        let raw = to_row_major("states x", x)?;
        Ok(self.weights_row_major(&raw))
    }

    pub(crate) fn weights_row_major(&self, raw: &[f64]) -> WeightTable {
        let d = self.dim;
        let k = self.len();
        let r2 = self.radius2();
        let inv = -0.5 / (self.width * self.width);
        let n = raw.len() / d;
        let z = self.standardise_rows(raw);
        let mut pairs: Vec<(u32, u32, f64)> = Vec::new();
        let mut max_weight = vec![0.0; n];
        self.scan_many(&z, r2, |i, m, v| {
            let w = (inv * v).exp();
            if w >= self.cutoff {
                pairs.push((m as u32, i as u32, w));
                if w > max_weight[i] {
                    max_weight[i] = w;
                }
            }
        });
        // Counting sort by model keeps samples in increasing order within a model.
        let mut offsets = vec![0usize; k + 1];
        for &(m, _, _) in &pairs {
            offsets[m as usize + 1] += 1;
        }
        for m in 0..k {
            offsets[m + 1] += offsets[m];
        }
        let mut fill = offsets.clone();
        let mut samples = vec![0u32; pairs.len()];
        let mut weights = vec![0.0; pairs.len()];
        for &(m, i, w) in &pairs {
            let at = fill[m as usize];
            samples[at] = i;
            weights[at] = w;
            fill[m as usize] += 1;
        }
        WeightTable { offsets, samples, weights, max_weight }
    }

    /// Checks a deserialised value for consistency (before its lane layout is rebuilt).
    fn validate(&self) -> std::result::Result<(), String> {
        let d = self.dim;
        if d == 0 || self.offset.len() != d || self.scale.len() != d {
            return Err("field dimensions disagree".into());
        }
        if self.centres.is_empty() || !self.centres.len().is_multiple_of(d) {
            return Err("centre array has the wrong length".into());
        }
        if !(self.width > 0.0
            && self.width.is_finite()
            && width_is_usable(self.width)
            && self.cutoff > 0.0
            && self.cutoff < 1.0)
        {
            return Err("bad width or cutoff".into());
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&self.offset)
            || !finite(&self.centres)
            || !self.scale.iter().all(|s| *s > 0.0 && s.is_finite())
        {
            return Err("non-finite field parameters".into());
        }
        Ok(())
    }
}

/// Whether the weights of width `h` can be computed: `h^2` and the cutoff radius `2 h^2
/// ln(1/cutoff)` (at most `2 h^2 ln(1e300)`) are normal finite numbers.
fn width_is_usable(h: f64) -> bool {
    let h2 = h * h;
    h2.is_normal() && (2.0 * h2 * 700.0).is_finite() && (1.0 / h2).is_finite()
}

/// The coverage pass: while some sample's squared distance to its nearest centre (`near`)
/// exceeds `limit`, adds a centre at the farthest such sample (the last one on ties) and
/// lowers `near`. Returns the number of centres added. `tree` is the k-d tree over the
/// samples `z` (built here on the first insertion if it is not yet).
fn cover(
    z: &[f64],
    d: usize,
    centres: &mut Vec<f64>,
    near: &mut [f64],
    limit: f64,
    tree: &OnceCell<KdTree>,
) -> usize {
    // Max-heap of (near, index) with lazy deletion: `near` only decreases, an entry is
    // current iff its key equals the sample's `near`; ties pop the largest index, which is
    // what `Iterator::max_by` returns.
    let mut heap: BinaryHeap<(i64, usize)> =
        near.iter().enumerate().map(|(i, &v)| (total_key(v), i)).collect();
    let mut added = 0;
    // Built on the first insertion: per node of the k-d tree over the training samples,
    // the largest `near` of its samples.
    let mut bound: Option<Vec<f64>> = None;
    while let Some(&(key, worst)) = heap.peek() {
        if key != total_key(near[worst]) {
            heap.pop();
            continue;
        }
        let dmax = near[worst];
        if dmax <= limit {
            break;
        }
        let c0 = centres.len();
        centres.extend_from_slice(&z[worst * d..(worst + 1) * d]);
        let cnew = &centres[c0..c0 + d];
        // Only samples closer to the new centre than their current nearest one change:
        // the tree skips the subtrees whose largest `near` is below their box's distance (same
        // `dist2`, so the same values as a full pass over the samples).
        let samples = tree.get_or_init(|| KdTree::build(z, d));
        let bound = bound.get_or_insert_with(|| samples.maxima(near));
        samples.lower(cnew, near, bound, &mut |i, v| heap.push((total_key(v), i)));
        added += 1;
    }
    added
}

/// An integer key ordered like [`f64::total_cmp`].
#[inline]
fn total_key(v: f64) -> i64 {
    let b = v.to_bits() as i64;
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

/// Per-dimension sample mean and standard deviation (1 for a constant dimension).
fn standardisation(raw: &[f64], d: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (raw.len() / d) as f64;
    let mut mean = vec![0.0; d];
    for row in raw.chunks_exact(d) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = vec![0.0; d];
    for row in raw.chunks_exact(d) {
        for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    let scale = var
        .iter()
        .map(|s| {
            let sd = (s / (n - 1.0).max(1.0)).sqrt();
            if sd > 1e-12 * (1.0 + mean.iter().map(|m| m.abs()).fold(0.0, f64::max)) {
                sd
            } else {
                1.0
            }
        })
        .collect();
    (mean, scale)
}

fn standardise_all(raw: &[f64], d: usize, offset: &[f64], scale: &[f64]) -> Vec<f64> {
    raw.chunks_exact(d)
        .flat_map(|row| row.iter().zip(offset).zip(scale).map(|((v, o), s)| (v - o) / s))
        .collect()
}

/// Median over centres of the distance to the nearest other centre.
fn median_spacing(centres: &[f64], d: usize) -> f64 {
    let k = centres.len() / d;
    if k < 2 {
        return 1.0;
    }
    let mut nn: Vec<f64> = (0..k)
        .map(|a| {
            (0..k)
                .filter(|&b| b != a)
                .map(|b| dist2(&centres[a * d..(a + 1) * d], &centres[b * d..(b + 1) * d]))
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .collect();
    nn.sort_by(f64::total_cmp);
    nn[k / 2]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use faer::Mat;
    use rand::{Rng, SeedableRng};

    fn cloud(n: usize, d: usize, seed: u64) -> Mat<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Mat::from_fn(n, d, |_, j| rng.random::<f64>() * (j + 1) as f64 + 10.0 * j as f64)
    }

    #[test]
    fn coverage_rule_gives_every_sample_weight_threshold() {
        let x = cloud(800, 3, 1);
        let p = FieldParams {
            allocation: Allocation::Coverage { samples_per_model: 40.0, threshold: 0.7 },
            width: WidthRule::Spread(0.2),
            ..Default::default()
        };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        assert!(f.report.added_models > 0, "this width needs extra centres");
        let table = f.weights(x.as_ref()).unwrap();
        for (i, &w) in table.max_weight().iter().enumerate() {
            // Cross-check with eq. 19 evaluated directly.
            let xi: Vec<f64> = (0..3).map(|j| x[(i, j)]).collect();
            let direct = (0..f.len()).map(|m| f.weight(m, &xi)).fold(0.0, f64::max);
            assert!((direct - w).abs() < 1e-12);
            assert!(w >= 0.7 - 1e-12, "sample {i} has max weight {w}");
        }
        assert!(f.report.min_max_weight >= 0.7 - 1e-12);
    }

    #[test]
    fn coverage_pass_matches_full_pass_bit_for_bit() {
        // Reference: one full pass over the samples per inserted centre.
        fn full_pass(z: &[f64], d: usize, centres: &mut Vec<f64>, near: &mut [f64], limit: f64) {
            while let Some((worst, &dmax)) =
                near.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))
            {
                if dmax <= limit {
                    break;
                }
                let c0 = centres.len();
                centres.extend_from_slice(&z[worst * d..(worst + 1) * d]);
                for (p, nd) in z.chunks_exact(d).zip(near.iter_mut()) {
                    *nd = nd.min(dist2(p, &centres[c0..c0 + d]));
                }
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (n, d, limit, grid) in [
            (2000, 9, 1.5, false),
            (700, 3, 0.05, false),
            (50, 1, 1e-4, false),
            (300, 2, 0.5, true),
        ] {
            // Integer grids and duplicated samples exercise ties.
            let mut z: Vec<f64> =
                (0..n * d)
                    .map(|_| {
                        if grid {
                            rng.random_range(0..8) as f64
                        } else {
                            rng.random::<f64>() * 3.0
                        }
                    })
                    .collect();
            z.copy_within(0..d * 10, d * 10);
            let start: Vec<f64> = z[..d].to_vec();
            let near0: Vec<f64> = z.chunks_exact(d).map(|p| dist2(p, &start)).collect();
            let (mut c1, mut n1) = (start.clone(), near0.clone());
            let (mut c2, mut n2) = (start, near0);
            let added = cover(&z, d, &mut c1, &mut n1, limit, &OnceCell::new());
            full_pass(&z, d, &mut c2, &mut n2, limit);
            assert!(added > 0);
            assert_eq!(c1.len(), c2.len());
            assert!(c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(n1.iter().zip(&n2).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn fields_of_many_widths_equal_one_allocation_per_width() {
        let x = cloud(600, 3, 9);
        for allocation in [
            Allocation::Coverage { samples_per_model: 60.0, threshold: 0.7 },
            Allocation::Fixed { models: 25 },
        ] {
            let p = FieldParams { allocation, ..Default::default() };
            let rules = [WidthRule::Spread(0.3), WidthRule::Spread(1.2), WidthRule::Spacing(0.8)];
            let many = ReceptiveFields::allocate_widths(x.as_ref(), &p, &rules).unwrap();
            for (f, &width) in many.iter().zip(&rules) {
                let one = FieldParams { width, ..p.clone() };
                assert_eq!(*f, ReceptiveFields::allocate(x.as_ref(), &one).unwrap());
            }
            assert!(many[0].len() >= many[1].len());
        }
    }

    #[test]
    fn fixed_count_and_weight_table_matches_brute_force() {
        let x = cloud(300, 2, 2);
        let p = FieldParams {
            allocation: Allocation::Fixed { models: 17 },
            width: WidthRule::Spacing(1.0),
            ..Default::default()
        };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        assert_eq!(f.len(), 17);
        let t = f.weights(x.as_ref()).unwrap();
        let mut count = 0;
        for m in 0..17 {
            let (s, w) = t.model(m);
            for i in 0..300 {
                let xi = [x[(i, 0)], x[(i, 1)]];
                let direct = f.weight(m, &xi);
                match s.iter().position(|&k| k as usize == i) {
                    Some(at) => assert!((w[at] - direct).abs() < 1e-14),
                    None => assert!(direct < p.cutoff * (1.0 + 1e-9)),
                }
                count += usize::from(direct >= p.cutoff);
            }
        }
        assert_eq!(count, t.pairs());
        // D in original units: widths scale with each dimension's spread.
        let w = f.widths();
        assert!(w[1] > w[0]);
    }

    /// The pruned scans report exactly the pairs of a brute-force pass, with the same
    /// distances bit for bit: one state at a time (`scan`, any order) and many at once
    /// (`scan_many`, each model's states in increasing order).
    #[test]
    fn scans_match_dist2_bit_for_bit_across_blocks() {
        // Many blocks of centres, so that blocks are skipped and block boundaries crossed.
        let x = cloud(2000, 9, 4);
        let p = FieldParams {
            allocation: Allocation::Fixed { models: 20 * LANES + 7 },
            kmeans: KMeansParams { max_iterations: 1, ..FieldParams::default().kmeans },
            ..Default::default()
        };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        let k = f.len();
        let xr = x.as_ref();
        let raw: Vec<f64> = (0..2000).flat_map(|i| (0..9).map(move |j| xr[(i, j)])).collect();
        let zs = f.standardise_rows(&raw);
        let want = |i: usize| -> Vec<f64> {
            (0..k).map(|m| dist2(&zs[i * 9..(i + 1) * 9], &f.centres[m * 9..(m + 1) * 9])).collect()
        };
        let r2 = f.radius2();
        for i in (0..2000).step_by(97) {
            let all = want(i);
            for r2 in [all[all.len() / 2], r2] {
                let mut got = Vec::new();
                let dmin = f.scan(&zs[i * 9..(i + 1) * 9], r2, |m, v| got.push((m, v.to_bits())));
                got.sort_unstable();
                let expect: Vec<(usize, u64)> = all
                    .iter()
                    .enumerate()
                    .filter(|&(_, v)| *v < r2)
                    .map(|(m, v)| (m, v.to_bits()))
                    .collect();
                assert_eq!(got, expect);
                let nearest = all.iter().copied().fold(f64::INFINITY, f64::min);
                if nearest < r2 {
                    assert_eq!(dmin.to_bits(), nearest.to_bits());
                } else {
                    assert!(dmin >= r2);
                }
            }
            let mut seen = 0;
            f.scan(&zs[i * 9..(i + 1) * 9], f64::INFINITY, |_, _| seen += 1);
            assert_eq!(seen, k, "an infinite radius reaches every centre");
        }
        let mut pairs = Vec::new();
        f.scan_many(&zs, r2, |i, m, v| pairs.push((m, i, v.to_bits())));
        let mut by_model = pairs.clone();
        by_model.sort_by_key(|&(m, _, _)| m); // stable: keeps the emission order per model
        assert!(by_model.windows(2).all(|w| w[0].0 != w[1].0 || w[0].1 < w[1].1));
        by_model.sort_unstable();
        let mut expect = Vec::new();
        let mut skipped = 0;
        for i in 0..2000 {
            for (m, v) in want(i).into_iter().enumerate() {
                if v < r2 {
                    expect.push((m, i, v.to_bits()));
                } else {
                    skipped += 1;
                }
            }
        }
        expect.sort_unstable();
        assert_eq!(by_model, expect);
        assert!(skipped > 0 && !expect.is_empty());
    }

    #[test]
    fn deserialised_fields_are_checked_and_ready_to_use() {
        let x = cloud(500, 3, 6);
        let p = FieldParams { allocation: Allocation::Fixed { models: 40 }, ..Default::default() };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&f, cfg).unwrap();
        let (back, _): (ReceptiveFields, usize) =
            bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, f);
        assert_eq!(back.weights(x.as_ref()).unwrap(), f.weights(x.as_ref()).unwrap());
        // A corrupt stored value is a decoding error, not fields that fail later.
        let mut bad = f.clone();
        bad.width = 0.0;
        let bytes = bincode::serde::encode_to_vec(&bad, cfg).unwrap();
        let r: Result<(ReceptiveFields, usize), _> = bincode::serde::decode_from_slice(&bytes, cfg);
        assert!(r.is_err());
    }

    #[test]
    fn bad_parameters_are_typed() {
        let x = cloud(10, 2, 3);
        let p = FieldParams { allocation: Allocation::Fixed { models: 11 }, ..Default::default() };
        assert!(matches!(
            ReceptiveFields::allocate(x.as_ref(), &p),
            Err(Error::TooManyModels { models: 11, samples: 10 })
        ));
        let p = FieldParams { width: WidthRule::Spread(-1.0), ..Default::default() };
        assert!(matches!(
            ReceptiveFields::allocate(x.as_ref(), &p),
            Err(Error::InvalidParameter { name: "width", .. })
        ));
        let p = FieldParams::default();
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        let wrong = Mat::<f64>::zeros(3, 3);
        assert!(matches!(
            f.weights(wrong.as_ref()),
            Err(Error::DimensionMismatch { expected: 2, found: 3, .. })
        ));
    }
}
