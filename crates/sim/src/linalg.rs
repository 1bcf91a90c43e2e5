//! Small fixed-size linear algebra for the per-step hot loop (allocation-free), and the
//! faer-backed conditioning measure.
//!
//! The pseudo-inverses of the full-row-rank matrices `J_xy` (2 x 7) and `A` (3 x 7) are
//! applied through their normal equations, `M^+ y = M^T (M M^T)^{-1} y`, solved by a
//! Cholesky factorisation of the 2 x 2 or 3 x 3 Gram matrix. Squaring the condition
//! number is harmless here because episodes that come near a singularity
//! (`sigma_min([A; J_xy]) < min_singular_value`) are rejected, which bounds
//! `cond(M M^T)` by a few hundred.

// Triangular factor and solve loops read best with explicit indices.
#![allow(clippy::needless_range_loop)]

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{Mat, Par};

use crate::Error;

/// Number of joints of the wiping robot.
pub const DOF: usize = 7;

pub(crate) fn dot<const K: usize>(a: &[f64; K], b: &[f64; K]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub(crate) fn norm3(a: [f64; 3]) -> f64 {
    dot(&a, &a).sqrt()
}

pub(crate) fn normalized(a: [f64; 3]) -> [f64; 3] {
    let n = norm3(a);
    [a[0] / n, a[1] / n, a[2] / n]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub(crate) fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Two unit vectors spanning the plane orthogonal to the unit vector `n`, with
/// `e1 x e2 = n`; a fixed, smooth-enough choice used for surface coordinates.
pub fn surface_basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // Pick the world axis least aligned with n to avoid a degenerate cross product.
    let a = if n[0].abs() <= n[1].abs() && n[0].abs() <= n[2].abs() {
        [1.0, 0.0, 0.0]
    } else if n[1].abs() <= n[2].abs() {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let e1 = normalized(cross(a, n));
    let e2 = cross(n, e1);
    (e1, e2)
}

/// Solves `(M M^T) z = y` for a full-row-rank `M` (R x 7) by Cholesky, returning `z`.
fn gram_solve<const R: usize>(
    m: &[[f64; DOF]; R],
    y: &[f64; R],
    damping: f64,
    what: &'static str,
) -> Result<[f64; R], Error> {
    let mut g = [[0.0; R]; R];
    for i in 0..R {
        for j in 0..=i {
            g[i][j] = dot(&m[i], &m[j]);
        }
        g[i][i] += damping * damping;
    }
    // Scale-aware pivot threshold: relative to the largest diagonal entry.
    let scale = (0..R).map(|i| g[i][i]).fold(0.0, f64::max);
    let tiny = 1e-14 * scale.max(f64::MIN_POSITIVE);
    let mut l = [[0.0; R]; R];
    for j in 0..R {
        let mut d = g[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if d.is_nan() || d <= tiny {
            return Err(Error::Singular { what, pivot: d });
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in j + 1..R {
            let mut s = g[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            l[i][j] = s / ljj;
        }
    }
    let mut z = *y;
    for i in 0..R {
        let mut s = z[i];
        for k in 0..i {
            s -= l[i][k] * z[k];
        }
        z[i] = s / l[i][i];
    }
    for i in (0..R).rev() {
        let mut s = z[i];
        for k in i + 1..R {
            s -= l[k][i] * z[k];
        }
        z[i] = s / l[i][i];
    }
    Ok(z)
}

/// `M^+ y` for a full-row-rank `M` (R x 7): the minimum-norm solution of `M v = y`.
pub(crate) fn pinv_apply<const R: usize>(
    m: &[[f64; DOF]; R],
    y: &[f64; R],
    what: &'static str,
) -> Result<[f64; DOF], Error> {
    damped_pinv_apply(m, y, 0.0, what)
}

/// `M^T (M M^T + mu^2 I)^{-1} y`: damped least squares (used only to settle a start onto
/// the surface, where the start may be far from the solution).
pub(crate) fn damped_pinv_apply<const R: usize>(
    m: &[[f64; DOF]; R],
    y: &[f64; R],
    damping: f64,
    what: &'static str,
) -> Result<[f64; DOF], Error> {
    let z = gram_solve(m, y, damping, what)?;
    let mut out = [0.0; DOF];
    for (i, row) in m.iter().enumerate() {
        for (o, mij) in out.iter_mut().zip(row) {
            *o += mij * z[i];
        }
    }
    Ok(out)
}

/// `(I - M^+ M) v`: the component of `v` in the null space of `M`.
pub(crate) fn null_project<const R: usize>(
    m: &[[f64; DOF]; R],
    v: &[f64; DOF],
    what: &'static str,
) -> Result<[f64; DOF], Error> {
    let mut mv = [0.0; R];
    for (o, row) in mv.iter_mut().zip(m) {
        *o = dot(row, v);
    }
    let back = pinv_apply(m, &mv, what)?;
    let mut out = *v;
    for (o, b) in out.iter_mut().zip(back) {
        *o -= b;
    }
    Ok(out)
}

/// Smallest singular value of a 5 x 7 matrix (the stacked `[A; J_xy]`), from the
/// eigenvalues of its 5 x 5 Gram matrix computed by faer with preallocated scratch.
pub(crate) struct Conditioning {
    gram: Mat<f64>,
    eig: faer::diag::Diag<f64>,
    buf: MemBuffer,
}

impl std::fmt::Debug for Conditioning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Conditioning").finish_non_exhaustive()
    }
}

impl Conditioning {
    pub(crate) fn new() -> Self {
        let req = evd::self_adjoint_evd_scratch::<f64>(
            5,
            ComputeEigenvectors::No,
            Par::Seq,
            Default::default(),
        );
        Self { gram: Mat::zeros(5, 5), eig: faer::diag::Diag::zeros(5), buf: MemBuffer::new(req) }
    }

    /// Whether [`Self::min_singular_value`] of `rows` would certainly return more than
    /// `floor` (a finite value), decided without the eigendecomposition: a Cholesky
    /// factorisation of `G - t I` (`G` the same Gram matrix) succeeds, with `t` above
    /// `floor^2` by a margin (`1e-9` relative plus `1e-12 trace(G)`) that covers the rounding
    /// of both the factorisation and the eigenvalue solver (each within about `1e-14
    /// trace(G)`). `false` says nothing: the caller computes the value.
    pub(crate) fn exceeds(rows: &[[f64; DOF]; 5], floor: f64) -> bool {
        if !floor.is_finite() {
            return false;
        }
        let mut g = [[0.0; 5]; 5];
        let mut trace = 0.0;
        for i in 0..5 {
            for j in 0..=i {
                g[i][j] = dot(&rows[i], &rows[j]);
            }
            trace += g[i][i];
        }
        let t = floor * floor * (1.0 + 1e-9) + 1e-12 * trace;
        for (i, row) in g.iter_mut().enumerate() {
            row[i] -= t;
        }
        for j in 0..5 {
            let mut pivot = g[j][j];
            for k in 0..j {
                pivot -= g[j][k] * g[j][k];
            }
            if pivot.is_nan() || pivot <= 0.0 {
                return false;
            }
            let l = pivot.sqrt();
            g[j][j] = l;
            for i in j + 1..5 {
                let mut v = g[i][j];
                for k in 0..j {
                    v -= g[i][k] * g[j][k];
                }
                g[i][j] = v / l;
            }
        }
        true
    }

    pub(crate) fn min_singular_value(&mut self, rows: &[[f64; DOF]; 5]) -> f64 {
        for i in 0..5 {
            for j in 0..5 {
                self.gram[(i, j)] = dot(&rows[i], &rows[j]);
            }
        }
        let ok = evd::self_adjoint_evd(
            self.gram.as_ref(),
            self.eig.as_mut(),
            None,
            Par::Seq,
            MemStack::new(&mut self.buf),
            Default::default(),
        );
        if ok.is_err() {
            return 0.0;
        }
        let min = self.eig.column_vector().iter().copied().fold(f64::INFINITY, f64::min);
        min.max(0.0).sqrt()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mat<const R: usize>(v: &[f64]) -> [[f64; DOF]; R] {
        let mut m = [[0.0; DOF]; R];
        for i in 0..R {
            for j in 0..DOF {
                m[i][j] = v[i * DOF + j];
            }
        }
        m
    }

    proptest! {
        #[test]
        fn pinv_solves_and_projector_annihilates(v in proptest::collection::vec(-1.0f64..1.0, 3 * DOF + DOF + 3)) {
            let m: [[f64; DOF]; 3] = mat(&v[..3 * DOF]);
            let x: [f64; DOF] = v[3 * DOF..4 * DOF].try_into().unwrap();
            let y: [f64; 3] = v[4 * DOF..].try_into().unwrap();
            let Ok(p) = pinv_apply(&m, &y, "m") else { return Ok(()); };
            for i in 0..3 {
                prop_assert!((dot(&m[i], &p) - y[i]).abs() < 1e-9 * (1.0 + p.iter().map(|a| a.abs()).sum::<f64>()));
            }
            // Minimum norm: p lies in the row space of M (no null-space part).
            let p_null = null_project(&m, &p, "m").unwrap();
            prop_assert!(p_null.iter().all(|v| v.abs() < 1e-9 * (1.0 + p.iter().map(|a| a.abs()).sum::<f64>())));
            let n = null_project(&m, &x, "m").unwrap();
            for row in &m {
                prop_assert!(dot(row, &n).abs() < 1e-9 * (1.0 + x.iter().map(|a| a.abs()).sum::<f64>()));
            }
            // Idempotent.
            let nn = null_project(&m, &n, "m").unwrap();
            for (a, b) in n.iter().zip(nn) {
                prop_assert!((a - b).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn singular_gram_is_an_error() {
        let mut m = [[0.0; DOF]; 2];
        m[0][0] = 1.0;
        m[1][0] = 2.0;
        assert!(matches!(
            pinv_apply(&m, &[1.0, 1.0], "J_xy"),
            Err(Error::Singular { what: "J_xy", .. })
        ));
    }

    #[test]
    fn min_singular_value_of_known_matrix() {
        let mut m = [[0.0; DOF]; 5];
        for (i, s) in [3.0, 2.0, 0.5, 1.0, 4.0].into_iter().enumerate() {
            m[i][(i + 2) % DOF] = s;
        }
        let s = Conditioning::new().min_singular_value(&m);
        assert!((s - 0.5).abs() < 1e-12, "{s}");
        m[4] = m[3];
        assert!(Conditioning::new().min_singular_value(&m) < 1e-7);
    }

    proptest! {
        /// `exceeds` never claims more than the eigenvalue solver gives, and claims it
        /// whenever the value is clearly above the floor.
        #[test]
        fn exceeds_is_a_certified_lower_bound(v in proptest::collection::vec(-1.0f64..1.0, 5 * DOF), f in 0.0f64..1.2) {
            let m = mat::<5>(&v);
            let s = Conditioning::new().min_singular_value(&m);
            if Conditioning::exceeds(&m, f) {
                prop_assert!(s > f, "sigma {s} floor {f}");
            }
            if s > 1.001 * f + 1e-5 {
                prop_assert!(Conditioning::exceeds(&m, f), "sigma {s} floor {f}");
            }
            prop_assert!(!Conditioning::exceeds(&m, f64::INFINITY));
        }
    }

    #[test]
    fn basis_is_orthonormal_and_right_handed() {
        for n in [
            [0.0, 0.0, 1.0],
            normalized([0.3, -0.2, 0.9]),
            [1.0, 0.0, 0.0],
            normalized([0.0, -1.0, 1e-3]),
        ] {
            let (e1, e2) = surface_basis(n);
            assert!(
                dot(&e1, &n).abs() < 1e-14
                    && dot(&e2, &n).abs() < 1e-14
                    && dot(&e1, &e2).abs() < 1e-14
            );
            assert!((norm3(e1) - 1.0).abs() < 1e-14 && (norm3(e2) - 1.0).abs() < 1e-14);
            let c = cross(e1, e2);
            assert!(norm3(sub3(c, n)) < 1e-14);
        }
    }
}
