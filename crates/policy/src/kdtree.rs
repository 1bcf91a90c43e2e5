//! A static k-d tree over points (the training samples), for radius queries.
//!
//! The coverage pass of the receptive fields asks, for each new centre, which samples
//! it brings closer; the tree answers without scanning all samples. Queries are
//! allocation-free (an explicit fixed-size stack).

/// Leaves hold at most this many centres.
const LEAF: usize = 8;
/// Depth bound of the explicit query stack (a balanced tree over `K <= 2^60` centres).
const STACK: usize = 128;

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Leaf { start: usize, end: usize },
    Split { dim: usize, value: f64, left: usize, right: usize },
}

/// The tree: node array plus a permutation of the centre indices.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct KdTree {
    nodes: Vec<Node>,
    order: Vec<usize>,
}

impl KdTree {
    /// Builds the tree over `centres` (row-major, `K x d`).
    pub(crate) fn build(centres: &[f64], d: usize) -> Self {
        let k = centres.len() / d.max(1);
        let mut tree = KdTree { nodes: Vec::new(), order: (0..k).collect() };
        if k > 0 {
            tree.build_node(centres, d, 0, k);
        }
        tree
    }

    fn build_node(&mut self, c: &[f64], d: usize, start: usize, end: usize) -> usize {
        let id = self.nodes.len();
        if end - start <= LEAF {
            self.nodes.push(Node::Leaf { start, end });
            return id;
        }
        // Split along the dimension of largest spread, at the median.
        let (mut dim, mut spread) = (0, -1.0);
        for j in 0..d {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &i in &self.order[start..end] {
                lo = lo.min(c[i * d + j]);
                hi = hi.max(c[i * d + j]);
            }
            if hi - lo > spread {
                spread = hi - lo;
                dim = j;
            }
        }
        let mid = start + (end - start) / 2;
        self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            c[a * d + dim].total_cmp(&c[b * d + dim])
        });
        let value = c[self.order[mid] * d + dim];
        self.nodes.push(Node::Leaf { start: 0, end: 0 });
        let left = self.build_node(c, d, start, mid);
        let right = self.build_node(c, d, mid, end);
        self.nodes[id] = Node::Split { dim, value, left, right };
        id
    }

    /// The point indices in leaf order (neighbours in the tree are neighbours here).
    pub(crate) fn order(&self) -> &[usize] {
        &self.order
    }

    /// Calls `f(index, squared distance)` for every centre within squared distance `r2`
    /// of `z`.
    #[inline]
    pub(crate) fn within(
        &self,
        centres: &[f64],
        d: usize,
        z: &[f64],
        r2: f64,
        mut f: impl FnMut(usize, f64),
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0usize; STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            match self.nodes[stack[top]] {
                Node::Leaf { start, end } => {
                    for &i in &self.order[start..end] {
                        let v = crate::kmeans::dist2(z, &centres[i * d..(i + 1) * d]);
                        if v < r2 {
                            f(i, v);
                        }
                    }
                }
                Node::Split { dim, value, left, right } => {
                    let diff = z[dim] - value;
                    let (near, far) = if diff < 0.0 { (left, right) } else { (right, left) };
                    if diff * diff < r2 && top < STACK {
                        stack[top] = far;
                        top += 1;
                    }
                    if top < STACK {
                        stack[top] = near;
                        top += 1;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn radius_query_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let d = 4;
        let c: Vec<f64> = (0..300 * d).map(|_| rng.random::<f64>()).collect();
        let tree = KdTree::build(&c, d);
        for _ in 0..50 {
            let z: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
            let mut got = Vec::new();
            tree.within(&c, d, &z, 0.09, |i, _| got.push(i));
            got.sort_unstable();
            let want: Vec<usize> = (0..300)
                .filter(|&i| crate::kmeans::dist2(&z, &c[i * d..(i + 1) * d]) < 0.09)
                .collect();
            assert_eq!(got, want);
        }
    }
}
