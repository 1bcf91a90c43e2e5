//! Velocities from positions at uneven time stamps: the one differencing routine of the
//! workspace (the importer's recordings and the simulator's person-like demonstrations).

use crate::Error;

/// How positions are differentiated (see [`differentiate`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum Smoothing {
    /// The second-order three-point formula for uneven stamps (one-sided at the ends).
    #[default]
    None,
    /// The slope of a least-squares quadratic over the samples `i - k ..= i + k` (shifted
    /// inwards at the ends): second order too, and it averages out position noise.
    LocalQuadratic {
        /// `k >= 1`; `k = 1` is the three-point formula.
        half_width: usize,
    },
}

fn bad(what: &'static str, problem: String) -> Error {
    Error::InvalidDerivativeInput { what, problem }
}

/// The time derivative of each column of `values` (N x `columns`, row-major) sampled at the
/// stamps `t` (N, strictly increasing), as an N x `columns` row-major array.
///
/// - [`Smoothing::None`]: the three-point formula for uneven steps `h1 = t_i - t_{i-1}`,
///   `h2 = t_{i+1} - t_i`,
///   `f'(t_i) ~ -h2/(h1 (h1+h2)) f_{i-1} + (h2-h1)/(h1 h2) f_i + h1/(h2 (h1+h2)) f_{i+1}`,
///   and the one-sided three-point formulas at the ends: error `O(h^2)` everywhere.
/// - [`Smoothing::LocalQuadratic`]: the slope at `t_i` of the least-squares quadratic
///   through the `2k + 1` samples around `i` (the window shifted inwards at the ends).
///   Also `O(h^2)`, and white position noise of deviation `s` gives a velocity error of
///   order `s / (h k^1.5)` instead of `s / h`.
///
/// Two samples get the difference quotient at both.
///
/// # Errors
/// [`Error::InvalidDerivativeInput`] naming the argument: `values` whose length is not
/// `t.len() * columns` (or `columns == 0`), `t` with fewer than 2 stamps or stamps that are
/// not finite and strictly increasing (naming the first bad index), `smoothing` with a
/// zero half-width.
///
/// # Example
/// ```
/// use nullspace_data::{differentiate, Smoothing};
///
/// // q(t) = t^2 at uneven stamps: the quadratic fits are exact, u = 2 t.
/// let t = [0.0, 0.1, 0.25, 0.3, 0.45, 0.6];
/// let q: Vec<f64> = t.iter().map(|t| t * t).collect();
/// for s in [Smoothing::None, Smoothing::LocalQuadratic { half_width: 2 }] {
///     let u = differentiate(&t, &q, 1, s)?;
///     assert!(u.iter().zip(&t).all(|(u, t)| (u - 2.0 * t).abs() < 1e-9));
/// }
/// # Ok::<(), nullspace_data::Error>(())
/// ```
///
/// # Reference
/// B. Fornberg, *Generation of finite difference formulas on arbitrarily spaced grids*,
/// Math. Comp. 51 (1988); A. Savitzky and M. Golay, *Smoothing and differentiation of data
/// by simplified least squares procedures*, Anal. Chem. 36 (1964) for the local fit.
pub fn differentiate(
    t: &[f64],
    values: &[f64],
    columns: usize,
    smoothing: Smoothing,
) -> Result<Vec<f64>, Error> {
    let n = t.len();
    if columns == 0 || values.len() != n.saturating_mul(columns) {
        return Err(bad(
            "values",
            format!("{} values for {n} stamps x {columns} columns", values.len()),
        ));
    }
    if n < 2 {
        return Err(bad("t", format!("{n} stamp(s): differentiating needs at least 2")));
    }
    if let Some(i) = (0..n).find(|&i| !t[i].is_finite() || (i > 0 && t[i] <= t[i - 1])) {
        return Err(bad(
            "t",
            format!("t[{i}] = {}: stamps must be finite and strictly increasing", t[i]),
        ));
    }
    let mut out = vec![0.0; values.len()];
    let row = |i: usize| &values[i * columns..(i + 1) * columns];
    if n == 2 {
        let h = t[1] - t[0];
        for (c, (a, b)) in row(0).iter().zip(row(1)).enumerate() {
            out[c] = (b - a) / h;
            out[columns + c] = (b - a) / h;
        }
        return Ok(out);
    }
    let k = match smoothing {
        Smoothing::None => 1,
        Smoothing::LocalQuadratic { half_width: 0 } => {
            return Err(bad("smoothing", "half_width must be at least 1".into()))
        }
        Smoothing::LocalQuadratic { half_width } => half_width,
    };
    let width = (2 * k + 1).min(n);
    let mut weights = vec![0.0; width];
    for i in 0..n {
        // A window of `width` samples centred on i where it fits, shifted inwards otherwise.
        let lo = i.saturating_sub(k).min(n - width);
        slope_weights(&t[lo..lo + width], t[i], &mut weights);
        let target = &mut out[i * columns..(i + 1) * columns];
        for (j, w) in weights.iter().enumerate() {
            for (o, v) in target.iter_mut().zip(row(lo + j)) {
                *o += w * v;
            }
        }
    }
    Ok(out)
}

