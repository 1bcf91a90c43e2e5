//! The error type of the crate.

/// Everything that can go wrong when building a problem, validating parameters, fitting
/// or applying a constraint model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An input has the wrong size.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// Which input (and which of its dimensions).
        what: &'static str,
        /// The size the call needs.
        expected: usize,
        /// The size it was given.
        found: usize,
    },
    /// An input holds NaN or an infinity.
    #[error("{what}: non-finite value at sample {sample}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Index of the offending sample (or row).
        sample: usize,
    },
    /// The number of constraint rows `s` must satisfy `1 <= s < t`.
    #[error("constraint rows s = {rows} must satisfy 1 <= s < t = {t}")]
    InvalidRows {
        /// Requested rows `s`.
        rows: usize,
        /// Dimension `t` of the task space.
        t: usize,
    },
    /// Every action maps to `v = J u = 0`: the data say nothing about the constraint.
    #[error("all {samples} actions give v = J u = 0: nothing to learn from")]
    AllZeroActions {
        /// Number of samples seen.
        samples: usize,
    },
    /// The inputs are finite but a sum of their squares is not (values around 1e154
    /// and above): `M` or `G` overflowed f64.
    #[error(
        "{what}: values too large (overflow): the sum exceeds the largest f64; rescale the data"
    )]
    Overflow {
        /// Which accumulated matrix.
        what: &'static str,
    },
    /// Fewer samples than needed to pin down the constraint subspace.
    #[error("too few samples: {found}, need at least {needed}")]
    TooFewSamples {
        /// Minimum number of samples.
        needed: usize,
        /// Samples given.
        found: usize,
    },
    /// A fitting parameter is out of range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// Field name in [`crate::ConstraintParams`].
        name: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The method needs the individual samples `v_n`, but the problem kept only `M`.
    #[error("method {method} needs the samples v_n: build the problem with Problem::with_samples")]
    SamplesRequired {
        /// The method that was requested.
        method: &'static str,
    },
    /// Two partial problems with different dimensions or storage were merged.
    #[error("cannot merge problems: {reason}")]
    IncompatibleMerge {
        /// What differs.
        reason: &'static str,
    },
    /// The rows of a given `Lambda` are not orthonormal (eq. 10).
    #[error("the rows of lambda are not orthonormal: max |Lambda Lambda^T - I| = {deviation:.1e} (at most {tolerance:.0e} allowed)")]
    NotOrthonormal {
        /// `max |Lambda Lambda^T - I|`.
        deviation: f64,
        /// [`crate::ORTHONORMAL_TOLERANCE`].
        tolerance: f64,
    },
    /// A sample belongs to a constraint set with no learned model.
    #[error("sample {sample}: constraint set (group) {group} has no constraint model")]
    UnknownGroup {
        /// The group id.
        group: i64,
        /// The first sample of that group.
        sample: usize,
    },
    /// A constraint file is malformed or of an unknown version.
    #[error("constraint file: {reason}")]
    BadFile {
        /// What is wrong.
        reason: String,
    },
    /// A metric could not be computed on the given ground truth.
    #[error(transparent)]
    Metric(#[from] nullspace_eval::Error),
    /// Arrays could not be viewed as the stacks they should be.
    #[error(transparent)]
    Data(#[from] nullspace_data::Error),
    /// A dense decomposition did not converge.
    #[error("{what} failed to converge")]
    Decomposition {
        /// Which decomposition.
        what: &'static str,
    },
}

/// Result alias of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
