//! Refusing values too large for f64 arithmetic: finite entries whose squares overflow.
//!
//! Every learner and metric forms sums of squares of the data (`M = sum v v^T` with
//! `v = J u`, `G = sum J J^T`, the standardisation of `x`, the normal equations of the
//! local models, the variances that normalise the errors). With entries around 1e154 and
//! above those sums become `inf`, and the failure surfaces far away as a misleading "all
//! actions give v = J u = 0", "non-finite value" or a metric of inf, NaN or 0. Checking
//! the arrays a command uses up front names the array and says what is wrong.

use anyhow::bail;

/// The sum of squares of an array and its largest `|value|`, gathered block by block
/// (for data read in blocks); [`check_squares`] is one block.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Squares {
    sum: f64,
    /// Flat index and magnitude of the first largest `|value|`.
    largest: (usize, f64),
    seen: usize,
}

impl Squares {
    /// Adds the next `values` of the array.
    pub(crate) fn add(&mut self, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            self.sum += v * v;
            if v.abs() > self.largest.1 {
                self.largest = (self.seen + i, v.abs());
            }
        }
        self.seen += values.len();
    }

    /// The largest `|value|` so far (0 when empty).
    pub(crate) fn largest(&self) -> f64 {
        self.largest.1
    }

    /// Refuses the array `name` (one sample per `per_sample` entries) when the sum of the
    /// squares of its entries overflows f64.
    pub(crate) fn check(&self, name: &str, per_sample: usize) -> anyhow::Result<()> {
        if self.sum.is_finite() {
            return Ok(());
        }
        let (index, value) = self.largest;
        bail!(
            "`{name}`: values too large (overflow): the sum of their squares exceeds the largest \
             f64 (about 1.8e308); the largest |{name}| is {value:.3e}, at sample {}; rescale the data",
            index / per_sample.max(1)
        )
    }
}

/// The position and magnitude of the largest `|value|` (`(0, 0.0)` when empty).
pub(crate) fn largest(values: &[f64]) -> (usize, f64) {
    let mut s = Squares::default();
    s.add(values);
    s.largest
}

/// Refuses the array `name` (one sample per `per_sample` entries) when the sum of the
/// squares of its entries overflows f64.
pub(crate) fn check_squares(name: &str, values: &[f64], per_sample: usize) -> anyhow::Result<()> {
    let mut s = Squares::default();
    s.add(values);
    s.check(name, per_sample)
}

/// A metric that came out infinite or NaN: its inputs are finite, so a squared distance
/// or a variance overflowed (for example predictions extrapolated far from the training
/// states). `inputs` says what it compares.
pub(crate) fn finite_metric(metric: &str, inputs: &str, value: f64) -> anyhow::Result<f64> {
    if value.is_finite() {
        return Ok(value);
    }
    bail!(
        "{metric}: values too large (overflow): the squared distances between {inputs} \
         exceed the largest f64 (about 1.8e308)"
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn squares_that_overflow_are_named_with_the_largest_value() {
        assert!(check_squares("u", &[1e150, -1e150, 3.0], 3).is_ok());
        let err = check_squares("u", &[1.0, 2.0, 0.0, 0.0, -1e300, 0.0], 3).unwrap_err();
        let text = format!("{err:#}");
        assert!(text.starts_with("`u`: values too large (overflow)"), "{text}");
        assert!(text.contains("1.000e300, at sample 1"), "{text}");
        // Each entry's square is finite; their sum is not.
        assert!(check_squares("x", &[1e154, 1e154], 1).is_err());
        assert_eq!(largest(&[]), (0, 0.0));
        assert_eq!(largest(&[1.0, -3.0, 2.0]), (1, 3.0));
    }

    #[test]
    fn only_finite_metrics_pass() {
        assert_eq!(finite_metric("nUPE", "`pi` and `pi_hat`", 0.5).unwrap(), 0.5);
        for bad in [f64::INFINITY, f64::NAN] {
            let err = finite_metric("nUPE", "`pi` and `pi_hat`", bad).unwrap_err();
            let text = format!("{err:#}");
            assert!(text.contains("`pi_hat`") && text.contains("overflow"), "{text}");
        }
    }
}
