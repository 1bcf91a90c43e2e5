//! The crate's one error type.

/// Everything that can go wrong when checking parameters or separating a data set.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter was out of its range.
    #[error("parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// The field of [`SeparationParams`](crate::SeparationParams).
        name: &'static str,
        /// Its value, printed.
        value: String,
        /// What it must be.
        reason: &'static str,
    },
    /// An input had the wrong number of rows or columns.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// Which input and which dimension.
        what: &'static str,
        /// The size that the other inputs imply.
        expected: usize,
        /// The size that was passed.
        found: usize,
    },
    /// A value was NaN or infinite.
    #[error("{what}: non-finite value at row {row}, column {col}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Row (sample) of the first bad value.
        row: usize,
        /// Column of the first bad value.
        col: usize,
    },
    /// The method needs an array the data set does not have.
    #[error("the {method} separation needs the array {array}")]
    MissingArray {
        /// The method.
        method: &'static str,
        /// The array's name in the data file.
        array: &'static str,
    },
    /// A group had too few samples for the model asked.
    #[error("group {group}: {samples} samples, the {what} needs at least {needed}")]
    TooFewSamples {
        /// The constraint set.
        group: i64,
        /// Its samples.
        samples: usize,
        /// What needs them.
        what: &'static str,
        /// How many it needs.
        needed: usize,
    },
    /// More constraint rows were asked than the Jacobians reach.
    #[error("group {group}: {rows} constraint rows asked, the Jacobians reach only {reachable} task directions")]
    TooManyRows {
        /// The constraint set.
        group: i64,
        /// Rows asked.
        rows: usize,
        /// Rank of `sum_n J_n J_n^T`.
        reachable: usize,
    },
    /// A dense factorisation failed (a non-finite intermediate).
    #[error("group {group}: {what} failed")]
    Factorisation {
        /// The constraint set.
        group: i64,
        /// Which factorisation.
        what: &'static str,
    },
    /// k-means on the states failed.
    #[error("k-means of the RBF centres: {0}")]
    KMeans(#[from] nullspace_policy::Error),
    /// A learned constraint was refused.
    #[error("learned constraint: {0}")]
    Constraint(#[from] nullspace_constraints::Error),
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
