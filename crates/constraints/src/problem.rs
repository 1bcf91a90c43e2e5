//! The data of a constraint-learning problem, reduced to the statistics the learners need.

use std::sync::OnceLock;

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// A constraint-learning problem: the scatter matrix `M = sum_n v_n v_n^T` of the
/// constraint-space observations `v_n = J(x_n) u_n` (eq. 12: `D = I_s (x) M`), built in one
/// streaming pass over the samples, plus `G = sum_n J_n J_n^T`, whose range is the part of
/// the t-dimensional task space that the Jacobians reach (used to resolve the
/// identifiability ambiguity, see [`crate::Identifiability`]).
///
/// Partial problems built on different threads from disjoint samples [`merge`](Self::merge)
/// into the problem of all samples. The spherical LM baseline needs the individual `v_n`:
/// build with [`Problem::with_samples`] to keep them.
#[derive(Debug, Clone)]
pub struct Problem {
    t: usize,
    q: Option<usize>,
    /// Lower triangle of M, row-major t x t.
    m: Vec<f64>,
    /// Kahan compensation of `m`: naive summation of 15,000 outer products loses
    /// `~ eps sqrt(N)` relative accuracy in M, which the null-space eigenvectors amplify by
    /// `e_max / e_min+`; compensated sums keep M accurate to a few ulps.
    m_comp: Vec<f64>,
    /// Lower triangle of G, row-major t x t.
    g: Vec<f64>,
    len: usize,
    u_sum: Vec<f64>,
    u_sq: Vec<f64>,
    v: Option<Vec<f64>>,
    /// `v_n` of the general-size kernel.
    v_buf: Vec<f64>,
    /// A block's lower triangles of `M` and `G` in the general-size kernel.
    block_m: Vec<f64>,
    block_g: Vec<f64>,
    /// A block's sums of `u` and `u^2` in the general-size kernel.
    block_u: Vec<f64>,
    block_usq: Vec<f64>,
    /// A block's `v_n` in the compile-time kernels, padded for [`shifted_sums`].
    block_v: Vec<f64>,
    /// State saved before a bulk extension, restored when it meets a non-finite input.
    backup: Vec<f64>,
    backup_len: (usize, usize),
    /// Eigendecomposition of `G` (ascending), computed by the first fit and reused by the
    /// next fits on the same samples (e.g. several initialisations); cleared when samples
    /// are added.
    reach_eigen: OnceLock<(Vec<f64>, Mat<f64>)>,
}

/// Samples per block of the accumulation (naive sums inside a block, compensated across).
pub(crate) const CHUNK: usize = 128;

/// Samples per sub-block of the `G` kernel: 32 Jacobians of 9 x 7 are 16 KB, which stay in
/// L1 while [`shifted_sums`] sweeps them once per column chunk.
const SUB: usize = 32;

/// Lanes of the widest register the kernels use (AVX2: four f64).
const PAD: usize = 4;

/// How far past the end of its last sample [`shifted_sums`] may read: a chunk starting at
/// `i0` reads `Q (D - 1) + PAD` entries from `i0`, with `D = H` for the chunks that need at
/// most `H` offsets and `D = T` for the others.
const fn over_read(t: usize, q: usize, h: usize) -> usize {
    let mut worst = 0;
    let mut i0 = 0;
    while i0 < t * q {
        let d = if t - i0 / q <= h { h } else { t };
        let end = i0 + q * (d - 1) + PAD;
        if end > t * q && end - t * q > worst {
            worst = end - t * q;
        }
        i0 += 1;
    }
    worst
}

/// Room for one padded sample of the largest compile-time kernel (12 x 7: 84 + 37).
const LAST: usize = 128;

/// Adds `sum_n X_n X_n^T` to the lower triangle `out` (`out[a][b]`, `b <= a`), where `X_n`
/// is the `T x Q` row-major sample `n` of `data` (`count` samples back to back; `data`
/// must hold [`over_read`]`(T, Q, H)` entries more).
///
/// With `x` a sample flat, `(X X^T)_{b+d,b} = sum_k S_d[bQ + k]` for
/// `S_d[i] = x[i] x[i + dQ]`, `i < (T - d) Q`: contiguous elementwise products. The flat
/// index runs in chunks of one SIMD register (four lanes on AVX2); for each chunk the
/// products with every offset `d` it needs are summed over all samples in registers
/// (`D <= T` accumulators), and only then added into `out`. So each product costs about
/// one load, not the two loads and a store of an accumulator in memory. Written with
/// `pulp`'s vector operations because LLVM left the same loop over `[f64; 4]` lanes
/// scalar. Multiplies and adds, no fused multiply-add: the same bits on every
/// instruction set.
#[inline(always)]
fn shifted_sums<S: pulp::Simd, const T: usize, const Q: usize, const H: usize>(
    simd: S,
    data: &[f64],
    count: usize,
    out: &mut [[f64; T]; T],
) {
    let lanes = S::F64_LANES.min(PAD);
    for i0 in (0..T * Q).step_by(lanes) {
        // Offsets d with i0 < (T - d) Q. Two compile-time counts, `H` (about T / 2) and
        // `T`, rather than one per chunk: the extra products land in lanes outside the
        // triangle, and one body per count keeps the code (and its compile time) small.
        if T - i0 / Q <= H {
            add_chunk::<T, Q, H>(&chunk_sums::<S, T, Q, H>(simd, data, count, i0), i0, lanes, out);
        } else {
            add_chunk::<T, Q, T>(&chunk_sums::<S, T, Q, T>(simd, data, count, i0), i0, lanes, out);
        }
    }
}

