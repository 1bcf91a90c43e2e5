//! A static k-d tree over points: the training samples of the coverage pass, and the
//! centres of the receptive fields (whose leaf order groups the centres of the distance
//! scans).
//!
//! The coverage pass of the receptive fields asks, for each new centre, which samples
//! it brings closer; the tree answers without scanning all samples, skipping the subtrees
//! whose samples are all nearer to a centre already than the new one can be.

/// Leaves hold at most this many points. The recursion of [`KdTree::lower`] is as deep as
/// the tree, which is balanced (median splits): about `log2(N / LEAF)` levels.
const LEAF: usize = 8;

#[derive(Debug, Clone, PartialEq)]
enum Node {
    Leaf { start: usize, end: usize },
    Split { dim: usize, value: f64, left: usize, right: usize },
}

/// The tree: node array plus a permutation of the point indices, the points in that
/// order, and each node's bounding box.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct KdTree {
    nodes: Vec<Node>,
    order: Vec<usize>,
    /// The points in leaf order (row-major), so that a leaf reads contiguous memory.
    sorted: Vec<f64>,
    /// Per node, the lower then the upper corner of its points' bounding box (`2 d`).
    boxes: Vec<f64>,
    d: usize,
}

impl KdTree {
    /// Builds the tree over `centres` (row-major, `K x d`).
    pub(crate) fn build(centres: &[f64], d: usize) -> Self {
        let k = centres.len() / d.max(1);
        let mut tree = KdTree {
            nodes: Vec::new(),
            order: (0..k).collect(),
            sorted: Vec::new(),
            boxes: Vec::new(),
            d,
        };
        if k > 0 {
            tree.build_node(centres, d, 0, k);
        }
        tree.sorted =
            tree.order.iter().flat_map(|&i| centres[i * d..(i + 1) * d].to_vec()).collect();
        let mut boxes = vec![0.0; tree.nodes.len() * 2 * d];
        for id in 0..tree.nodes.len() {
            let (start, end) = tree.span(id);
            let (lo, hi) = boxes[id * 2 * d..(id + 1) * 2 * d].split_at_mut(d);
            lo.fill(f64::INFINITY);
            hi.fill(f64::NEG_INFINITY);
            for p in tree.sorted[start * d..end * d].chunks_exact(d) {
                for j in 0..d {
                    lo[j] = lo[j].min(p[j]);
                    hi[j] = hi[j].max(p[j]);
                }
            }
        }
        tree.boxes = boxes;
        tree
    }

    /// The slots `start..end` of node `id`'s points (a node's points are contiguous in
    /// leaf order: the leftmost leaf's start to the rightmost leaf's end).
    fn span(&self, id: usize) -> (usize, usize) {
        match self.nodes[id] {
            Node::Leaf { start, end } => (start, end),
            Node::Split { left, right, .. } => (self.span(left).0, self.span(right).1),
        }
    }

    /// Squared distance from `z` to node `id`'s bounding box: a lower bound on the squared
    /// distance to each of its points.
    #[inline]
    fn gap2(&self, id: usize, z: &[f64]) -> f64 {
        let d = self.d;
        let (lo, hi) = self.boxes[id * 2 * d..(id + 1) * 2 * d].split_at(d);
        let mut g2 = 0.0;
        for j in 0..d {
            let g = (lo[j] - z[j]).max(z[j] - hi[j]).max(0.0);
            g2 += g * g;
        }
        g2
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

    /// Per node, the largest `near` over its points: the bounds of [`KdTree::lower`].
    pub(crate) fn maxima(&self, near: &[f64]) -> Vec<f64> {
        let mut bound = vec![0.0; self.nodes.len()];
        if !self.nodes.is_empty() {
            self.maximum_of(0, near, &mut bound);
        }
        bound
    }

    fn maximum_of(&self, id: usize, near: &[f64], bound: &mut [f64]) -> f64 {
        let v = match self.nodes[id] {
            Node::Leaf { start, end } => {
                self.order[start..end].iter().map(|&i| near[i]).fold(0.0, f64::max)
            }
            Node::Split { left, right, .. } => {
                self.maximum_of(left, near, bound).max(self.maximum_of(right, near, bound))
            }
        };
        bound[id] = v;
        v
    }

    /// Lowers `near[i]` to `|z - p_i|^2` for every point that is closer to `z` than
    /// `near[i]`, calling `f(i, v)` for each, where `bound` holds per node an upper bound
    /// on `near` over its points ([`KdTree::maxima`]; kept valid here). A subtree is
    /// skipped when its bounding box is farther from `z` than its bound: no point of it
    /// can change (the margin covers the rounding of the distances, so the result is that
    /// of a full pass bit for bit).
    pub(crate) fn lower(
        &self,
        z: &[f64],
        near: &mut [f64],
        bound: &mut [f64],
        f: &mut impl FnMut(usize, f64),
    ) {
        if !self.nodes.is_empty() && !self.beyond(0, z, bound) {
            self.lower_node(0, z, near, bound, f);
        }
    }

    /// Whether no point of node `id` can come closer to `z` than its bound.
    #[inline]
    fn beyond(&self, id: usize, z: &[f64], bound: &[f64]) -> bool {
        self.gap2(id, z) > bound[id] * (1.0 + 1e-9)
    }

    fn lower_node(
        &self,
        id: usize,
        z: &[f64],
        near: &mut [f64],
        bound: &mut [f64],
        f: &mut impl FnMut(usize, f64),
    ) -> f64 {
        let d = self.d;
        let v = match self.nodes[id] {
            Node::Leaf { start, end } => {
                let mut top = 0.0f64;
                let points = self.sorted[start * d..end * d].chunks_exact(d);
                for (&i, p) in self.order[start..end].iter().zip(points) {
                    let v = crate::kmeans::dist2(z, p);
                    if v < near[i] {
                        near[i] = v;
                        f(i, v);
                    }
                    top = top.max(near[i]);
                }
                top
            }
            Node::Split { dim, value, left, right } => {
                let diff = z[dim] - value;
                let (first, second) = if diff < 0.0 { (left, right) } else { (right, left) };
                let a = if self.beyond(first, z, bound) {
                    bound[first]
                } else {
                    self.lower_node(first, z, near, bound, f)
                };
                let b = if self.beyond(second, z, bound) {
                    bound[second]
                } else {
                    self.lower_node(second, z, near, bound, f)
                };
                a.max(b)
            }
        };
        bound[id] = v;
        v
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn lowering_matches_a_full_pass_and_keeps_the_bounds() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let d = 4;
        let c: Vec<f64> = (0..300 * d).map(|_| rng.random::<f64>()).collect();
        let tree = KdTree::build(&c, d);
        let mut near = vec![f64::INFINITY; 300];
        near.iter_mut().step_by(7).for_each(|v| *v = 0.2);
        let mut want = near.clone();
        let mut bound = tree.maxima(&near);
        for _ in 0..50 {
            let z: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
            let mut changed = Vec::new();
            tree.lower(&z, &mut near, &mut bound, &mut |i, v| changed.push((i, v)));
            changed.sort_by_key(|&(i, _)| i);
            let mut expect = Vec::new();
            for (i, w) in want.iter_mut().enumerate() {
                let v = crate::kmeans::dist2(&z, &c[i * d..(i + 1) * d]);
                if v < *w {
                    *w = v;
                    expect.push((i, v));
                }
            }
            assert_eq!(changed, expect);
            assert_eq!(near, want);
            // Every bound still covers its subtree: the root's is the largest `near`.
            assert!(bound[0] >= near.iter().copied().fold(0.0, f64::max));
        }
    }
}
