//! Locally weighted linear null-space policies: fitting (CPL, CCL), prediction, files.
//!
//! `pi(x) = sum_m w_m(x) B_m phi_m(x) / sum_m w_m(x)` (eq. 18-19), where each local model
//! is affine in the state. We write the regressor of model `m` as
//! `phi_m(x) = [(z - c_m) / h; 1]` (standardised offset from the centre, in units of the
//! width): the same affine family as eq. 18's `[x; 1]`, reparametrised so that the
//! normal equations are well scaled and the ridge shrinks each model towards its local
//! mean rather than towards a zero slope in raw units.
//!
//! Each model solves its own weighted least-squares problem (eq. 17; `docs/policy.md`):
//! `min_B sum_n w_m(x_n) ||ns_u_n - R_n B phi_n||^2` with `R_n = N̂_n` (CPL, eq. 17) or
//! `R_n = P_n = û_n û_nᵀ` (CCL, Howard et al. 2009). With `b = vec(B)` row-major the
//! normal equations are
//! `sum_n w (R_nᵀR_n ⊗ phi_n phi_nᵀ) b = sum_n w vec(R_nᵀ ns_u_n phi_nᵀ)`.
//!
//! # Assembly
//! Both factors are symmetric, so the `q(n+1)`-square matrix only has
//! `q(q+1)/2 x (n+1)(n+2)/2` distinct sums (28 x 55 = 1540 for the wiping task, against
//! 4900 entries). We accumulate exactly those as one matrix product `Yᵀ K` per chunk of
//! samples, `Y[n, ab] = w_n (R_nᵀR_n)_ab`, `K[n, ij] = phi_i phi_j`, with faer's GEMM, and
//! expand once per model. Samples whose weight is below the fields' cutoff are skipped.
//! The system is solved by Cholesky (faer) after adding `ridge x mean(diag)` to the
//! diagonal.

use std::path::Path;
use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::cholesky::llt::solve::solve_in_place;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use nullspace_data::container::Kind;
use nullspace_data::StackRef;

use crate::error::{check_finite, to_row_major, Error, Result};
use crate::fields::{ReceptiveFields, WeightTable};
use crate::global::{as_local_coefficients, Features, GlobalSystem};
use crate::select::SelectionReport;

/// Which projection the local models are fitted through.
#[derive(Debug, Clone, Copy)]
pub enum Projection<'a> {
    /// Constrained policy learning (eq. 17): one projector `N̂_n` (`q x q`) per sample,
    /// e.g. from `nullspace_constraints::GroupedConstraints::projectors`.
    Cpl(StackRef<'a>),
    /// Constraint consistent learning: `P_n = û_n û_nᵀ`, `û_n = ns_u_n / ||ns_u_n||`,
    /// built here from the targets.
    Ccl,
}

/// The method a policy was fitted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PolicyMethod {
    /// LWCPL.
    Cpl,
    /// LWCCL.
    Ccl,
}

/// The family of policy models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PolicyModel {
    /// Locally weighted affine models, each fitted on its own (eq. 17-19).
    LocalLinear,
    /// A global model on normalised Gaussian features at the receptive fields' centres,
    /// `pi(x) = sum_m beta_m(x) w_m`, all `w_m` fitted jointly (the CCL toolbox's
    /// `ccl_learnp_pi`; `crate::global`).
    GlobalRbf,
}

impl PolicyModel {
    /// Its name in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PolicyModel::LocalLinear => "local-linear",
            PolicyModel::GlobalRbf => "global-rbf",
        }
    }
}

/// How the samples of a CCL fit ([`Projection::Ccl`]) are weighted. CPL's projectors do
/// not come from the sample itself, so its samples always count equally.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum CclWeighting {
    /// Every sample counts equally: the objective of the paper and of the CCL toolbox's
    /// `ccl_learnp_pi`.
    #[default]
    Uniform,
    /// Sample `n` weighted by `||ns_u_n||^2`. CCL takes the direction `û_n` of the noisy
    /// `ns_u_n` as the sample's constraint; noise `e` tilts it by about `|e| / ||ns_u_n||`,
    /// so the residual at the true policy has variance about
    /// `sigma^2 ||pi||^2 / ||ns_u_n||^2`. A sample whose motion is near the noise level has
    /// a random direction and, unweighted, a residual of order `||pi||^2` that dominates
    /// the fit. These weights are the inverse of that variance (for a policy of roughly
    /// constant magnitude): the objective becomes `sum (||ns_u_n||^2 - ns_u_nᵀ pî)^2`.
    /// The weights are divided by the largest `||ns_u_n||^2` (which changes neither the
    /// fit, whose ridge is relative, nor the relative scores), so that weighted sums of
    /// squares cannot overflow where the unweighted ones do not.
    ///
    /// That reasoning needs noise of a fixed level `sigma`. Noise proportional to the
    /// motion tilts every `û_n` by about the same angle, and these weights then only let
    /// the fast samples outvote the slow ones: use [`CclWeighting::Uniform`] there
    /// (`docs/results/weighting.md`: worse than uniform on the CCL toys with proportional
    /// noise, in 39 of 40 cases).
    SquaredNorm,
}

impl CclWeighting {
    /// The weight of every sample of the targets `ns_u` (row-major, `q` per sample)
    /// fitted through `projection`.
    pub(crate) fn weights(self, ns_u: &[f64], q: usize, projection: &Projection<'_>) -> Vec<f64> {
        let n = ns_u.len() / q.max(1);
        match (self, projection) {
            (CclWeighting::SquaredNorm, Projection::Ccl) => {
                let norms: Vec<f64> =
                    ns_u.chunks_exact(q).map(|u| u.iter().map(|v| v * v).sum()).collect();
                let largest = norms.iter().copied().fold(0.0, f64::max);
                if largest > 0.0 {
                    norms.into_iter().map(|v| v / largest).collect()
                } else {
                    vec![1.0; n]
                }
            }
            _ => vec![1.0; n],
        }
    }
}

/// Parameters of one policy fit with a fixed ridge ([`PolicyParams::fit`]); choosing them
/// from the data is [`crate::SelectionParams`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyParams {
    /// Ridge, relative to the mean diagonal of each model's normal matrix (of the joint
    /// normal matrix for [`PolicyModel::GlobalRbf`]).
    pub ridge: f64,
    /// The model family.
    pub model: PolicyModel,
    /// Fit the local models on the rayon pool (results do not change).
    pub parallel: bool,
    /// How CCL's samples are weighted (CPL ignores it).
    #[serde(default)]
    pub ccl_weighting: CclWeighting,
}

/// Default relative ridge of LWCPL (the sensitivity sweep in `docs/policy.md`).
pub const DEFAULT_RIDGE_CPL: f64 = 1e-1;
/// Default relative ridge of LWCCL: its best setting in the same sweep. CCL only sees
/// one direction per sample, and strong shrinkage towards the minimum-norm solution is
/// what keeps its unobserved components small.
pub const DEFAULT_RIDGE_CCL: f64 = 1.0;
/// Default relative ridge of [`PolicyParams`] (LWCPL's).
pub const DEFAULT_RIDGE: f64 = DEFAULT_RIDGE_CPL;