/// One register of `S` from the first `S::F64_LANES` entries of `s`.
#[inline(always)]
fn load<S: pulp::Simd>(simd: S, s: &[f64]) -> S::f64s {
    match S::as_simd_f64s(s).0.first() {
        Some(&v) => v,
        None => simd.partial_load_f64s(s),
    }
}

/// `acc[d][l] = sum_n x_n[i0 + l] x_n[i0 + l + dQ]` over the `count` samples of `data`,
/// for the lanes `l < S::F64_LANES`.
#[inline(always)]
fn chunk_sums<S: pulp::Simd, const T: usize, const Q: usize, const D: usize>(
    simd: S,
    data: &[f64],
    count: usize,
    i0: usize,
) -> [[f64; PAD]; D] {
    let lanes = S::F64_LANES.min(PAD);
    let mut acc = [simd.splat_f64s(0.0); D];
    for n in 0..count {
        let s = &data[n * T * Q + i0..][..Q * (D - 1) + lanes];
        let x = load(simd, &s[..lanes]);
        for (d, a) in acc.iter_mut().enumerate() {
            let y = load(simd, &s[Q * d..Q * d + lanes]);
            *a = simd.add_f64s(*a, simd.mul_f64s(x, y));
        }
    }
    let mut sums = [[0.0f64; PAD]; D];
    for (sum, a) in sums.iter_mut().zip(&acc) {
        simd.partial_store_f64s(&mut sum[..lanes], *a);
    }
    sums
}

/// Adds the lanes of [`chunk_sums`] that lie in the triangle to `out`.
#[inline(always)]
fn add_chunk<const T: usize, const Q: usize, const D: usize>(
    acc: &[[f64; PAD]; D],
    i0: usize,
    lanes: usize,
    out: &mut [[f64; T]; T],
) {
    for (d, a) in acc.iter().enumerate() {
        for (l, v) in a[..lanes].iter().enumerate() {
            let i = i0 + l;
            if i < (T - d) * Q {
                let b = i / Q;
                out[b + d][b] += v;
            }
        }
    }
}

/// [`Problem::accumulate_fixed`] as a `pulp::WithSimd` (a struct, not a closure, so that
/// the inlined kernel is compiled for the instruction set `pulp` dispatches to).
struct FixedKernel<'a, const T: usize, const Q: usize, const H: usize> {
    problem: &'a mut Problem,
    jc: &'a [f64],
    uc: &'a [f64],
    check: bool,
}

impl<const T: usize, const Q: usize, const H: usize> pulp::WithSimd for FixedKernel<'_, T, Q, H> {
    type Output = bool;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> bool {
        let Self { problem, jc, uc, check } = self;
        problem.accumulate_fixed_body::<S, T, Q, H>(simd, jc, uc, check)
    }
}

impl Problem {
    /// An empty problem for a task space of dimension `t` (rows of `J`); keeps only `M`
    /// and `G` (`O(t^2)` memory whatever the number of samples).
    pub fn new(t: usize) -> Result<Self> {
        Self::build(t, false)
    }

    /// Like [`Problem::new`], but also keeps every `v_n` (needed by
    /// [`crate::ConstraintMethod::SphericalLm`]).
    pub fn with_samples(t: usize) -> Result<Self> {
        Self::build(t, true)
    }

    fn build(t: usize, keep: bool) -> Result<Self> {
        if t < 2 {
            return Err(Error::DimensionMismatch {
                what: "task dimension t (rows of J), at least",
                expected: 2,
                found: t,
            });
        }
        Ok(Self {
            t,
            q: None,
            m: vec![0.0; t * t],
            m_comp: vec![0.0; t * t],
            g: vec![0.0; t * t],
            len: 0,
            u_sum: Vec::new(),
            u_sq: Vec::new(),
            v: keep.then(Vec::new),
            v_buf: vec![0.0; t],
            block_m: vec![0.0; t * t],
            block_g: vec![0.0; t * t],
            block_u: Vec::new(),
            block_usq: Vec::new(),
            block_v: Vec::new(),
            backup: Vec::new(),
            backup_len: (0, 0),
            reach_eigen: OnceLock::new(),
        })
    }

