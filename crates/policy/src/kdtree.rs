//! A static k-d tree over the receptive-field centres, for radius queries.
//!
//! Every sample only needs the few local models whose weight is not negligible; the tree
//! finds them without scanning all `K` centres. Queries are allocation-free (an explicit
//! fixed-size stack), so prediction stays allocation-free.

use serde::{Deserialize, Serialize};

/// Leaves hold at most this many centres.
const LEAF: usize = 8;
/// Depth bound of the explicit query stack (a balanced tree over `K <= 2^60` centres).
const STACK: usize = 128;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Node {
    Leaf { start: usize, end: usize },
    Split { dim: usize, value: f64, left: usize, right: usize },
}

/// The tree: node array plus a permutation of the centre indices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

    /// Checks the structure read from a file: indices in range, a permutation.
    pub(crate) fn validate(&self, k: usize, d: usize) -> Result<(), String> {
        if self.order.len() != k {
            return Err(format!("tree indexes {} centres, policy has {k}", self.order.len()));
        }
        let mut seen = vec![false; k];
        for &i in &self.order {
            if i >= k || seen[i] {
                return Err("tree order is not a permutation".into());
            }
            seen[i] = true;
        }
        if k > 0 && self.nodes.is_empty() {
            return Err("empty tree".into());
        }
        for node in &self.nodes {
            match *node {
                Node::Leaf { start, end } if start > end || end > k => {
                    return Err("tree leaf out of range".into())
                }
                Node::Split { dim, left, right, value, .. }
                    if dim >= d
                        || left >= self.nodes.len()
                        || right >= self.nodes.len()
                        || !value.is_finite() =>
                {
                    return Err("tree split out of range".into())
                }
                _ => {}
            }
        }
        // Children always come after their parent when built; require it, which rules out
        // cycles in a hand-crafted file.
        for (id, node) in self.nodes.iter().enumerate() {
            if let Node::Split { left, right, .. } = *node {
                if left <= id || right <= id {
                    return Err("tree child precedes parent".into());
                }
            }
        }
        Ok(())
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
        tree.validate(300, d).unwrap();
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