impl Default for PolicyParams {
    fn default() -> Self {
        Self {
            ridge: DEFAULT_RIDGE,
            model: PolicyModel::LocalLinear,
            parallel: false,
            ccl_weighting: CclWeighting::Uniform,
        }
    }
}

/// Per-model fit diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelReport {
    /// Samples with non-negligible weight.
    pub samples: usize,
    /// Sum of the weights.
    pub weight_sum: f64,
    /// Kish effective sample size `(sum w)^2 / sum w^2`.
    pub effective_samples: f64,
    /// `(max L_ii / min L_ii)^2` of the Cholesky factor: a lower bound on the condition
    /// number of the regularised normal matrix (infinite for an empty model).
    pub condition_estimate: f64,
}

/// Fit diagnostics. They hold no wall-clock time, so a policy fitted twice from the same
/// data is the same file byte for byte (the times are [`PolicyFit::timing`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyReport {
    /// LWCPL or LWCCL.
    pub method: PolicyMethod,
    /// The model family.
    pub model: PolicyModel,
    /// The relative ridge used.
    pub ridge: f64,
    /// How CCL's samples were weighted.
    #[serde(default)]
    pub ccl_weighting: CclWeighting,
    /// How the ridge, width and model were chosen, when they were (by
    /// [`crate::SelectionParams::fit`]).
    pub selection: Option<SelectionReport>,
    /// One entry per local model (for [`PolicyModel::GlobalRbf`]: per feature, each with
    /// the joint system's condition estimate).
    pub models: Vec<ModelReport>,
    /// Stored (sample, model) pairs with non-negligible weight.
    pub pairs: usize,
}

/// Where the time of a fit went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyTiming {
    /// Seconds computing the weights (0 when they were given).
    pub weights: f64,
    /// Seconds (summed over models) accumulating the normal equations.
    pub normal_equations: f64,
    /// Seconds (summed over models) in Cholesky and the triangular solves.
    pub solves: f64,
}

/// A fitted policy and where the time of its fit went.
#[derive(Debug, Clone)]
pub struct PolicyFit {
    /// The policy.
    pub policy: Policy,
    /// Seconds per stage.
    pub timing: PolicyTiming,
}

/// A fitted locally weighted linear policy.
///
/// Deserialising checks the policy for consistency (as [`Policy::from_bytes`] does), so a
/// deserialised value is usable or an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredPolicy")]
pub struct Policy {
    fields: ReceptiveFields,
    actions: usize,
    /// `K` blocks of `q x (n+1)` row-major coefficient matrices `B_m`.
    coefficients: Vec<f64>,
    report: PolicyReport,
}

/// The stored form of [`Policy`]: the same fields in the same order, checked on the way in.
#[derive(Deserialize)]
struct StoredPolicy {
    fields: ReceptiveFields,
    actions: usize,
    coefficients: Vec<f64>,
    report: PolicyReport,
}

impl TryFrom<StoredPolicy> for Policy {
    type Error = String;
    fn try_from(s: StoredPolicy) -> std::result::Result<Self, String> {
        let StoredPolicy { fields, actions, coefficients, report } = s;
        let p = Self { fields, actions, coefficients, report };
        p.validate()?;
        Ok(p)
    }
}

/// What every local fit of one policy shares: the fields, the standardised training
/// states and the per-sample targets (each solve takes its own ridge,
/// [`LocalProblems::solve_expanded`]).
pub(crate) struct LocalProblems<'a> {
    pub(crate) fields: &'a ReceptiveFields,
    /// Standardised states, row-major `N x n`.
    pub(crate) zs: &'a [f64],
    pub(crate) targets: &'a Targets,
    pub(crate) q: usize,
}

/// The checked training data of a fit, row-major.
pub(crate) struct TrainingSet<'a> {
    pub(crate) xs: Vec<f64>,
    pub(crate) us: Vec<f64>,
    pub(crate) q: usize,
    pub(crate) method: PolicyMethod,
    pub(crate) projection: Projection<'a>,
    pub(crate) ccl_weighting: CclWeighting,
}

/// Samples per GEMM chunk when accumulating the normal equations.
const CHUNK: usize = 128;

#[inline]
pub(crate) fn packed(i: usize, j: usize, n: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * n - i * (i + 1) / 2 + j
}

/// Per-thread scratch of the local fits. The per-chunk buffers are stored transposed
/// (one column per sample), so that packing a sample writes contiguous memory. It holds
/// the normal equations of `sets` target sets of the same model side by side (the fits of
/// [`fit_shared`]: one GEMM for all of them, over one packing of `phi phiᵀ`); set `j`
/// is rows `j pg..(j + 1) pg` of `m` and `j q..(j + 1) q` of `r`.
pub(crate) struct Workspace {
    /// `sets pg x CHUNK`: column `r` is `w_r` times packed `R_rᵀR_r` of every set.
    yt: Mat<f64>,
    /// `pp x CHUNK`: column `r` is packed `phi_r phi_rᵀ`.
    kt: Mat<f64>,
    /// `sets q x CHUNK`: column `r` is `w_r R_rᵀ ns_u_r` of every set.
    ht: Mat<f64>,
    /// `p x CHUNK`: column `r` is `phi_r`.
    phit: Mat<f64>,
    /// Packed normal matrices `sets pg x pp` of the model being assembled.
    pub(crate) m: Mat<f64>,
    /// Right-hand sides `sets q x p` of the model being assembled.
    pub(crate) r: Mat<f64>,
    /// The expanded normal matrix `q(n+1)` square and right-hand side of one set, before
    /// the ridge.
    normal: Mat<f64>,
    rhs: Mat<f64>,
    a: Mat<f64>,
    b: Mat<f64>,
    mem: MemBuffer,
}

impl Workspace {
    pub(crate) fn new(q: usize, p: usize) -> Self {
        Self::with_sets(q, p, 1)
    }

    /// Scratch for `sets` target sets assembled together.
    pub(crate) fn with_sets(q: usize, p: usize, sets: usize) -> Self {
        let (pg, pp) = (q * (q + 1) / 2, p * (p + 1) / 2);
        Self {
            yt: Mat::zeros(sets * pg, CHUNK),
            kt: Mat::zeros(pp, CHUNK),
            ht: Mat::zeros(sets * q, CHUNK),
            phit: Mat::zeros(p, CHUNK),
            m: Mat::zeros(sets * pg, pp),
            r: Mat::zeros(sets * q, p),
            normal: Mat::zeros(q * p, q * p),
            rhs: Mat::zeros(q * p, 1),
            a: Mat::zeros(q * p, q * p),
            b: Mat::zeros(q * p, 1),
            mem: MemBuffer::new(cholesky_in_place_scratch::<f64>(
                q * p,
                Par::Seq,
                Default::default(),
            )),
        }
    }
}

/// Per-sample pieces of the normal equations: packed `R_nᵀR_n` and `R_nᵀ ns_u_n`.
pub(crate) struct Targets {
    pub(crate) gram: Vec<f64>,
    pub(crate) rhs: Vec<f64>,
}

