//! Squared distances in blocks of [`LANES`] points, for the vectorised distance scans of
//! k-means and of the receptive fields.
//!
//! Points are stored in blocks of `LANES`, dimension-major inside a block
//! (`lanes[(b d + j) LANES + l]` is coordinate `j` of point `b LANES + l`); the last block
//! is padded with infinitely distant points. A block's `LANES` squared distances to a
//! query then stay in registers while the dimensions are summed. The loops are plain Rust;
//! callers run them inside a `pulp::WithSimd` implementation dispatched with
//! `pulp::Arch::new().dispatch`, so that they are compiled for AVX2 at run time when the
//! processor has it (a closure passed to `dispatch` was not: `perf` showed SSE2 code).
//! Distances are summed over the dimensions in order, so each equals
//! [`dist2`](crate::kmeans::dist2) bit for bit whatever the instruction set.

/// Points per block.
pub(crate) const LANES: usize = 16;

/// `points` (row-major, `d` columns) in blocks of [`LANES`].
pub(crate) fn to_lanes(points: &[f64], d: usize) -> Vec<f64> {
    let mut out = Vec::new();
    fill_lanes(points, d, &mut out);
    out
}

/// [`to_lanes`] into an existing buffer (no allocation once it is large enough).
pub(crate) fn fill_lanes(points: &[f64], d: usize, out: &mut Vec<f64>) {
    let n = points.len() / d.max(1);
    let blocks = n.div_ceil(LANES);
    out.clear();
    out.resize(blocks * d * LANES, f64::INFINITY);
    for (i, p) in points.chunks_exact(d).enumerate() {
        let (b, l) = (i / LANES, i % LANES);
        for (j, v) in p.iter().enumerate() {
            out[(b * d + j) * LANES + l] = *v;
        }
    }
}

/// Number of blocks of a lane layout of dimension `d`.
#[inline(always)]
pub(crate) fn blocks(lanes: &[f64], d: usize) -> usize {
    lanes.len() / (d * LANES).max(1)
}

/// Squared distances from `z` to the points of block `b`.
#[inline(always)]
pub(crate) fn block_dist2(lanes: &[f64], d: usize, b: usize, z: &[f64]) -> [f64; LANES] {
    let block = &lanes[b * d * LANES..(b + 1) * d * LANES];
    let mut acc = [0.0f64; LANES];
    for (zj, c) in z.iter().zip(block.chunks_exact(LANES)) {
        for (a, cl) in acc.iter_mut().zip(c) {
            let t = zj - cl;
            *a += t * t;
        }
    }
    acc
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn block_distances_equal_dist2_bit_for_bit_and_padding_is_far() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let d = 9;
        let n = 3 * LANES + 5;
        let pts: Vec<f64> = (0..n * d).map(|_| rng.random::<f64>() * 4.0 - 2.0).collect();
        let lanes = to_lanes(&pts, d);
        assert_eq!(blocks(&lanes, d), 4);
        let z: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
        for b in 0..4 {
            let acc = block_dist2(&lanes, d, b, &z);
            for (l, v) in acc.iter().enumerate() {
                let i = b * LANES + l;
                if i < n {
                    let want = crate::kmeans::dist2(&z, &pts[i * d..(i + 1) * d]);
                    assert_eq!(v.to_bits(), want.to_bits());
                } else {
                    assert_eq!(*v, f64::INFINITY);
                }
            }
        }
    }
}
