//! The crate's one error type.

/// Everything that can go wrong when allocating receptive fields, fitting a policy,
/// predicting with it or reading it back from bytes.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An input had the wrong number of rows or columns (or a slice the wrong length).
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// Which input and which dimension.
        what: &'static str,
        /// The size that the other inputs imply.
        expected: usize,
        /// The size that was passed.
        found: usize,
    },
    /// A projector did not have the shape `q x q`.
    #[error("projector of sample {sample}: expected {expected}x{expected}, found {rows}x{cols}")]
    ProjectorShape {
        /// Index of the offending sample.
        sample: usize,
        /// The action dimension `q`.
        expected: usize,
        /// Rows passed.
        rows: usize,
        /// Columns passed.
        cols: usize,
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
    /// There were no samples, or zero-dimensional states or actions.
    #[error("empty data: {what}")]
    EmptyData {
        /// Which input was empty.
        what: &'static str,
    },
    /// More clusters or local models were asked for than there are samples.
    #[error("{models} local models requested for only {samples} samples")]
    TooManyModels {
        /// Models requested.
        models: usize,
        /// Samples available.
        samples: usize,
    },
    /// A parameter was outside its valid range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter's field name.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A local model's normal equations were not positive definite even with the ridge
    /// (only possible with `ridge = 0`).
    #[error("local model {model}: normal equations not positive definite (pivot {pivot})")]
    NotPositiveDefinite {
        /// Index of the local model.
        model: usize,
        /// The failing Cholesky pivot.
        pivot: usize,
    },
    /// Cross-validation could fit none of its candidates.
    #[error("none of the {candidates} cross-validation candidates could be fitted (singular systems without a ridge, or local fields too narrow for their models)")]
    NoValidCandidate {
        /// Candidates tried.
        candidates: usize,
    },
    /// A policy file of another kind or version, truncated, corrupt, or unwritable.
    #[error(transparent)]
    File(#[from] nullspace_data::Error),
    /// A policy file whose payload passed its checksum but is not a consistent policy.
    #[error("corrupt policy file: {reason}")]
    Corrupt {
        /// What is inconsistent.
        reason: String,
    },
    /// A finite state so far from every receptive field (in units of the training spread)
    /// that its squared distances, and so eq. 19, overflow f64.
    #[error("state {row}: values too large (overflow): so far from every receptive field that eq. 19 has no finite value")]
    StateTooFar {
        /// Index of the state (0 for a single state).
        row: usize,
    },
    /// Encoding the policy failed.
    #[error("encoding the policy: {reason}")]
    Encode {
        /// The encoder's message.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks that every entry of a row-major `rows x cols` slice is finite.
pub(crate) fn check_finite(what: &'static str, data: &[f64], cols: usize) -> Result<()> {
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        let cols = cols.max(1);
        return Err(Error::NonFinite { what, row: i / cols, col: i % cols });
    }
    Ok(())
}

/// Copies a faer view into a row-major vector, checking finiteness.
pub(crate) fn to_row_major(what: &'static str, m: faer::MatRef<'_, f64>) -> Result<Vec<f64>> {
    let (r, c) = (m.nrows(), m.ncols());
    let mut out = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFinite { what, row: i, col: j });
            }
            out.push(v);
        }
    }
    Ok(out)
}