impl Targets {
    /// `||ns_u_s - R_s p||^2 = |ns_u_s|^2 - 2 (R_sᵀ ns_u_s)ᵀ p + pᵀ R_sᵀR_s p`, the
    /// residual of prediction `p` at sample `s` (`uu` = `|ns_u_s|^2`), in the fitted
    /// projection and without forming `R_s`.
    pub(crate) fn residual(&self, s: usize, q: usize, uu: f64, p: &[f64]) -> f64 {
        let pg = q * (q + 1) / 2;
        let g = &self.gram[s * pg..(s + 1) * pg];
        let h = &self.rhs[s * q..(s + 1) * q];
        let mut quad = 0.0;
        for a in 0..q {
            quad += g[packed(a, a, q)] * p[a] * p[a];
            for b in a + 1..q {
                quad += 2.0 * g[packed(a, b, q)] * p[a] * p[b];
            }
        }
        let lin: f64 = h.iter().zip(p).map(|(h, p)| h * p).sum();
        uu - 2.0 * lin + quad
    }
}

/// The targets of every sample, each scaled by its [`CclWeighting::weight`].
pub(crate) fn targets(
    ns_u: &[f64],
    q: usize,
    projection: &Projection<'_>,
    weighting: CclWeighting,
) -> Targets {
    let n = ns_u.len() / q;
    let pg = q * (q + 1) / 2;
    let weights = weighting.weights(ns_u, q, projection);
    let mut gram = vec![0.0; n * pg];
    let mut rhs = vec![0.0; n * q];
    for s in 0..n {
        let u = &ns_u[s * q..(s + 1) * q];
        let g = &mut gram[s * pg..(s + 1) * pg];
        let h = &mut rhs[s * q..(s + 1) * q];
        match projection {
            Projection::Cpl(projectors) => {
                let r = projectors.block(s);
                for a in 0..q {
                    for b in a..q {
                        g[packed(a, b, q)] = (0..q).map(|c| r[c * q + a] * r[c * q + b]).sum();
                    }
                    h[a] = (0..q).map(|c| r[c * q + a] * u[c]).sum();
                }
            }
            Projection::Ccl => {
                let norm2: f64 = u.iter().map(|v| v * v).sum();
                if norm2 > f64::MIN_POSITIVE {
                    let w = weights[s];
                    for a in 0..q {
                        for b in a..q {
                            g[packed(a, b, q)] = w * u[a] * u[b] / norm2;
                        }
                    }
                    // P ns_u = ns_u since û is parallel to ns_u.
                    for (h, v) in h.iter_mut().zip(u) {
                        *h = w * v;
                    }
                }
            }
        }
    }
    Targets { gram, rhs }
}

impl PolicyParams {
    /// Fits a locally weighted policy to the targets `ns_u` (`N x q`) at states `x`
    /// (`N x n`), on the given receptive fields.
    ///
    /// # Errors
    /// Empty data, shape mismatches (states, targets, fields, projectors), non-finite
    /// values, invalid parameters, and (only with `ridge = 0`) a singular local model.
    pub fn fit(
        &self,
        x: MatRef<'_, f64>,
        ns_u: MatRef<'_, f64>,
        projection: Projection<'_>,
        fields: &ReceptiveFields,
    ) -> Result<PolicyFit> {
        let data = self.training_set(x, ns_u, projection, fields.dim())?;
        let t0 = Instant::now();
        let table = fields.weights_row_major(&data.xs);
        let weights = t0.elapsed().as_secs_f64();
        let mut fit = self.fit_models(&data, fields, &table)?;
        fit.timing.weights = weights;
        Ok(fit)
    }

    /// [`PolicyParams::fit`] with the weights of the training states already computed
    /// by [`ReceptiveFields::weights`] (for example once for both LWCPL and LWCCL on the
    /// same fields, as Table II does).
    ///
    /// # Errors
    /// As [`PolicyParams::fit`]; also a table that does not match the fields or the
    /// number of samples.
    pub fn fit_with_weights(
        &self,
        x: MatRef<'_, f64>,
        ns_u: MatRef<'_, f64>,
        projection: Projection<'_>,
        fields: &ReceptiveFields,
        table: &WeightTable,
    ) -> Result<PolicyFit> {
        let data = self.training_set(x, ns_u, projection, fields.dim())?;
        check_table(table, fields, x.nrows())?;
        self.fit_models(&data, fields, table)
    }

    pub(crate) fn fit_models(
        &self,
        data: &TrainingSet<'_>,
        fields: &ReceptiveFields,
        table: &WeightTable,
    ) -> Result<PolicyFit> {
        match self.model {
            PolicyModel::LocalLinear => self.fit_local_models(data, fields, table),
            PolicyModel::GlobalRbf => self.fit_global_model(data, fields, table),
        }
    }

    /// The jointly fitted RBF model (`crate::global`).
    fn fit_global_model(
        &self,
        data: &TrainingSet<'_>,
        fields: &ReceptiveFields,
        table: &WeightTable,
    ) -> Result<PolicyFit> {
        let q = data.q;
        let n = data.us.len() / q;
        let t0 = Instant::now();
        let targets = targets(&data.us, q, &data.projection, data.ccl_weighting);
        let features = Features::of(table, n);
        let mut system = GlobalSystem::zeros(fields.len(), q);
        system.add_samples(&features, &targets, 0..n);
        let t1 = Instant::now();
        let (w, condition) = system.solve(self.ridge)?;
        let t2 = Instant::now();
        let models = (0..fields.len())
            .map(|m| {
                let (idx, w) = table.model(m);
                let sums =
                    WeightSums { sum: w.iter().sum(), sum_squares: w.iter().map(|v| v * v).sum() };
                sums.report(idx.len(), condition)
            })
            .collect();
        let report = PolicyReport {
            method: data.method,
            model: PolicyModel::GlobalRbf,
            ridge: self.ridge,
            ccl_weighting: self.ccl_weighting,
            selection: None,
            models,
            pairs: table.pairs(),
        };
        let coefficients = as_local_coefficients(&w, q, fields.dim());
        let policy = Policy { fields: fields.clone(), actions: q, coefficients, report };
        let timing = PolicyTiming {
            weights: 0.0,
            normal_equations: (t1 - t0).as_secs_f64(),
            solves: (t2 - t1).as_secs_f64(),
        };
        Ok(PolicyFit { policy, timing })
    }

    /// Validates the inputs of a fit and copies them row-major.
    pub(crate) fn training_set<'a>(
        &self,
        x: MatRef<'_, f64>,
        ns_u: MatRef<'_, f64>,
        projection: Projection<'a>,
        state_dim: usize,
    ) -> Result<TrainingSet<'a>> {
        let (n, d, q) = (x.nrows(), x.ncols(), ns_u.ncols());
        if n == 0 {
            return Err(Error::EmptyData { what: "training samples" });
        }
        if q == 0 {
            return Err(Error::EmptyData { what: "action dimension" });
        }
        if ns_u.nrows() != n {
            return Err(Error::DimensionMismatch {
                what: "ns_u rows",
                expected: n,
                found: ns_u.nrows(),
            });
        }
        if d != state_dim {
            return Err(Error::DimensionMismatch {
                what: "states x columns",
                expected: state_dim,
                found: d,
            });
        }
        if !(self.ridge >= 0.0 && self.ridge.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "ridge",
                reason: format!("must be >= 0, got {}", self.ridge),
            });
        }
        let method = match projection {
            Projection::Cpl(projectors) => {
                let (rows, cols) = (projectors.rows(), projectors.cols());
                if rows != q || cols != q {
                    return Err(Error::ProjectorShape { sample: 0, expected: q, rows, cols });
                }
                if projectors.len() != n {
                    return Err(Error::DimensionMismatch {
                        what: "projectors (one per sample)",
                        expected: n,
                        found: projectors.len(),
                    });
                }
                check_finite("projectors", projectors.as_slice(), q * q)?;
                PolicyMethod::Cpl
            }
            Projection::Ccl => PolicyMethod::Ccl,
        };
        let xs = to_row_major("states x", x)?;
        let us = to_row_major("ns_u", ns_u)?;
        Ok(TrainingSet { xs, us, q, method, projection, ccl_weighting: self.ccl_weighting })
    }

    /// One weighted least-squares fit per receptive field.
    fn fit_local_models(
        &self,
        data: &TrainingSet<'_>,
        fields: &ReceptiveFields,
        table: &WeightTable,
    ) -> Result<PolicyFit> {
        let mut fits = fit_local_shared(&[(data, self)], fields, table)?;
        fits.pop().ok_or(Error::EmptyData { what: "fits" })
    }
}

