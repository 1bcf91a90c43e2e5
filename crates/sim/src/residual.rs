//! A residual task part added to simulated wiping data (SPEC sections 8 and 9): the
//! wiping simulator's observations are exactly `N pi`, a person's are not.

use nullspace_data::{Dataset, Matrix};

use crate::demonstrations::SmoothSignal;
use crate::linalg::{pinv_apply, DOF};
use crate::rng::{stream, Domain};
use crate::surface::CONSTRAINT_ROWS;
use crate::Error;

/// Options of [`add_residual`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualConfig {
    /// Size `F`: `rms |A^+ b_res| = F rms |A^+ b_res + u|` over each trajectory, in `[0, 0.9]`.
    pub fraction: f64,
    /// Frequency band (Hz) of the direction signals of `b_res` in the constraint rows.
    /// Default [0.05, 0.2]: a slow push, slower than the wiping circle (0.4 Hz).
    pub band: [f64; 2],
    /// Samples per trajectory (the wiping data's `points`): each gets its own signal.
    pub points: usize,
    /// Sample period (s).
    pub dt: f64,
}

impl Default for ResidualConfig {
    fn default() -> Self {
        Self { fraction: 0.1, band: [0.05, 0.2], points: 150, dt: 1.0 / 30.0 }
    }
}

/// Adds `A_n^+ b_res(t_n)` to `data.u` (a wiping data set from [`generate`](crate::generate)
/// or any 7-joint data with `lambda`, `jacobian` and `group`), with `b_res` a smooth random
/// signal in the three constraint rows, one per trajectory of `points` samples, scaled per
/// trajectory so that `rms |A^+ b_res| = F / sqrt(1 - F^2) rms |u|` (the two are
/// orthogonal, so the residual is the fraction `F` of the new `u` in the rms). Adds it to `ts_u` and `u_obs` where
/// present, and writes `t` (time from the start of each trajectory). Returns the residual
/// (`N x 7`).
///
/// # Errors
/// [`Error::InvalidRequest`] for a fraction outside `[0, 0.9]`, zero `points`, a data set
/// without `jacobian` or `lambda` or not 7-joint with 3 constraint rows, or a singular `A`.
pub fn add_residual(
    data: &mut Dataset,
    config: &ResidualConfig,
    seed: u64,
) -> Result<Matrix, Error> {
    let bad = |what: &'static str, value: String, reason: &'static str| Error::InvalidRequest {
        what,
        value,
        reason,
    };
    if !(0.0..=0.9).contains(&config.fraction) {
        return Err(bad("fraction", config.fraction.to_string(), "must be in [0, 0.9]"));
    }
    if config.points == 0 || config.dt.is_nan() || config.dt <= 0.0 {
        return Err(bad("points", config.points.to_string(), "points and dt must be positive"));
    }
    let n = data.len();
    let (Some(jac), Some(lambda)) = (data.jacobian.clone(), data.lambda.clone()) else {
        return Err(bad("data", String::new(), "needs jacobian and lambda"));
    };
    let t = jac.rows();
    if data.u.cols() != DOF
        || jac.cols() != DOF
        || lambda.rows() != CONSTRAINT_ROWS
        || lambda.cols() != t
    {
        return Err(bad(
            "data",
            format!("{}x{}x{}", jac.len(), t, jac.cols()),
            "needs 7 joints and 3 x t lambda",
        ));
    }
    let mut residual = Matrix::zeros(n, DOF);
    let mut signals = [SmoothSignal::flat(); CONSTRAINT_ROWS];
    let scale = config.fraction / (1.0 - config.fraction * config.fraction).sqrt();
    let mut time = vec![0.0; n];
    for (i, time_i) in time.iter_mut().enumerate() {
        let (episode, k) = (i / config.points, i % config.points);
        if k == 0 {
            let mut rng = stream(seed, Domain::Residual, episode as u64, 0);
            signals = std::array::from_fn(|_| SmoothSignal::draw(&mut rng, config.band));
        }
        *time_i = k as f64 * config.dt;
        let g = data.group_of(i);
        let l = lambda.matrix(usize::try_from(g).unwrap_or(usize::MAX).min(lambda.len() - 1));
        let j = jac.matrix(i);
        let a: [[f64; DOF]; CONSTRAINT_ROWS] = std::array::from_fn(|r| {
            std::array::from_fn(|c| (0..t).map(|m| l[r * t + m] * j[m * DOF + c]).sum())
        });
        let dir: [f64; CONSTRAINT_ROWS] = signals.map(|s| s.value(*time_i));
        residual.row_mut(i).copy_from_slice(&pinv_apply(&a, &dir, "A")?);
    }
    // One factor per trajectory: b_res stays as smooth as its signals (a factor per
    // sample would modulate it with the configuration, at the policy's own rate).
    let sq = |m: &Matrix, i: usize| m.row(i).iter().map(|x| x * x).sum::<f64>();
    for first in (0..n).step_by(config.points) {
        let rows = first..(first + config.points).min(n);
        let size: f64 = rows.clone().map(|i| sq(&residual, i)).sum();
        let target: f64 = rows.clone().map(|i| sq(&data.u, i)).sum();
        let factor = if size > 0.0 { scale * (target / size).sqrt() } else { 0.0 };
        for i in rows {
            residual.row_mut(i).iter_mut().for_each(|x| *x *= factor);
        }
    }
    let add = |m: &mut Matrix| {
        for (o, r) in m.as_mut_slice().iter_mut().zip(residual.as_slice()) {
            *o += r;
        }
    };
    add(&mut data.u);
    data.ts_u.as_mut().map(add);
    data.u_obs.as_mut().map(add);
    data.t = Some(time);
    Ok(residual)
}
