//! Both formats give back exactly what was written.

use nullspace_data::{from_bin_bytes, from_npz_bytes, read, to_bin_bytes, to_npz_bytes, write};
use proptest::prelude::*;

use crate::common::{bitwise_eq, dataset, fixture};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn npz_round_trips(d in dataset()) {
        let back = from_npz_bytes(&to_npz_bytes(&d).unwrap()).unwrap();
        prop_assert!(bitwise_eq(&d, &back), "{d:?}\n!=\n{back:?}");
    }

    #[test]
    fn bin_round_trips(d in dataset()) {
        let back = from_bin_bytes(&to_bin_bytes(&d).unwrap()).unwrap();
        prop_assert!(bitwise_eq(&d, &back), "{d:?}\n!=\n{back:?}");
    }

    #[test]
    fn subset_of_valid_is_valid(d in dataset(), picks in prop::collection::vec(any::<prop::sample::Index>(), 0..8)) {
        prop_assume!(!d.is_empty());
        let idx: Vec<usize> = picks.iter().map(|p| p.index(d.len())).collect();
        let s = d.subset(&idx);
        prop_assert!(s.validate().is_ok());
        prop_assert_eq!(s.len(), idx.len());
        for (k, &i) in idx.iter().enumerate() {
            prop_assert_eq!(s.x.row(k), d.x.row(i));
            prop_assert_eq!(s.jacobian.as_ref().map(|j| j.matrix(k)), d.jacobian.as_ref().map(|j| j.matrix(i)));
            prop_assert_eq!(s.t.as_ref().map(|t| t[k].to_bits()), d.t.as_ref().map(|t| t[i].to_bits()));
            prop_assert_eq!(s.group_of(k), d.group_of(i));
        }
    }

    #[test]
    fn groups_partition_the_samples(d in dataset()) {
        let mut all: Vec<usize> = d.groups().iter().flat_map(|&g| d.indices_of_group(g)).collect();
        all.sort_unstable();
        prop_assert_eq!(all, (0..d.len()).collect::<Vec<_>>());
        let g = d.groups();
        prop_assert!(g.windows(2).all(|w| w[0] < w[1]));
    }
}

#[test]
fn files_round_trip_and_are_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let d = fixture();
    for name in ["a.npz", "a.bin", "UPPER.NPZ"] {
        let p = dir.path().join(name);
        write(&p, &d).unwrap();
        let first = std::fs::read(&p).unwrap();
        assert!(bitwise_eq(&read(&p).unwrap(), &d), "{name}");
        // Same data, same bytes (no timestamps in the archive).
        write(&p, &d).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), first, "{name}");
    }
}