    /// Builds the problem of `n = u.len() / q` samples in one pass: `jacobians` holds the
    /// `n` row-major `t x q` Jacobians back to back (the `(N, t, q)` array of a data file),
    /// `u` the `n` actions of length `q` back to back.
    pub fn from_row_major(
        t: usize,
        q: usize,
        jacobians: &[f64],
        u: &[f64],
        keep_samples: bool,
    ) -> Result<Self> {
        let mut p = Self::build(t, keep_samples)?;
        p.extend_row_major(q, jacobians, u)?;
        Ok(p)
    }

    fn set_q(&mut self, q: usize) -> Result<()> {
        match self.q {
            Some(q0) if q0 != q => {
                Err(Error::DimensionMismatch { what: "action dimension q", expected: q0, found: q })
            }
            Some(_) => Ok(()),
            None => {
                if q == 0 {
                    return Err(Error::DimensionMismatch {
                        what: "action dimension q, at least",
                        expected: 1,
                        found: 0,
                    });
                }
                self.q = Some(q);
                self.u_sum = vec![0.0; q];
                self.u_sq = vec![0.0; q];
                self.block_u = vec![0.0; q];
                self.block_usq = vec![0.0; q];
                self.backup = Vec::with_capacity(3 * self.t * self.t + 2 * q);
                Ok(())
            }
        }
    }

    /// Adds the samples of [`Problem::from_row_major`]'s layout. On error nothing is added.
    pub fn extend_row_major(&mut self, q: usize, jacobians: &[f64], u: &[f64]) -> Result<()> {
        self.set_q(q)?;
        let t = self.t;
        if !u.len().is_multiple_of(q) {
            return Err(Error::DimensionMismatch {
                what: "length of u (a multiple of q)",
                expected: q * (u.len() / q + 1),
                found: u.len(),
            });
        }
        let n = u.len() / q;
        if jacobians.len() != n * t * q {
            return Err(Error::DimensionMismatch {
                what: "length of jacobians (n * t * q)",
                expected: n * t * q,
                found: jacobians.len(),
            });
        }
        // Accumulate and validate in the same pass (the inputs are read once): a non-finite
        // entry of J or u makes a block's `sum u^2` or a diagonal entry of its `G`
        // non-finite. Then the state is restored (on error nothing is added) and the inputs
        // are scanned to name the culprit.
        self.save();
        if self.accumulate_chunk(jacobians, u, q, true) {
            return Ok(());
        }
        self.restore();
        if let Some(i) = u.chunks_exact(q).position(|r| r.iter().any(|x| !x.is_finite())) {
            return Err(Error::NonFinite { what: "u", sample: i });
        }
        if let Some(i) =
            jacobians.chunks_exact(t * q).position(|r| r.iter().any(|x| !x.is_finite()))
        {
            return Err(Error::NonFinite { what: "jacobian", sample: i });
        }
        // finite inputs whose products overflow: accumulate them as they are
        if let Some(v) = self.v.as_mut() {
            v.reserve(n * t);
        }
        self.accumulate_chunk(jacobians, u, q, false);
        Ok(())
    }