/// Weights `w` with `sum_j w_j f(t_j)` = the slope at `at` of the least-squares quadratic
/// through `(t_j, f(t_j))`. For three samples that quadratic interpolates, so these are the
/// three-point formulas.
fn slope_weights(t: &[f64], at: f64, w: &mut [f64]) {
    // Scaled offsets keep the normal equations well conditioned at any sampling rate.
    let scale = t.iter().map(|&tj| (tj - at).abs()).fold(0.0, f64::max);
    let mut s = [0.0; 5];
    for &tj in t {
        let x = (tj - at) / scale;
        let mut p = 1.0;
        for sp in &mut s {
            *sp += p;
            p *= x;
        }
    }
    // Row 1 of the inverse of [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] (symmetric), by cofactors.
    let (c10, c11, c12) =
        (-(s[1] * s[4] - s[2] * s[3]), s[0] * s[4] - s[2] * s[2], -(s[0] * s[3] - s[1] * s[2]));
    let det = s[0] * (s[2] * s[4] - s[3] * s[3]) + s[1] * c10 + s[2] * (s[1] * s[3] - s[2] * s[2]);
    for (wj, &tj) in w.iter_mut().zip(t) {
        let x = (tj - at) / scale;
        *wj = (c10 + c11 * x + c12 * x * x) / (det * scale);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Stamps 0, h, 2h, ... up to 2 pi with each inner stamp jittered by up to 30% of h.
    fn jittered(h: f64, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = (2.0 * std::f64::consts::PI / h) as usize;
        (0..n)
            .map(|i| i as f64 * h + if i > 0 { rng.random_range(-0.3..0.3) * h } else { 0.0 })
            .collect()
    }

    fn max_error(h: f64, smoothing: Smoothing) -> f64 {
        let t = jittered(h, 11);
        // Two columns: sin and 3 cos, derivative cos and -3 sin.
        let values: Vec<f64> = t.iter().flat_map(|&s| [s.sin(), 3.0 * s.cos()]).collect();
        let d = differentiate(&t, &values, 2, smoothing).unwrap();
        t.iter()
            .enumerate()
            .map(|(i, &s)| (d[2 * i] - s.cos()).abs().max((d[2 * i + 1] + 3.0 * s.sin()).abs()))
            .fold(0.0, f64::max)
    }

    /// Least-squares slope of log(error) against log(h).
    fn order(smoothing: Smoothing) -> f64 {
        let pts: Vec<(f64, f64)> = [0.08, 0.04, 0.02, 0.01, 0.005]
            .iter()
            .map(|&h| (f64::ln(h), max_error(h, smoothing).ln()))
            .collect();
        let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0 / 5.0, b + p.1 / 5.0));
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        sxy / sxx
    }

    #[test]
    fn three_point_is_second_order_on_jittered_stamps() {
        let p = order(Smoothing::None);
        assert!((1.8..2.3).contains(&p), "observed order {p}");
        assert!(max_error(0.01, Smoothing::None) < 1e-3);
    }

    #[test]
    fn local_quadratic_is_second_order_on_jittered_stamps() {
        for k in [2, 4] {
            let p = order(Smoothing::LocalQuadratic { half_width: k });
            assert!((1.8..2.3).contains(&p), "k = {k}: observed order {p}");
        }
    }

    #[test]
    fn half_width_one_is_the_three_point_formula() {
        let t = jittered(0.05, 3);
        let v: Vec<f64> = t.iter().map(|s| (2.0 * s).sin()).collect();
        let a = differentiate(&t, &v, 1, Smoothing::None).unwrap();
        let b = differentiate(&t, &v, 1, Smoothing::LocalQuadratic { half_width: 1 }).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-9 * (1.0 + x.abs()), "{x} vs {y}");
        }
    }

    #[test]
    fn smoothing_averages_out_position_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let t = jittered(0.005, 9);
        let v: Vec<f64> = t.iter().map(|s| s.sin() + rng.random_range(-1e-4..1e-4)).collect();
        let rms = |s| {
            let d = differentiate(&t, &v, 1, s).unwrap();
            (d.iter().zip(&t).map(|(d, s)| (d - s.cos()).powi(2)).sum::<f64>() / t.len() as f64)
                .sqrt()
        };
        let raw = rms(Smoothing::None);
        let smooth = rms(Smoothing::LocalQuadratic { half_width: 8 });
        assert!(smooth < raw / 5.0, "raw {raw}, smoothed {smooth}");
    }

    #[test]
    fn exact_for_quadratics_and_two_samples() {
        let t = [0.0, 0.1, 0.35, 0.4, 0.9];
        let v: Vec<f64> = t.iter().map(|s| 1.0 + 2.0 * s - 3.0 * s * s).collect();
        for s in [Smoothing::None, Smoothing::LocalQuadratic { half_width: 2 }] {
            let d = differentiate(&t, &v, 1, s).unwrap();
            for (d, s) in d.iter().zip(t) {
                assert!((d - (2.0 - 6.0 * s)).abs() < 1e-9, "{d} at {s}");
            }
        }
        let d = differentiate(&[1.0, 1.5], &[2.0, 3.0], 1, Smoothing::None).unwrap();
        assert_eq!(d, vec![2.0, 2.0]);
        assert!(matches!(
            differentiate(&[1.0], &[2.0], 1, Smoothing::None),
            Err(Error::InvalidDerivativeInput { what: "t", .. })
        ));
        assert!(matches!(
            differentiate(&[1.0, 2.0], &[2.0], 1, Smoothing::None),
            Err(Error::InvalidDerivativeInput { what: "values", .. })
        ));
        assert!(matches!(
            differentiate(&[], &[], 0, Smoothing::None),
            Err(Error::InvalidDerivativeInput { what: "values", .. })
        ));
        assert!(matches!(
            differentiate(
                &[0.0, 1.0, 2.0],
                &[0.0; 3],
                1,
                Smoothing::LocalQuadratic { half_width: 0 }
            ),
            Err(Error::InvalidDerivativeInput { what: "smoothing", .. })
        ));
        for bad in [[0.0, 0.1, 0.1], [0.0, f64::NAN, 0.2], [0.2, 0.1, 0.3]] {
            let e = differentiate(&bad, &[0.0; 3], 1, Smoothing::None).unwrap_err();
            assert!(matches!(e, Error::InvalidDerivativeInput { what: "t", .. }), "{e}");
        }
    }
}
