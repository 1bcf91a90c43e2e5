//! A wiping-like generator with the exact structure of the paper's task (eq. 24-29)
//! without a robot model: `J = [Jp; -[x]_x Jw; -[y]_x Jw]` with random `Jp`, `Jw` and the
//! tool frame rotating about the surface normal `n`, `Lambda = blkdiag(n^T, n^T, n^T)`,
//! `u = N pi` with `N` from an SVD pseudo-inverse (independent of the crate's projector).

use faer::linalg::solvers::DenseSolveCore;
use faer::Mat;
use nullspace_constraints::Problem;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub struct Wiping {
    pub jacobians: Vec<f64>,
    pub u: Vec<f64>,
    pub pi: Vec<f64>,
    pub lambda: Mat<f64>,
    pub n: usize,
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller
    let a: f64 = rng.random::<f64>().max(1e-300);
    let b: f64 = rng.random();
    (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
}

fn cross_matrix(v: [f64; 3]) -> [[f64; 3]; 3] {
    [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]
}

pub fn null_projector(a: &Mat<f64>) -> Mat<f64> {
    let q = a.ncols();
    let svd = a.thin_svd().unwrap();
    let pinv = svd.pseudoinverse();
    Mat::<f64>::identity(q, q) - pinv * a
}

pub fn wiping(samples: usize, seed: u64) -> Wiping {
    wiping_reached(samples, seed, |_| {})
}

/// [`wiping`] with every Jacobian passed through `reach` before `u = N pi` is formed (to
/// make some task direction weakly reached).
pub fn wiping_reached(samples: usize, seed: u64, reach: impl Fn(&mut Mat<f64>)) -> Wiping {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // random unit normal and an in-plane basis
    let mut nv = [gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)];
    let nn = (nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2]).sqrt();
    nv.iter_mut().for_each(|x| *x /= nn);
    let helper = if nv[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let d = helper[0] * nv[0] + helper[1] * nv[1] + helper[2] * nv[2];
    let mut e1 = [helper[0] - d * nv[0], helper[1] - d * nv[1], helper[2] - d * nv[2]];
    let n1 = (e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]).sqrt();
    e1.iter_mut().for_each(|x| *x /= n1);
    let e2 = [
        nv[1] * e1[2] - nv[2] * e1[1],
        nv[2] * e1[0] - nv[0] * e1[2],
        nv[0] * e1[1] - nv[1] * e1[0],
    ];
    let lambda = Mat::from_fn(3, 9, |i, j| if j / 3 == i { nv[j % 3] } else { 0.0 });
    let (t, q) = (9, 7);
    let mut jacobians = Vec::with_capacity(samples * t * q);
    let mut u = Vec::with_capacity(samples * q);
    let mut pis = Vec::with_capacity(samples * q);
    for _ in 0..samples {
        let th: f64 = rng.random::<f64>() * std::f64::consts::TAU;
        let (s, c) = th.sin_cos();
        let x = [c * e1[0] + s * e2[0], c * e1[1] + s * e2[1], c * e1[2] + s * e2[2]];
        let y = [-s * e1[0] + c * e2[0], -s * e1[1] + c * e2[1], -s * e1[2] + c * e2[2]];
        let jp = Mat::from_fn(3, q, |_, _| gauss(&mut rng));
        let jw = Mat::from_fn(3, q, |_, _| gauss(&mut rng));
        let (cx, cy) = (cross_matrix(x), cross_matrix(y));
        let mut j = Mat::from_fn(t, q, |i, k| match i / 3 {
            0 => jp[(i, k)],
            1 => -(0..3).map(|l| cx[i - 3][l] * jw[(l, k)]).sum::<f64>(),
            _ => -(0..3).map(|l| cy[i - 6][l] * jw[(l, k)]).sum::<f64>(),
        });
        reach(&mut j);
        let a = &lambda * &j;
        let nmat = null_projector(&a);
        let pi = Mat::from_fn(q, 1, |_, _| gauss(&mut rng));
        let un = &nmat * &pi;
        for i in 0..t {
            for k in 0..q {
                jacobians.push(j[(i, k)]);
            }
        }
        for k in 0..q {
            u.push(un[(k, 0)]);
            pis.push(pi[(k, 0)]);
        }
    }
    Wiping { jacobians, u, pi: pis, lambda, n: samples }
}

impl Wiping {
    pub fn problem(&self, keep: bool) -> Problem {
        Problem::from_row_major(9, 7, &self.jacobians, &self.u, keep).unwrap()
    }

    pub fn jacobian(&self, k: usize) -> faer::MatRef<'_, f64> {
        faer::MatRef::from_row_major_slice(&self.jacobians[k * 63..(k + 1) * 63], 9, 7)
    }
}

/// Orthogonal projector onto the row space of `lambda`.
pub fn row_projector(lambda: faer::MatRef<'_, f64>) -> Mat<f64> {
    let g = lambda * lambda.transpose();
    let ginv = g.as_ref().llt(faer::Side::Lower).unwrap().inverse();
    lambda.transpose() * ginv * lambda
}

/// log10 nPPE of `model` on the data: mean ||N pi - N̂ pi||^2 / total variance of u.
pub fn log10_nppe(data: &Wiping, model: &nullspace_constraints::ConstraintModel) -> f64 {
    let q = 7;
    let n = data.n;
    let mut num = 0.0;
    for k in 0..n {
        let j = data.jacobian(k);
        let a = &data.lambda * j;
        let nt = null_projector(&a);
        let nh = model.null_space_projector(j).unwrap();
        let pi = Mat::from_fn(q, 1, |i, _| data.pi[k * q + i]);
        let d = (&nt - &nh) * &pi;
        num += d.squared_norm_l2();
    }
    let mut var = 0.0;
    for i in 0..q {
        let mean: f64 = (0..n).map(|k| data.u[k * q + i]).sum::<f64>() / n as f64;
        var += (0..n).map(|k| (data.u[k * q + i] - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0);
    }
    (num / n as f64 / var).max(1e-300).log10()
}