/// One policy of [`fit_shared`]: the projection it is fitted through and its parameters.
#[derive(Debug, Clone)]
pub struct SharedFit<'a> {
    /// CPL (with its projectors) or CCL.
    pub projection: Projection<'a>,
    /// Ridge, model family, threads.
    pub params: PolicyParams,
}

/// Fits several policies to the same states and targets on the same fields and weights
/// (Table II fits LWCPL, LWCCL and LWCCL with the paper's ridge on one set of fields),
/// equal to [`PolicyParams::fit_with_weights`] for each of `fits` (same coefficients to
/// round-off, same reports), in the same order.
///
/// The local-linear fits share their work: every model's samples, weights and regressors
/// `phi phiᵀ` are gathered once, the normal equations of all distinct projections (CCL
/// once, each distinct projector stack once) come out of one matrix product, and fits
/// that differ only in the ridge share their normal equations and differ only in the
/// solve. Each fit's [`PolicyTiming::normal_equations`] is its equal share of the shared
/// assembly. Fits of other model families run one by one.
///
/// # Errors
/// As [`PolicyParams::fit_with_weights`], for any of the fits.
pub fn fit_shared(
    x: MatRef<'_, f64>,
    ns_u: MatRef<'_, f64>,
    fits: &[SharedFit<'_>],
    fields: &ReceptiveFields,
    table: &WeightTable,
) -> Result<Vec<PolicyFit>> {
    check_table(table, fields, x.nrows())?;
    let data: Vec<TrainingSet<'_>> = fits
        .iter()
        .map(|f| f.params.training_set(x, ns_u, f.projection, fields.dim()))
        .collect::<Result<_>>()?;
    let local: Vec<(&TrainingSet<'_>, &PolicyParams)> = fits
        .iter()
        .zip(&data)
        .filter(|(f, _)| f.params.model == PolicyModel::LocalLinear)
        .map(|(f, d)| (d, &f.params))
        .collect();
    let mut shared = fit_local_shared(&local, fields, table)?.into_iter();
    let mut out = Vec::with_capacity(fits.len());
    for (f, d) in fits.iter().zip(&data) {
        out.push(match f.params.model {
            PolicyModel::LocalLinear => {
                shared.next().ok_or(Error::EmptyData { what: "local fits" })?
            }
            PolicyModel::GlobalRbf => f.params.fit_models(d, fields, table)?,
        });
    }
    Ok(out)
}

/// Checks a weight table against the fields and the number of samples.
fn check_table(table: &WeightTable, fields: &ReceptiveFields, samples: usize) -> Result<()> {
    if table.models() != fields.len() {
        return Err(Error::DimensionMismatch {
            what: "weight table models",
            expected: fields.len(),
            found: table.models(),
        });
    }
    if table.max_weight().len() != samples {
        return Err(Error::DimensionMismatch {
            what: "weight table samples",
            expected: samples,
            found: table.max_weight().len(),
        });
    }
    Ok(())
}

/// Which target set a fit gives: CCL's targets depend on the data and the weighting only;
/// CPL's on its projector stack (the same stack, by address, gives the same targets).
fn target_key(data: &TrainingSet<'_>) -> (CclWeighting, Option<(usize, usize)>) {
    match data.projection {
        Projection::Ccl => (data.ccl_weighting, None),
        Projection::Cpl(p) => {
            (CclWeighting::Uniform, Some((p.as_slice().as_ptr() as usize, p.as_slice().len())))
        }
    }
}

/// One model's fits of [`fit_local_shared`]: coefficients and condition estimate per fit.
struct SharedModel {
    coefficients: Vec<Vec<f64>>,
    conditions: Vec<f64>,
    sums: WeightSums,
    samples: usize,
    seconds_assembly: f64,
    seconds_solve: Vec<f64>,
}

/// The local-linear fits `fits` (all on the same states and targets) on shared work: one
/// assembly per model for all their distinct target sets, one expansion per set, one
/// solve per fit.
fn fit_local_shared(
    fits: &[(&TrainingSet<'_>, &PolicyParams)],
    fields: &ReceptiveFields,
    table: &WeightTable,
) -> Result<Vec<PolicyFit>> {
    let Some(&(first, _)) = fits.first() else {
        return Ok(Vec::new());
    };
    let q = first.q;
    let mut keys: Vec<(CclWeighting, Option<(usize, usize)>)> = Vec::new();
    let mut sets: Vec<Targets> = Vec::new();
    let mut set_of = Vec::with_capacity(fits.len());
    for (data, _) in fits {
        let key = target_key(data);
        let j = match keys.iter().position(|k| *k == key) {
            Some(j) => j,
            None => {
                keys.push(key);
                sets.push(targets(&data.us, q, &data.projection, data.ccl_weighting));
                keys.len() - 1
            }
        };
        set_of.push(j);
    }
    let set_refs: Vec<&Targets> = sets.iter().collect();
    // Each sample appears in many local models: standardise it once.
    let zs = fields.standardise_rows(&first.xs);
    let problems = LocalProblems { fields, zs: &zs, targets: &sets[0], q };
    let p = fields.dim() + 1;
    let k = fields.len();
    let fit_one = |ws: &mut Workspace, m: usize| -> Result<SharedModel> {
        let (idx, w) = table.model(m);
        let t0 = Instant::now();
        ws.m.fill(0.0);
        ws.r.fill(0.0);
        let sums = problems.assemble_sets(&set_refs, ws, m, idx, w);
        let mut seconds_assembly = t0.elapsed().as_secs_f64();
        let mut coefficients = vec![vec![0.0; q * p]; fits.len()];
        let mut conditions = vec![0.0; fits.len()];
        let mut seconds_solve = vec![0.0; fits.len()];
        for j in 0..set_refs.len() {
            let t1 = Instant::now();
            problems.expand_set(ws, j);
            seconds_assembly += t1.elapsed().as_secs_f64();
            for (f, (_, params)) in fits.iter().enumerate().filter(|(f, _)| set_of[*f] == j) {
                let t2 = Instant::now();
                conditions[f] =
                    problems.solve_expanded(ws, m, params.ridge, &mut coefficients[f])?;
                seconds_solve[f] = t2.elapsed().as_secs_f64();
            }
        }
        Ok(SharedModel {
            coefficients,
            conditions,
            sums,
            samples: idx.len(),
            seconds_assembly,
            seconds_solve,
        })
    };
    let sets_n = set_refs.len();
    let results: Vec<Result<SharedModel>> = if fits.iter().any(|(_, params)| params.parallel) {
        (0..k).into_par_iter().map_init(|| Workspace::with_sets(q, p, sets_n), fit_one).collect()
    } else {
        let mut ws = Workspace::with_sets(q, p, sets_n);
        (0..k).map(|m| fit_one(&mut ws, m)).collect()
    };
    let mut coefficients: Vec<Vec<f64>> = vec![Vec::with_capacity(k * q * p); fits.len()];
    let mut models: Vec<Vec<ModelReport>> = vec![Vec::with_capacity(k); fits.len()];
    let mut timing = vec![PolicyTiming::default(); fits.len()];
    let share = 1.0 / fits.len() as f64;
    for r in results {
        let model = r?;
        for f in 0..fits.len() {
            coefficients[f].extend_from_slice(&model.coefficients[f]);
            models[f].push(model.sums.report(model.samples, model.conditions[f]));
            timing[f].normal_equations += share * model.seconds_assembly;
            timing[f].solves += model.seconds_solve[f];
        }
    }
    Ok(fits
        .iter()
        .zip(coefficients)
        .zip(models)
        .zip(timing)
        .map(|((((data, params), coefficients), models), timing)| {
            let report = PolicyReport {
                method: data.method,
                model: PolicyModel::LocalLinear,
                ridge: params.ridge,
                ccl_weighting: params.ccl_weighting,
                selection: None,
                models,
                pairs: table.pairs(),
            };
            let policy = Policy { fields: fields.clone(), actions: q, coefficients, report };
            PolicyFit { policy, timing }
        })
        .collect())
}

/// Weight sums of one model's samples.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct WeightSums {
    pub(crate) sum: f64,
    pub(crate) sum_squares: f64,
}

impl WeightSums {
    pub(crate) fn report(self, samples: usize, condition_estimate: f64) -> ModelReport {
        ModelReport {
            samples,
            weight_sum: self.sum,
            effective_samples: if self.sum_squares > 0.0 {
                self.sum * self.sum / self.sum_squares
            } else {
                0.0
            },
            condition_estimate,
        }
    }
}

impl LocalProblems<'_> {
    /// Adds the packed normal equations of model `m` over the samples `idx` (weights `w`)
    /// to `ws.m` and `ws.r`.
    pub(crate) fn assemble(
        &self,
        ws: &mut Workspace,
        m: usize,
        idx: &[u32],
        w: &[f64],
    ) -> WeightSums {
        self.assemble_sets(&[self.targets], ws, m, idx, w)
    }

    /// [`LocalProblems::assemble`] for several target sets at once (set `j` into its
    /// block of `ws`, which must have room for `sets.len()` sets): the samples, weights
    /// and `phi phiᵀ` are gathered once, and one matrix product sums every set.
    pub(crate) fn assemble_sets(
        &self,
        sets: &[&Targets],
        ws: &mut Workspace,
        m: usize,
        idx: &[u32],
        w: &[f64],
    ) -> WeightSums {
        let LocalProblems { fields, zs, q, .. } = *self;
        let d = fields.dim();
        let p = d + 1;
        let pg = q * (q + 1) / 2;
        let (ng, nh) = (sets.len() * pg, sets.len() * q);
        let centre = &fields.centres[m * d..(m + 1) * d];
        let inv_h = 1.0 / fields.width;
        let mut sums = WeightSums::default();
        for (ci, wc) in idx.chunks(CHUNK).zip(w.chunks(CHUNK)) {
            let rows = ci.len();
            for (row, (&s, &wt)) in ci.iter().zip(wc).enumerate() {
                let s = s as usize;
                sums.sum += wt;
                sums.sum_squares += wt * wt;
                let phi = ws.phit.col_as_slice_mut(row);
                for ((f, z), c) in phi.iter_mut().zip(&zs[s * d..(s + 1) * d]).zip(centre) {
                    *f = (z - c) * inv_h;
                }
                phi[d] = 1.0;
                let phi = ws.phit.col_as_slice(row);
                // Packed upper triangle, row by row: the order of `packed(i, j, p)`.
                let kcol = ws.kt.col_as_slice_mut(row);
                let mut at = 0;
                for i in 0..p {
                    let fi = phi[i];
                    for (kv, fj) in kcol[at..at + p - i].iter_mut().zip(&phi[i..]) {
                        *kv = fi * fj;
                    }
                    at += p - i;
                }
                let ycol = ws.yt.col_as_slice_mut(row);
                let hcol = ws.ht.col_as_slice_mut(row);
                for (j, tg) in sets.iter().enumerate() {
                    let g = &tg.gram[s * pg..(s + 1) * pg];
                    for (y, gv) in ycol[j * pg..(j + 1) * pg].iter_mut().zip(g) {
                        *y = wt * gv;
                    }
                    let h = &tg.rhs[s * q..(s + 1) * q];
                    for (hv, hs) in hcol[j * q..(j + 1) * q].iter_mut().zip(h) {
                        *hv = wt * hs;
                    }
                }
            }
            matmul(
                ws.m.as_mut().subrows_mut(0, ng),
                Accum::Add,
                ws.yt.as_ref().subrows(0, ng).subcols(0, rows),
                ws.kt.as_ref().subcols(0, rows).transpose(),
                1.0,
                Par::Seq,
            );
            matmul(
                ws.r.as_mut().subrows_mut(0, nh),
                Accum::Add,
                ws.ht.as_ref().subrows(0, nh).subcols(0, rows),
                ws.phit.as_ref().subcols(0, rows).transpose(),
                1.0,
                Par::Seq,
            );
        }
        sums
    }

    /// Expands the packed sums `ws.m`, `ws.r` into the full normal equations.
    pub(crate) fn expand(&self, ws: &mut Workspace) {
        self.expand_set(ws, 0);
    }

    /// Expands the packed sums of target set `j` of the workspace into the normal
    /// equations, column by column of the (column-major) normal matrix. Only the lower
    /// triangle is written: the Cholesky factorisation reads nothing else.
    pub(crate) fn expand_set(&self, ws: &mut Workspace, j: usize) {
        let q = self.q;
        let p = self.fields.dim() + 1;
        let pg = q * (q + 1) / 2;
        let Workspace { m, r, normal, rhs, .. } = ws;
        for b in 0..q {
            for jj in 0..p {
                let c = b * p + jj;
                let col = normal.col_as_slice_mut(c);
                for i in 0..p {
                    let packed_col = &m.col_as_slice(packed(i, jj, p))[j * pg..(j + 1) * pg];
                    // Rows a p + i >= c.
                    for a in (b + usize::from(i < jj))..q {
                        col[a * p + i] = packed_col[packed(a, b, q)];
                    }
                }
            }
        }
        let rhs = rhs.col_as_slice_mut(0);
        for i in 0..p {
            let rc = &r.col_as_slice(i)[j * q..(j + 1) * q];
            for a in 0..q {
                rhs[a * p + i] = rc[a];
            }
        }
    }

    /// Solves the normal equations [`LocalProblems::expand`] left in the workspace with
    /// the relative `ridge` (several ridges share one expansion), writing `B_m`
    /// (row-major `q x (n+1)`) into `out`. Returns the condition estimate
    /// `(max L_ii / min L_ii)^2`, infinite for a model without information (which
    /// predicts zero).
    pub(crate) fn solve_expanded(
        &self,
        ws: &mut Workspace,
        m: usize,
        ridge: f64,
        out: &mut [f64],
    ) -> Result<f64> {
        let dim = self.q * (self.fields.dim() + 1);
        ws.a.copy_from(&ws.normal);
        ws.b.copy_from(&ws.rhs);
        let trace: f64 = (0..dim).map(|i| ws.a[(i, i)]).sum();
        if !(trace > 0.0) {
            // No information: the model predicts zero (ridge-only solution).
            out.fill(0.0);
            return Ok(f64::INFINITY);
        }
        let lambda = ridge * trace / dim as f64;
        for i in 0..dim {
            ws.a[(i, i)] += lambda;
        }
        let stack = MemStack::new(&mut ws.mem);
        match cholesky_in_place(
            ws.a.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        ) {
            Ok(_) => {}
            Err(LltError::NonPositivePivot { index }) => {
                return Err(Error::NotPositiveDefinite { model: m, pivot: index });
            }
        }
        let stack = MemStack::new(&mut ws.mem);
        solve_in_place(ws.a.as_ref(), ws.b.as_mut(), Par::Seq, stack);
        let (mut lmax, mut lmin) = (0.0f64, f64::INFINITY);
        for i in 0..dim {
            lmax = lmax.max(ws.a[(i, i)]);
            lmin = lmin.min(ws.a[(i, i)]);
        }
        for (i, o) in out.iter_mut().enumerate() {
            *o = ws.b[(i, 0)];
        }
        Ok((lmax / lmin).powi(2))
    }
}

/// Largest state dimension standardised into a stack buffer by [`Policy::predict_into`].
const STACK_DIM: usize = 64;

/// Format version of serialised policies (3: the shared container header with CRC-32, and
/// no wall-clock times in the report; 4: the model family and the selection report; 5: the
/// selection rule and the scores' standard errors; 6: CCL's sample weighting).
pub const FORMAT_VERSION: u32 = 6;

/// The framing of policy files in the shared container layout of `nullspace-data`.
const KIND: Kind = Kind { name: "nullspace policy", magic: *b"NSPOLICY", version: FORMAT_VERSION };

impl Policy {
    /// State dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.fields.dim()
    }
    /// Action dimension `q`.
    pub fn action_dim(&self) -> usize {
        self.actions
    }
    /// Number of local models `K`.
    pub fn models(&self) -> usize {
        self.fields.len()
    }
    /// The receptive fields.
    pub fn fields(&self) -> &ReceptiveFields {
        &self.fields
    }
    /// Fit diagnostics: per-model sample counts, effective weights, conditioning, timings.
    pub fn report(&self) -> &PolicyReport {
        &self.report
    }
    /// Records how the parameters were chosen (by [`crate::SelectionParams::fit`]).
    pub(crate) fn set_selection(&mut self, selection: SelectionReport) {
        self.report.selection = Some(selection);
    }
    /// `B_m` (`q x (n+1)` row-major), acting on `phi_m(x) = [(z - c_m)/h; 1]`.
    pub fn coefficients(&self, m: usize) -> &[f64] {
        let s = self.actions * (self.fields.dim() + 1);
        &self.coefficients[m * s..(m + 1) * s]
    }

    /// `pî(x)` (eq. 19) for one state, written into `out` (length `q`); no allocation for
    /// states of up to 64 dimensions.
    ///
    /// # Errors
    /// Wrong lengths, non-finite state.
    pub fn predict_into(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        let d = self.fields.dim();
        let q = self.actions;
        if x.len() != d {
            return Err(Error::DimensionMismatch {
                what: "state length",
                expected: d,
                found: x.len(),
            });
        }
        if out.len() != q {
            return Err(Error::DimensionMismatch {
                what: "output length",
                expected: q,
                found: out.len(),
            });
        }
        check_finite("state", x, d)?;
        out.iter_mut().for_each(|o| *o = 0.0);
        let f = &self.fields;
        let inv2 = -0.5 / (f.width * f.width);
        let mut wsum = 0.0;
        let mut zbuf = [0.0f64; STACK_DIM];
        let mut heap;
        let z: &mut [f64] = if d <= STACK_DIM {
            &mut zbuf[..d]
        } else {
            // Only for states wider than STACK_DIM: the one allocation of this function.
            heap = vec![0.0; d];
            &mut heap
        };
        f.standardise_into(x, z);
        let z = &*z;
        f.scan(z, f.radius2(), |m, v| {
            let w = (inv2 * v).exp();
            wsum += w;
            self.accumulate(m, z, w, out);
        });
        if wsum == 0.0 {
            // Far from every centre: weights relative to the nearest model, so that the
            // ratio of eq. 19 stays finite. The first scan skipped the blocks beyond its
            // radius, so its minimum is not the nearest model's distance.
            let dmin = f.scan(z, f64::INFINITY, |_, _| {});
            f.scan(z, f64::INFINITY, |m, v| {
                let w = (inv2 * (v - dmin)).exp();
                if w >= 1e-300 {
                    wsum += w;
                    self.accumulate(m, z, w, out);
                }
            });
        }
        out.iter_mut().for_each(|o| *o /= wsum);
        if !(wsum > 0.0) || !out.iter().all(|o| o.is_finite()) {
            // The state's distance to every centre overflows (a state astronomically far
            // from the training data): eq. 19 has no finite value.
            out.iter_mut().for_each(|o| *o = 0.0);
            return Err(Error::StateTooFar { row: 0 });
        }
        Ok(())
    }

    #[inline]
    fn accumulate(&self, m: usize, z: &[f64], w: f64, out: &mut [f64]) {
        let d = self.fields.dim();
        let p = d + 1;
        let c = &self.fields.centres[m * d..(m + 1) * d];
        let inv_h = 1.0 / self.fields.width;
        let b = self.coefficients(m);
        for (a, o) in out.iter_mut().enumerate() {
            let row = &b[a * p..(a + 1) * p];
            let mut s = row[d];
            for j in 0..d {
                s += row[j] * (z[j] - c[j]) * inv_h;
            }
            *o += w * s;
        }
    }

    /// `pî` at every row of `x` (`N x n`), as an `N x q` matrix: [`Policy::predict_into`]
    /// row by row, with the same values bit for bit and the same first error.
    ///
    /// The distance scan runs over all rows at once (tiles of consecutive states share
    /// their list of reachable centre blocks); it emits each
    /// row's models in the order of the one-state scan, so the sums are the same.
    pub fn predict(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let d = self.fields.dim();
        let q = self.actions;
        if x.ncols() != d {
            return Err(Error::DimensionMismatch {
                what: "states x columns",
                expected: d,
                found: x.ncols(),
            });
        }
        // The rows before the first non-finite entry are predicted first: an error of one
        // of them comes before the non-finite one, as row by row.
        let mut raw = Vec::with_capacity(x.nrows() * d);
        let mut non_finite = None;
        'rows: for i in 0..x.nrows() {
            for j in 0..d {
                if !x[(i, j)].is_finite() {
                    non_finite = Some(Error::NonFinite { what: "state", row: i, col: j });
                    break 'rows;
                }
            }
            raw.extend((0..d).map(|j| x[(i, j)]));
        }
        let rows = raw.len() / d;
        let zs = self.fields.standardise_rows(&raw);
        let inv2 = -0.5 / (self.fields.width * self.fields.width);
        let mut sums = vec![0.0; rows * q];
        let mut wsum = vec![0.0; rows];
        self.fields.scan_many(&zs, self.fields.radius2(), |i, m, v| {
            let w = (inv2 * v).exp();
            wsum[i] += w;
            self.accumulate(m, &zs[i * d..(i + 1) * d], w, &mut sums[i * q..(i + 1) * q]);
        });
        let mut out = Mat::zeros(x.nrows(), q);
        for i in 0..rows {
            let row = &mut sums[i * q..(i + 1) * q];
            if wsum[i] == 0.0 {
                // No model within the cut-off: the fallback of the one-state prediction.
                self.predict_into(&raw[i * d..(i + 1) * d], row).map_err(|e| match e {
                    Error::StateTooFar { .. } => Error::StateTooFar { row: i },
                    e => e,
                })?;
            } else {
                row.iter_mut().for_each(|o| *o /= wsum[i]);
                if !row.iter().all(|o| o.is_finite()) {
                    return Err(Error::StateTooFar { row: i });
                }
            }
            for (a, v) in row.iter().enumerate() {
                out[(i, a)] = *v;
            }
        }
        match non_finite {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }

    /// Serialises the policy: the container header (magic, format version, CRC-32,
    /// payload length), then the bincode 2 payload.
    ///
    /// # Errors
    /// [`Error::Encode`].
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut out = KIND.begin(8 * self.coefficients.len() + 1024);
        bincode::serde::encode_into_std_write(self, &mut out, bincode::config::standard())
            .map_err(|e| Error::Encode { reason: e.to_string() })?;
        Ok(KIND.seal(out))
    }

    /// Reads a policy written by [`Policy::to_bytes`], checking every header field and
    /// the consistency of the decoded model.
    ///
    /// # Errors
    /// [`Error::File`] for a file of another kind or version, truncated or corrupt
    /// (checksum), [`Error::Corrupt`] for a payload that does not decode to a policy.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let payload = KIND.open(bytes)?;
        let (policy, used): (Policy, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| Error::Corrupt { reason: e.to_string() })?;
        if used != payload.len() {
            return Err(Error::Corrupt { reason: "payload longer than the policy".into() });
        }
        // decoding has already checked the policy (`TryFrom<StoredPolicy>`)
        Ok(policy)
    }

    /// Checks a decoded policy; its fields were checked as they were decoded.
    fn validate(&self) -> std::result::Result<(), String> {
        let k = self.fields.len();
        if self.actions == 0 {
            return Err("zero action dimension".into());
        }
        let expected = k
            .checked_mul(self.actions)
            .and_then(|v| v.checked_mul(self.fields.dim() + 1))
            .ok_or("coefficient array size overflows")?;
        if self.coefficients.len() != expected {
            return Err("coefficient array has the wrong length".into());
        }
        if self.report.models.len() != k {
            return Err("report has the wrong number of models".into());
        }
        if !self.coefficients.iter().all(|c| c.is_finite()) {
            return Err("non-finite coefficients".into());
        }
        Ok(())
    }

    /// Writes the policy to `path` atomically (a synced temporary file renamed over it,
    /// then the folder synced): the old file or the new one, never a part.
    ///
    /// # Errors
    /// [`Error::Encode`], or [`Error::File`] naming the path.
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(nullspace_data::write_bytes_atomic(path, &self.to_bytes()?)?)
    }

    /// Reads a policy from `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::from_bytes(&bytes)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::fields::{Allocation, FieldParams};

    fn small() -> Policy {
        let x = Mat::from_fn(60, 2, |i, j| ((i * (j + 3)) as f64 * 0.37).sin());
        let u = Mat::from_fn(60, 2, |i, j| ((i + j) as f64 * 0.1).cos());
        let p = FieldParams { allocation: Allocation::Fixed { models: 4 }, ..Default::default() };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        PolicyParams::default()
            .fit(x.as_ref(), u.as_ref(), Projection::Ccl, &f)
            .map(|f| f.policy)
            .unwrap()
    }

    /// CCL's `SquaredNorm` weights are relative to the largest sample: targets whose
    /// squares are finite give finite weighted sums however large they are, and scaling
    /// every target scales the fitted policy by the same factor (the ridge is relative).
    #[test]
    fn ccl_weights_are_relative_so_large_targets_neither_overflow_nor_change_the_fit() {
        let x = Mat::from_fn(80, 2, |i, j| ((i * (j + 3)) as f64 * 0.37).sin());
        let u = Mat::from_fn(80, 2, |i, j| ((i + 3 * j) as f64 * 0.1).cos());
        let big = Mat::from_fn(80, 2, |i, j| 1e120 * u[(i, j)]);
        let p = FieldParams { allocation: Allocation::Fixed { models: 4 }, ..Default::default() };
        let f = ReceptiveFields::allocate(x.as_ref(), &p).unwrap();
        for model in [PolicyModel::LocalLinear, PolicyModel::GlobalRbf] {
            let params = PolicyParams {
                ridge: 1e-3,
                model,
                ccl_weighting: CclWeighting::SquaredNorm,
                ..Default::default()
            };
            let fit = |u: &Mat<f64>| {
                params.fit(x.as_ref(), u.as_ref(), Projection::Ccl, &f).unwrap().policy
            };
            let (small, large) = (fit(&u), fit(&big));
            assert_eq!(large.report().ccl_weighting, CclWeighting::SquaredNorm);
            let (a, b) = (small.predict(x.as_ref()).unwrap(), large.predict(x.as_ref()).unwrap());
            for i in 0..80 {
                for j in 0..2 {
                    let (a, b) = (1e120 * a[(i, j)], b[(i, j)]);
                    assert!(b.is_finite() && (a - b).abs() <= 1e-9 * (1e120 + a.abs()), "{a} {b}");
                }
            }
        }
        let data = PolicyParams::default()
            .training_set(big.as_ref(), big.as_ref(), Projection::Ccl, 2)
            .unwrap();
        let w = CclWeighting::SquaredNorm.weights(&data.us, 2, &data.projection);
        assert!(w.iter().all(|w| (0.0..=1.0).contains(w)) && w.contains(&1.0));
        assert!(CclWeighting::Uniform
            .weights(&data.us, 2, &data.projection)
            .iter()
            .all(|w| *w == 1.0));
    }

    /// Payloads that pass the checksum (to_bytes computes it) but describe an impossible
    /// policy are `Corrupt`, never a panic later.
    #[test]
    fn inconsistent_payloads_with_valid_checksums_are_corrupt() {
        let good = small();
        assert_eq!(Policy::from_bytes(&good.to_bytes().unwrap()).unwrap(), good);
        let mut cases: Vec<Policy> = Vec::new();
        let mut p = good.clone();
        p.fields.dim = 0;
        cases.push(p);
        let mut p = good.clone();
        p.actions = 0;
        cases.push(p);
        let mut p = good.clone();
        p.actions = usize::MAX / 2;
        cases.push(p);
        let mut p = good.clone();
        p.coefficients.pop();
        cases.push(p);
        let mut p = good.clone();
        p.fields.width = 1e-170;
        cases.push(p);
        let mut p = good.clone();
        p.fields.centres[0] = f64::NAN;
        cases.push(p);
        for (i, bad) in cases.iter().enumerate() {
            let bytes = bad.to_bytes().unwrap();
            assert!(matches!(Policy::from_bytes(&bytes), Err(Error::Corrupt { .. })), "case {i}");
        }
    }

    /// The shared fits equal one fit each, bit for bit: CPL and two CCL ridges (the CCL
    /// fits share their normal equations), a second CPL stack, and a global model.
    #[test]
    fn shared_fits_equal_separate_fits_bit_for_bit() {
        let (n, q) = (400, 3);
        let x = Mat::from_fn(n, 2, |i, j| ((i * (j + 3)) as f64 * 0.37).sin());
        let u = Mat::from_fn(n, q, |i, j| ((i + 2 * j) as f64 * 0.1).cos());
        let stack = |phase: f64| -> Vec<f64> {
            // A rank-2 orthogonal projector per sample: I - v vᵀ with a unit v.
            (0..n)
                .flat_map(|i| {
                    let t = i as f64 * 0.05 + phase;
                    let v = [t.cos() * 0.6, t.sin() * 0.6, 0.8];
                    (0..q * q).map(move |k| {
                        let (a, b) = (k / q, k % q);
                        f64::from(u8::from(a == b)) - v[a] * v[b]
                    })
                })
                .collect()
        };
        let (s1, s2) = (stack(0.0), stack(1.0));
        let p1 = Projection::Cpl(StackRef::new(&s1, n, q, q).unwrap());
        let p2 = Projection::Cpl(StackRef::new(&s2, n, q, q).unwrap());
        let fp = FieldParams { allocation: Allocation::Fixed { models: 9 }, ..Default::default() };
        let f = ReceptiveFields::allocate(x.as_ref(), &fp).unwrap();
        let table = f.weights(x.as_ref()).unwrap();
        let local = |ridge| PolicyParams { ridge, ..Default::default() };
        let fits = [
            SharedFit { projection: p1, params: local(0.1) },
            SharedFit { projection: Projection::Ccl, params: local(1.0) },
            SharedFit { projection: Projection::Ccl, params: local(1e-6) },
            SharedFit { projection: p2, params: local(0.3) },
            SharedFit {
                projection: p1,
                params: PolicyParams { model: PolicyModel::GlobalRbf, ..local(0.1) },
            },
            SharedFit { projection: p1, params: local(0.01) },
        ];
        let shared = fit_shared(x.as_ref(), u.as_ref(), &fits, &f, &table).unwrap();
        assert_eq!(shared.len(), fits.len());
        for (got, fit) in shared.iter().zip(&fits) {
            let want = fit
                .params
                .fit_with_weights(x.as_ref(), u.as_ref(), fit.projection, &f, &table)
                .unwrap();
            assert_eq!(got.policy, want.policy);
            let bits = |p: &Policy| p.coefficients.iter().map(|c| c.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got.policy), bits(&want.policy));
        }
        // A table of other fields is refused.
        let other = ReceptiveFields::allocate(
            x.as_ref(),
            &FieldParams { allocation: Allocation::Fixed { models: 5 }, ..Default::default() },
        )
        .unwrap();
        assert!(matches!(
            fit_shared(x.as_ref(), u.as_ref(), &fits, &other, &table),
            Err(Error::DimensionMismatch { what: "weight table models", .. })
        ));
    }

    /// `expand_set` writes only the lower triangle: the solve must not read the upper
    /// one (NaN there changes nothing), and it equals the solve of the full symmetric
    /// matrix.
    #[test]
    fn the_solve_reads_only_the_lower_triangle() {
        let x = Mat::from_fn(300, 2, |i, j| ((i * (j + 3)) as f64 * 0.37).sin());
        let u = Mat::from_fn(300, 3, |i, j| ((i + 2 * j) as f64 * 0.1).cos());
        let fp = FieldParams { allocation: Allocation::Fixed { models: 4 }, ..Default::default() };
        let f = ReceptiveFields::allocate(x.as_ref(), &fp).unwrap();
        let table = f.weights(x.as_ref()).unwrap();
        let data = PolicyParams::default()
            .training_set(x.as_ref(), u.as_ref(), Projection::Ccl, 2)
            .unwrap();
        let tg = targets(&data.us, 3, &data.projection, data.ccl_weighting);
        let zs = f.standardise_rows(&data.xs);
        let problems = LocalProblems { fields: &f, zs: &zs, targets: &tg, q: 3 };
        let mut ws = Workspace::new(3, 3);
        let (idx, w) = table.model(1);
        problems.assemble(&mut ws, 1, idx, w);
        problems.expand(&mut ws);
        let dim = ws.normal.nrows();
        let mut full = ws.normal.clone();
        for c in 0..dim {
            for r in 0..c {
                full[(r, c)] = full[(c, r)];
                ws.normal[(r, c)] = f64::NAN;
            }
        }
        let mut lower_only = vec![0.0; dim];
        problems.solve_expanded(&mut ws, 1, 0.1, &mut lower_only).unwrap();
        ws.normal.copy_from(&full);
        let mut symmetric = vec![0.0; dim];
        problems.solve_expanded(&mut ws, 1, 0.1, &mut symmetric).unwrap();
        assert!(lower_only.iter().all(|v| v.is_finite()));
        let bits = |v: &[f64]| v.iter().map(|c| c.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&lower_only), bits(&symmetric));
    }

    /// `predict` (one scan over all rows) equals `predict_into` row by row bit for bit,
    /// with rows far from every centre (the fallback) among them, and reports the first
    /// failing row as row by row does.
    #[test]
    fn predicting_many_rows_equals_one_row_at_a_time() {
        let p = small();
        let x = Mat::from_fn(90, 2, |i, j| match i {
            17 => 40.0 * (j as f64 + 1.0),
            _ => ((i * (j + 5)) as f64 * 0.29).cos() * 1.3,
        });
        let all = p.predict(x.as_ref()).unwrap();
        let mut out = [0.0; 2];
        for i in 0..90 {
            p.predict_into(&[x[(i, 0)], x[(i, 1)]], &mut out).unwrap();
            for a in 0..2 {
                assert_eq!(all[(i, a)].to_bits(), out[a].to_bits(), "row {i}");
            }
        }
        let mut bad = x.clone();
        bad[(30, 1)] = f64::NAN;
        bad[(50, 0)] = 1e300;
        assert!(matches!(
            p.predict(bad.as_ref()),
            Err(Error::NonFinite { what: "state", row: 30, col: 1 })
        ));
        bad[(20, 0)] = -1e300;
        assert!(matches!(p.predict(bad.as_ref()), Err(Error::StateTooFar { row: 20 })));
    }

    #[test]
    fn a_state_whose_distance_overflows_is_an_error_not_nan() {
        let p = small();
        let mut out = [0.0; 2];
        assert!(matches!(
            p.predict_into(&[1e300, -1e300], &mut out),
            Err(Error::StateTooFar { row: 0 })
        ));
        // Far but representable: the fallback to the nearest model gives a finite value.
        p.predict_into(&[1e3, -1e3], &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