    /// Adds one sample `(J_n, u_n)`, `J_n` being `t x q`.
    pub fn push(&mut self, jacobian: MatRef<'_, f64>, u: &[f64]) -> Result<()> {
        let t = self.t;
        if jacobian.nrows() != t {
            return Err(Error::DimensionMismatch {
                what: "rows of the jacobian (t)",
                expected: t,
                found: jacobian.nrows(),
            });
        }
        if jacobian.ncols() != u.len() {
            return Err(Error::DimensionMismatch {
                what: "columns of the jacobian (length of u)",
                expected: u.len(),
                found: jacobian.ncols(),
            });
        }
        let q = u.len();
        self.set_q(q)?;
        if u.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite { what: "u", sample: self.len });
        }
        let mut row_major = [0.0; 256];
        if t * q <= row_major.len() {
            for i in 0..t {
                for j in 0..q {
                    row_major[i * q + j] = jacobian[(i, j)];
                }
            }
            let jn = &row_major[..t * q];
            if jn.iter().any(|x| !x.is_finite()) {
                return Err(Error::NonFinite { what: "jacobian", sample: self.len });
            }
            self.accumulate_chunk(jn, u, q, false);
        } else {
            let jn: Vec<f64> = (0..t * q).map(|k| jacobian[(k / q, k % q)]).collect();
            if jn.iter().any(|x| !x.is_finite()) {
                return Err(Error::NonFinite { what: "jacobian", sample: self.len });
            }
            self.accumulate_chunk(&jn, u, q, false);
        }
        Ok(())
    }

    /// The hot loop: per sample `v_n = J_n u_n` on the stack, rank-1 updates of the lower
    /// triangles of a block's `M` and `G` (`G_ab += sum_k J_ak J_bk`), naive within a block
    /// of [`CHUNK`] samples, then a Kahan-compensated add of the block's `M` into the total.
    /// Blocked summation keeps `M` accurate to a few ulps (naive sums over 15,000 samples
    /// lose `~ eps sqrt(N)`, which the null-space eigenvectors amplify by `e_max / e_min+`).
    /// No allocation (except growing the kept samples); the usual sizes get a kernel with
    /// compile-time dimensions.
    ///
    /// With `check`, stops before adding a block whose inputs are not all finite and
    /// returns false (earlier blocks are added: the caller restores).
    fn accumulate_chunk(&mut self, jc: &[f64], uc: &[f64], q: usize, check: bool) -> bool {
        self.reach_eigen = OnceLock::new();
        macro_rules! dispatch {
            ($(($tt:literal, $qq:literal, $hh:literal)),*) => {
                match (self.t, q) {
                    $(($tt, $qq) => self.accumulate_fixed::<$tt, $qq, $hh>(jc, uc, check),)*
                    _ => self.accumulate_dyn(jc, uc, q, check),
                }
            };
        }
        // The third number is the smaller offset count `H` of `shifted_sums`, about T / 2.
        dispatch!((9, 7, 5), (6, 7, 3), (3, 7, 2), (9, 6, 5), (6, 6, 3), (3, 6, 2), (12, 7, 6))
    }

    /// [`Problem::accumulate_chunk`] with `T x Q` known at compile time, compiled for the
    /// instruction set `pulp` finds at run time (AVX2 on most x86-64 machines).
    fn accumulate_fixed<const T: usize, const Q: usize, const H: usize>(
        &mut self,
        jc: &[f64],
        uc: &[f64],
        check: bool,
    ) -> bool {
        pulp::Arch::new().dispatch(FixedKernel::<T, Q, H> { problem: self, jc, uc, check })
    }

    /// The body of [`Problem::accumulate_fixed`]. Per block of [`CHUNK`] samples, a first
    /// pass computes `v_n = J_n u_n` (into the block buffer of `v`) and the sums of `u`.
    /// `M` and `G` then come from one kernel, [`shifted_sums`]: `M` is the `Q = 1` case
    /// over the block's `v` (the same products added in the same order as a per-sample
    /// rank-1 update, so `M` is bit for bit the general kernel's), `G` the `T x Q` case
    /// over the block's Jacobians, in sub-blocks of [`SUB`] samples that stay in L1 while
    /// the kernel sweeps them once per 4-wide column chunk.
    #[inline(always)]
    fn accumulate_fixed_body<S: pulp::Simd, const T: usize, const Q: usize, const H: usize>(
        &mut self,
        simd: S,
        jc: &[f64],
        uc: &[f64],
        check: bool,
    ) -> bool {
        if let Some(store) = self.v.as_mut() {
            store.reserve(uc.len() / Q * T);
        }
        const {
            assert!(H >= 1 && H <= T && over_read(T, Q, H) <= T * Q);
            assert!(T * Q + over_read(T, Q, H) <= LAST);
        };
        let mut vb = std::mem::take(&mut self.block_v);
        vb.resize(CHUNK * T + over_read(T, 1, H), 0.0);
        let total = uc.len() / Q;
        let mut done = 0;
        for (jb, ub) in jc.chunks(T * Q * CHUNK).zip(uc.chunks(Q * CHUNK)) {
            let count = ub.len() / Q;
            let mut bs = [0.0f64; Q];
            let mut bsq = [0.0f64; Q];
            for ((jn, un), vn) in
                jb.chunks_exact(T * Q).zip(ub.chunks_exact(Q)).zip(vb.chunks_exact_mut(T))
            {
                let mut u = [0.0f64; Q];
                u.copy_from_slice(un);
                for (a, va) in vn.iter_mut().enumerate() {
                    let row = &jn[a * Q..a * Q + Q];
                    let mut acc = 0.0;
                    for k in 0..Q {
                        acc += row[k] * u[k];
                    }
                    *va = acc;
                }
                for k in 0..Q {
                    bs[k] += u[k];
                    bsq[k] += u[k] * u[k];
                }
            }
            if let Some(store) = self.v.as_mut() {
                store.extend_from_slice(&vb[..count * T]);
            }
            let mut bm = [[0.0f64; T]; T];
            shifted_sums::<S, T, 1, H>(simd, &vb, count, &mut bm);
            let mut bg = [[0.0f64; T]; T];
            // The kernel reads up to `over_read` (< T Q) entries past a sample: the next
            // sample's, except after the last sample of `jc`, which goes through a padded copy.
            let start = done * T * Q;
            for s0 in (0..count).step_by(SUB) {
                let n = SUB.min(count - s0);
                let from = start + s0 * T * Q;
                let whole = if done + s0 + n == total { n - 1 } else { n };
                if whole > 0 {
                    let end = from + whole * T * Q + over_read(T, Q, H);
                    shifted_sums::<S, T, Q, H>(simd, &jc[from..end], whole, &mut bg);
                }
                if whole < n {
                    let mut last = [0.0f64; LAST];
                    let from = from + whole * T * Q;
                    last[..T * Q].copy_from_slice(&jc[from..from + T * Q]);
                    shifted_sums::<S, T, Q, H>(simd, &last, 1, &mut bg);
                }
            }
            done += count;
            if check && !(bsq.iter().all(|x| x.is_finite()) && (0..T).all(|a| bg[a][a].is_finite()))
            {
                self.block_v = vb;
                return false;
            }
            for a in 0..T {
                for b in 0..=a {
                    self.add_block_entry(a * T + b, bm[a][b], bg[a][b]);
                }
            }
            for k in 0..Q {
                self.u_sum[k] += bs[k];
                self.u_sq[k] += bsq[k];
            }
            self.len += count;
        }
        self.block_v = vb;
        true
    }

    /// [`Problem::accumulate_chunk`] for any `t x q`, with the block buffers of the problem.
    fn accumulate_dyn(&mut self, jc: &[f64], uc: &[f64], q: usize, check: bool) -> bool {
        let t = self.t;
        if let Some(store) = self.v.as_mut() {
            store.reserve(uc.len() / q * t);
        }
        for (jb, ub) in jc.chunks(t * q * CHUNK).zip(uc.chunks(q * CHUNK)) {
            self.block_m.iter_mut().for_each(|x| *x = 0.0);
            self.block_g.iter_mut().for_each(|x| *x = 0.0);
            self.block_u.iter_mut().for_each(|x| *x = 0.0);
            self.block_usq.iter_mut().for_each(|x| *x = 0.0);
            for (jn, un) in jb.chunks_exact(t * q).zip(ub.chunks_exact(q)) {
                for a in 0..t {
                    let row = &jn[a * q..a * q + q];
                    self.v_buf[a] = row.iter().zip(un).map(|(x, y)| x * y).sum();
                }
                for a in 0..t {
                    let ra = &jn[a * q..a * q + q];
                    for b in 0..=a {
                        let rb = &jn[b * q..b * q + q];
                        self.block_m[a * t + b] += self.v_buf[a] * self.v_buf[b];
                        self.block_g[a * t + b] +=
                            ra.iter().zip(rb).map(|(x, y)| x * y).sum::<f64>();
                    }
                }
                for ((s, sq), x) in self.block_u.iter_mut().zip(self.block_usq.iter_mut()).zip(un) {
                    *s += x;
                    *sq += x * x;
                }
                if let Some(store) = self.v.as_mut() {
                    store.extend_from_slice(&self.v_buf[..t]);
                }
            }
            if check
                && !(self.block_usq.iter().all(|x| x.is_finite())
                    && (0..t).all(|a| self.block_g[a * t + a].is_finite()))
            {
                return false;
            }
            for (k, (s, sq)) in self.block_u.iter().zip(&self.block_usq).enumerate() {
                self.u_sum[k] += s;
                self.u_sq[k] += sq;
            }
            for a in 0..t {
                for b in 0..=a {
                    let idx = a * t + b;
                    self.add_block_entry(idx, self.block_m[idx], self.block_g[idx]);
                }
            }
            self.len += ub.len() / q;
        }
        true
    }

    /// Copies the accumulated state into the backup (no allocation after the first call).
    fn save(&mut self) {
        let b = &mut self.backup;
        b.clear();
        b.extend_from_slice(&self.m);
        b.extend_from_slice(&self.m_comp);
        b.extend_from_slice(&self.g);
        b.extend_from_slice(&self.u_sum);
        b.extend_from_slice(&self.u_sq);
        self.backup_len = (self.len, self.v.as_ref().map_or(0, Vec::len));
    }

    /// Undoes everything added since [`Problem::save`].
    fn restore(&mut self) {
        let tt = self.m.len();
        let q = self.u_sum.len();
        let b = &self.backup;
        self.m.copy_from_slice(&b[..tt]);
        self.m_comp.copy_from_slice(&b[tt..2 * tt]);
        self.g.copy_from_slice(&b[2 * tt..3 * tt]);
        self.u_sum.copy_from_slice(&b[3 * tt..3 * tt + q]);
        self.u_sq.copy_from_slice(&b[3 * tt + q..3 * tt + 2 * q]);
        self.len = self.backup_len.0;
        if let Some(v) = self.v.as_mut() {
            v.truncate(self.backup_len.1);
        }
    }

    /// Adds one entry of a block's `M` (Kahan: `y = term - c; s' = s + y;
    /// c = (s' - s) - y`) and of its `G` (plain: `G` only selects the reached space).
    #[inline(always)]
    fn add_block_entry(&mut self, idx: usize, m: f64, g: f64) {
        let y = m - self.m_comp[idx];
        let sum = self.m[idx] + y;
        self.m_comp[idx] = (sum - self.m[idx]) - y;
        self.m[idx] = sum;
        self.g[idx] += g;
    }

    /// Adds the samples of `other` (built from other samples, e.g. on another thread).
    pub fn merge(&mut self, other: &Problem) -> Result<()> {
        if other.t != self.t {
            return Err(Error::IncompatibleMerge { reason: "different task dimensions t" });
        }
        if self.v.is_some() != other.v.is_some() {
            return Err(Error::IncompatibleMerge {
                reason: "one problem keeps its samples, the other does not",
            });
        }
        self.reach_eigen = OnceLock::new();
        if let Some(q) = other.q {
            self.set_q(q).map_err(|_| Error::IncompatibleMerge {
                reason: "different action dimensions q",
            })?;
            for (a, b) in self.u_sum.iter_mut().zip(&other.u_sum) {
                *a += b;
            }
            for (a, b) in self.u_sq.iter_mut().zip(&other.u_sq) {
                *a += b;
            }
        }
        for (((a, ca), b), cb) in
            self.m.iter_mut().zip(self.m_comp.iter_mut()).zip(&other.m).zip(&other.m_comp)
        {
            let y = b - cb - *ca;
            let sum = *a + y;
            *ca = (sum - *a) - y;
            *a = sum;
        }
        for (a, b) in self.g.iter_mut().zip(&other.g) {
            *a += b;
        }
        if let (Some(a), Some(b)) = (self.v.as_mut(), other.v.as_ref()) {
            a.extend_from_slice(b);
        }
        self.len += other.len;
        Ok(())
    }

    /// Task-space dimension `t`.
    pub fn t(&self) -> usize {
        self.t
    }

    /// Action dimension `q` (None before the first sample).
    pub fn q(&self) -> Option<usize> {
        self.q
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no sample was added.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn full(&self, lower: &[f64]) -> Mat<f64> {
        let t = self.t;
        Mat::from_fn(t, t, |i, j| if j <= i { lower[i * t + j] } else { lower[j * t + i] })
    }

    /// `M = sum_n v_n v_n^T` (`t x t`, symmetric).
    pub fn m(&self) -> Mat<f64> {
        let corrected: Vec<f64> = self.m.iter().zip(&self.m_comp).map(|(s, c)| s - c).collect();
        self.full(&corrected)
    }

    /// `G = sum_n J_n J_n^T` (`t x t`, symmetric): its range is what the Jacobians reach.
    pub fn reach(&self) -> Mat<f64> {
        self.full(&self.g)
    }

    /// `tr G`, without building `G`.
    pub(crate) fn reach_trace(&self) -> f64 {
        (0..self.t).map(|i| self.g[i * self.t + i]).sum()
    }

    /// Whether every entry of `G` is finite (false when a sum of squares overflowed).
    pub(crate) fn reach_is_finite(&self) -> bool {
        self.g.iter().all(|x| x.is_finite())
    }

    /// Eigendecomposition of [`Problem::reach`] (eigenvalues ascending, eigenvectors as
    /// columns), cached until samples are added.
    pub(crate) fn reach_eigen(&self) -> Result<&(Vec<f64>, Mat<f64>)> {
        if let Some(e) = self.reach_eigen.get() {
            return Ok(e);
        }
        let e = crate::linalg::sym_eigen(self.reach().as_ref())?;
        Ok(self.reach_eigen.get_or_init(|| e))
    }

    /// The kept samples `v_n` as an `N x t` matrix, if the problem keeps them.
    pub fn samples(&self) -> Option<MatRef<'_, f64>> {
        self.v.as_ref().map(|v| MatRef::from_row_major_slice(v, self.len, self.t))
    }

    /// `sum_n |u_n|^2`.
    pub(crate) fn action_energy(&self) -> f64 {
        self.u_sq.iter().sum()
    }

    /// Total variance of the actions `u` (sum over dimensions of the sample variance,
    /// N-1 denominator), the normaliser of the CCL toolbox's errors.
    pub fn action_variance(&self) -> f64 {
        let n = self.len as f64;
        if self.len < 2 {
            return 0.0;
        }
        self.u_sum
            .iter()
            .zip(&self.u_sq)
            .map(|(s, sq)| ((sq - s * s / n) / (n - 1.0)).max(0.0))
            .sum()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn data() -> (Vec<f64>, Vec<f64>) {
        let j: Vec<f64> = (0..4 * 3 * 2).map(|k| ((k * 7 % 11) as f64) - 5.0).collect();
        let u: Vec<f64> = (0..4 * 2).map(|k| (k as f64) * 0.5 - 1.0).collect();
        (j, u)
    }

    #[test]
    fn m_is_sum_of_outer_products() {
        let (j, u) = data();
        let p = Problem::from_row_major(3, 2, &j, &u, true).unwrap();
        let m = p.m();
        let v = p.samples().unwrap();
        for a in 0..3 {
            for b in 0..3 {
                let want: f64 = (0..4).map(|n| v[(n, a)] * v[(n, b)]).sum();
                assert!((m[(a, b)] - want).abs() < 1e-12);
            }
        }
        // v_0 = J_0 u_0 by hand
        let v00 = j[0] * u[0] + j[1] * u[1];
        assert!((v[(0, 0)] - v00).abs() < 1e-15);
    }

    #[test]
    fn merge_equals_one_pass() {
        let (j, u) = data();
        let all = Problem::from_row_major(3, 2, &j, &u, false).unwrap();
        let mut a = Problem::from_row_major(3, 2, &j[..12], &u[..4], false).unwrap();
        let b = Problem::from_row_major(3, 2, &j[12..], &u[4..], false).unwrap();
        a.merge(&b).unwrap();
        assert_eq!(a.len(), 4);
        for (x, y) in a
            .m()
            .col_iter()
            .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
            .zip(all.m().col_iter().flat_map(|c| c.iter().copied().collect::<Vec<_>>()))
        {
            assert!((x - y).abs() < 1e-12);
        }
        assert!((a.action_variance() - all.action_variance()).abs() < 1e-12);
    }

    #[test]
    fn push_equals_row_major() {
        let (j, u) = data();
        let all = Problem::from_row_major(3, 2, &j, &u, false).unwrap();
        let mut p = Problem::new(3).unwrap();
        for n in 0..4 {
            let jn = MatRef::from_row_major_slice(&j[n * 6..n * 6 + 6], 3, 2);
            p.push(jn, &u[n * 2..n * 2 + 2]).unwrap();
        }
        assert!((&p.m() - &all.m()).norm_max() < 1e-12);
        assert!((&p.reach() - &all.reach()).norm_max() < 1e-12);
    }

    fn lcg_data(n: usize, t: usize, q: usize) -> (Vec<f64>, Vec<f64>) {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let j = (0..n * t * q).map(|_| next()).collect();
        let u = (0..n * q).map(|_| next()).collect();
        (j, u)
    }

    #[test]
    fn fixed_size_kernel_equals_general_kernel() {
        // (9, 7) has a compile-time kernel, several blocks and a partial one
        let (t, q, n) = (9, 7, 3 * CHUNK + 17);
        let (j, u) = lcg_data(n, t, q);
        let fixed = Problem::from_row_major(t, q, &j, &u, true).unwrap();
        let mut general = Problem::with_samples(t).unwrap();
        general.set_q(q).unwrap();
        assert!(general.accumulate_dyn(&j, &u, q, true));
        assert_eq!(fixed.len(), general.len());
        // M: the same products added in the same order, so the same bits
        assert_eq!(fixed.m(), general.m());
        assert!((&fixed.reach() - &general.reach()).norm_max() < 1e-12);
        assert_eq!(fixed.samples().unwrap(), general.samples().unwrap());
        // and against the definition
        let g = fixed.reach();
        let want: f64 = (0..n)
            .map(|s| {
                (0..q).map(|k| j[s * t * q + 2 * q + k] * j[s * t * q + 5 * q + k]).sum::<f64>()
            })
            .sum();
        assert!((g[(5, 2)] - want).abs() < 1e-12 && (g[(2, 5)] - want).abs() < 1e-12);
    }

    #[test]
    fn fixed_size_kernel_equals_reference_sums() {
        // a straightforward accumulation (per sample v = J u, M += v v^T, G += J J^T) on
        // random data: one full block and a tail that is not a multiple of the four samples
        // per G update, for each compile-time size with its own kernel
        for (t, q) in [(9, 7), (6, 7), (3, 7), (9, 6), (6, 6), (3, 6), (12, 7)] {
            for n in [CHUNK + 7, 3, 1] {
                let (j, u) = lcg_data(n, t, q);
                let mut p = Problem::new(t).unwrap();
                p.extend_row_major(q, &j[..t * q], &u[..q]).unwrap();
                p.extend_row_major(q, &j[t * q..], &u[q..]).unwrap();
                let (mut m, mut g) = (vec![0.0; t * t], vec![0.0; t * t]);
                for s in 0..n {
                    let js = &j[s * t * q..(s + 1) * t * q];
                    let v: Vec<f64> = (0..t)
                        .map(|a| (0..q).map(|k| js[a * q + k] * u[s * q + k]).sum())
                        .collect();
                    for a in 0..t {
                        for b in 0..t {
                            m[a * t + b] += v[a] * v[b];
                            g[a * t + b] +=
                                (0..q).map(|k| js[a * q + k] * js[b * q + k]).sum::<f64>();
                        }
                    }
                }
                let (pm, pg) = (p.m(), p.reach());
                let scale = |x: &[f64]| x.iter().fold(0.0f64, |acc, y| acc.max(y.abs()));
                let (sm, sg) = (scale(&m), scale(&g));
                for a in 0..t {
                    for b in 0..t {
                        assert!((pm[(a, b)] - m[a * t + b]).abs() <= 1e-13 * sm, "M {t}x{q} n={n}");
                        assert!((pg[(a, b)] - g[a * t + b]).abs() <= 1e-13 * sg, "G {t}x{q} n={n}");
                    }
                }
            }
        }
    }

    #[test]
    fn cached_reach_eigen_follows_new_samples() {
        let (j, u) = lcg_data(40, 4, 3);
        let mut p = Problem::from_row_major(4, 3, &j[..12], &u[..3], false).unwrap();
        // one sample: G has rank 3 < 4
        assert!(p.reach_eigen().unwrap().0[0].abs() < 1e-12);
        p.extend_row_major(3, &j[12..], &u[3..]).unwrap();
        let fresh = Problem::from_row_major(4, 3, &j, &u, false).unwrap();
        let (a, b) = (p.reach_eigen().unwrap(), fresh.reach_eigen().unwrap());
        assert!(a.0[0] > 1e-3);
        for (x, y) in a.0.iter().zip(&b.0) {
            assert!((x - y).abs() < 1e-12);
        }
        let mut q = Problem::from_row_major(4, 3, &j[..12], &u[..3], false).unwrap();
        let _ = q.reach_eigen().unwrap();
        q.merge(&Problem::from_row_major(4, 3, &j[12..], &u[3..], false).unwrap()).unwrap();
        assert!((q.reach_eigen().unwrap().0[0] - b.0[0]).abs() < 1e-12);
    }

    #[test]
    fn non_finite_in_a_later_block_adds_nothing() {
        for (t, q) in [(9, 7), (4, 3)] {
            let n = 2 * CHUNK + 5;
            let (mut j, u) = lcg_data(n, t, q);
            let mut p = Problem::with_samples(t).unwrap();
            p.extend_row_major(q, &j[..t * q * 3], &u[..q * 3]).unwrap();
            let (m0, g0, var0) = (p.m(), p.reach(), p.action_variance());
            j[(CHUNK + 40) * t * q + 3] = f64::INFINITY;
            assert!(matches!(
                p.extend_row_major(q, &j, &u),
                Err(Error::NonFinite { what: "jacobian", sample }) if sample == CHUNK + 40
            ));
            assert_eq!(p.len(), 3);
            assert_eq!(p.samples().unwrap().nrows(), 3);
            assert_eq!(p.m(), m0);
            assert_eq!(p.reach(), g0);
            assert_eq!(p.action_variance(), var0);
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let (j, mut u) = data();
        assert!(matches!(Problem::new(1), Err(Error::DimensionMismatch { .. })));
        assert!(
            matches!(Problem::from_row_major(3, 2, &j[..10], &u, false), Err(Error::DimensionMismatch { what, .. }) if what.contains("jacobians"))
        );
        u[5] = f64::NAN;
        assert!(matches!(
            Problem::from_row_major(3, 2, &j, &u, false),
            Err(Error::NonFinite { what: "u", sample: 2 })
        ));
        let mut p = Problem::new(3).unwrap();
        p.extend_row_major(2, &j[..6], &[1.0, 2.0]).unwrap();
        assert!(matches!(
            p.extend_row_major(3, &j[..9], &[1.0, 2.0, 3.0]),
            Err(Error::DimensionMismatch { what: "action dimension q", .. })
        ));
        let other = Problem::with_samples(3).unwrap();
        assert!(matches!(p.merge(&other), Err(Error::IncompatibleMerge { .. })));
    }
}
