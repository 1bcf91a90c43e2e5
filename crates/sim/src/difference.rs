//! Velocities from sampled positions: what a recording gives instead of `qdot`.

use crate::Error;

/// Velocities `u_n` from positions sampled at time stamps `t_n` by finite differences,
/// second-order accurate everywhere.
///
/// `q` holds `t.len()` rows of `dim` values, row-major; the result has the same layout.
/// Sample `n` uses the quadratic through three samples `half_width` apart, differentiated
/// at `t_n`: in the interior the samples `n - k, n, n + k` (`k = half_width`; with
/// uniform stamps this is the central difference `(q_{n+k} - q_{n-k}) / (t_{n+k} - t_{n-k})`),
/// near the ends the first or last three samples `k` apart (a one-sided difference).
/// The stamps may be non-uniform.
///
/// Why a width: encoder noise of standard deviation `sigma` on each position becomes
/// noise of about `sigma / (sqrt(2) k h)` on a central difference (`h` the sample
/// period), while the truncation error grows as `(k h)^2 |q'''| / 6`. A span `2 k h` of
/// about 0.1 s suits a person's wiping at 100 Hz to 1 kHz
/// (`DemonstrationConfig::difference_span`). When there are fewer than `2 k + 1` samples,
/// `k` shrinks to fit.
///
/// # Errors
/// [`Error::DimensionMismatch`] if `q.len() != t.len() * dim` or `dim == 0`;
/// [`Error::InvalidRequest`] for fewer than two samples, `half_width == 0`, or time stamps
/// that are not finite and strictly increasing (naming the first bad index).
///
/// # Example
/// ```
/// // q(t) = t^2 at 10 Hz: the quadratic fit is exact, u = 2 t.
/// let t: Vec<f64> = (0..6).map(|n| n as f64 / 10.0).collect();
/// let q: Vec<f64> = t.iter().map(|t| t * t).collect();
/// let u = nullspace_sim::velocities_from_positions(&t, &q, 1, 1)?;
/// assert!(u.iter().zip(&t).all(|(u, t)| (u - 2.0 * t).abs() < 1e-12));
/// # Ok::<(), nullspace_sim::Error>(())
/// ```
pub fn velocities_from_positions(
    t: &[f64],
    q: &[f64],
    dim: usize,
    half_width: usize,
) -> Result<Vec<f64>, Error> {
    let n = t.len();
    if dim == 0 || Some(q.len()) != n.checked_mul(dim) {
        return Err(Error::DimensionMismatch {
            what: "positions q",
            expected: n.saturating_mul(dim.max(1)),
            found: q.len(),
        });
    }
    if n < 2 {
        return Err(Error::InvalidRequest {
            what: "t",
            value: n.to_string(),
            reason: "need at least two samples to difference",
        });
    }
    if half_width == 0 {
        return Err(Error::InvalidRequest {
            what: "half_width",
            value: "0".into(),
            reason: "must be at least 1",
        });
    }
    if let Some(i) = (0..n).find(|&i| !t[i].is_finite() || (i > 0 && t[i] <= t[i - 1])) {
        return Err(Error::InvalidRequest {
            what: "t",
            value: format!("t[{i}] = {}", t[i]),
            reason: "time stamps must be finite and strictly increasing",
        });
    }
    let mut u = vec![0.0; q.len()];
    if n == 2 {
        let dt = t[1] - t[0];
        for d in 0..dim {
            let v = (q[dim + d] - q[d]) / dt;
            u[d] = v;
            u[dim + d] = v;
        }
        return Ok(u);
    }
    let k = half_width.min((n - 1) / 2);
    for i in 0..n {
        // The three nodes: centred when they fit, else the first or last three.
        let a = i.saturating_sub(k).min(n - 1 - 2 * k);
        let (b, c) = (a + k, a + 2 * k);
        let (ta, tb, tc, x) = (t[a], t[b], t[c], t[i]);
        // Derivative at x of the quadratic through (ta, qa), (tb, qb), (tc, qc).
        let wa = (2.0 * x - tb - tc) / ((ta - tb) * (ta - tc));
        let wb = (2.0 * x - ta - tc) / ((tb - ta) * (tb - tc));
        let wc = (2.0 * x - ta - tb) / ((tc - ta) * (tc - tb));
        for d in 0..dim {
            u[i * dim + d] = wa * q[a * dim + d] + wb * q[b * dim + d] + wc * q[c * dim + d];
        }
    }
    Ok(u)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Quadratics are differentiated exactly, on any increasing stamps and any width.
        #[test]
        fn exact_on_quadratics(
            steps in proptest::collection::vec(0.001f64..0.1, 1..40),
            coef in proptest::collection::vec(-2.0f64..2.0, 3),
            k in 1usize..6,
        ) {
            let mut t = vec![0.3];
            for s in &steps {
                t.push(t[t.len() - 1] + s);
            }
            let q: Vec<f64> = t.iter().map(|t| coef[0] + coef[1] * t + coef[2] * t * t).collect();
            let u = velocities_from_positions(&t, &q, 1, k).unwrap();
            for (i, (u, t)) in u.iter().zip(&t).enumerate() {
                // Two samples: the line through them, exact only for a line.
                let exact = if steps.len() == 1 { coef[1] + coef[2] * (2.0 * 0.3 + steps[0]) } else { coef[1] + 2.0 * coef[2] * t };
                prop_assert!((u - exact).abs() < 1e-7, "sample {}: {} vs {}", i, u, exact);
            }
        }
    }

    #[test]
    fn second_order_on_a_sine() {
        // Halving the step quarters the error, at the ends too.
        let err = |h: f64| {
            let t: Vec<f64> = (0..=(2.0 / h).round() as usize).map(|n| n as f64 * h).collect();
            let q: Vec<f64> = t.iter().flat_map(|t| [t.sin(), (2.0 * t).cos()]).collect();
            let u = velocities_from_positions(&t, &q, 2, 2).unwrap();
            t.iter()
                .enumerate()
                .map(|(i, t)| {
                    (u[2 * i] - t.cos()).abs().max((u[2 * i + 1] + 2.0 * (2.0 * t).sin()).abs())
                })
                .fold(0.0, f64::max)
        };
        let ratio = err(0.02) / err(0.01);
        assert!((3.5..4.5).contains(&ratio), "error ratio {ratio}");
    }

    #[test]
    fn bad_inputs_are_named() {
        let t = [0.0, 0.1, 0.2];
        assert!(matches!(
            velocities_from_positions(&t, &[0.0; 5], 2, 1),
            Err(Error::DimensionMismatch { what: "positions q", expected: 6, found: 5 })
        ));
        assert!(matches!(
            velocities_from_positions(&t, &[0.0; 0], 0, 1),
            Err(Error::DimensionMismatch { .. })
        ));
        assert!(matches!(
            velocities_from_positions(&t[..1], &[0.0], 1, 1),
            Err(Error::InvalidRequest { what: "t", .. })
        ));
        assert!(matches!(
            velocities_from_positions(&t, &[0.0; 3], 1, 0),
            Err(Error::InvalidRequest { what: "half_width", .. })
        ));
        for bad in [[0.0, 0.1, 0.1], [0.0, f64::NAN, 0.2], [0.2, 0.1, 0.3]] {
            let e = velocities_from_positions(&bad, &[0.0; 3], 1, 1).unwrap_err();
            assert!(matches!(e, Error::InvalidRequest { what: "t", .. }), "{e}");
        }
    }
}
