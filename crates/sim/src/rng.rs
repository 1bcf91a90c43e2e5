//! Seed streams: every episode, configuration and constraint set draws from its own
//! ChaCha8 stream derived from the master seed, so results do not depend on the order in
//! which threads run the episodes.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub(crate) use nullspace_data::derive_seed;

/// What a stream is used for; the domain separates streams with equal indices.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Domain {
    /// Normal of constraint set `g`.
    Normal = 0,
    /// Shared start configuration `c` (and its centre direction).
    Configuration = 1,
    /// Episode `(g, c)`: redraws and noise.
    Episode = 2,
    /// Person-like demonstration `(orientation, repeat)`: redraws, drifts, encoder noise.
    Demonstration = 3,
    /// Residual task part of trajectory `e` added to wiping data.
    Residual = 4,
    /// The 2-D toy benchmark (one stream for the whole set).
    Toy = 5,
    /// Planar-arm benchmark trajectory `g`.
    Planar = 6,
    /// Reaching demonstration `d`: start, target, redraws and noise.
    Reaching = 7,
}

pub(crate) fn stream(seed: u64, domain: Domain, a: u64, b: u64) -> ChaCha8Rng {
    let s = derive_seed(derive_seed(derive_seed(seed, domain as u64), a), b);
    ChaCha8Rng::seed_from_u64(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_distinct_and_reproducible() {
        let mut seen = std::collections::BTreeSet::new();
        for d in [
            Domain::Normal,
            Domain::Configuration,
            Domain::Episode,
            Domain::Demonstration,
            Domain::Residual,
            Domain::Toy,
            Domain::Planar,
            Domain::Reaching,
        ] {
            for a in 0..10 {
                for b in 0..10 {
                    let x: u64 = stream(7, d, a, b).random();
                    assert!(seen.insert(x));
                    assert_eq!(x, stream(7, d, a, b).random::<u64>());
                }
            }
        }
    }

    #[test]
    fn matches_the_workspace_formula() {
        // Reference values computed independently (Python, 64-bit wrapping arithmetic).
        assert_eq!(derive_seed(1, 0), 0xe4d9_7177_1b65_2c20);
        assert_eq!(derive_seed(7, 3), 0x6d1d_b36c_cba9_82d2);
    }
}
