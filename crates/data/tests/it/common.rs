//! Shared generators and helpers.

use nullspace_data::{Dataset, Matrix, Metadata, Stack};
use proptest::prelude::*;

/// Finite f64s of every class, including subnormals, signed zeros and extremes.
pub fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0f64..10.0,
        1 => prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(-0.0),
    ]
}

fn matrix(rows: usize, cols: usize) -> impl Strategy<Value = Matrix> {
    prop::collection::vec(finite(), rows * cols)
        .prop_map(move |v| Matrix::new(rows, cols, v).unwrap())
}

fn stack(len: usize, rows: usize, cols: usize) -> impl Strategy<Value = Stack> {
    prop::collection::vec(finite(), len * rows * cols)
        .prop_map(move |v| Stack::new(len, rows, cols, v).unwrap())
}

fn metadata() -> impl Strategy<Value = Metadata> {
    (any::<u32>(), ".{0,12}", prop::option::of(any::<u64>()), prop::option::of(".{0,20}")).prop_map(
        |(version, generator, seed, config)| Metadata { version, generator, seed, config },
    )
}

/// Valid data sets of random shapes, each optional array independently absent or present.
pub fn dataset() -> impl Strategy<Value = Dataset> {
    (0usize..6, 1usize..4, 1usize..4, 1usize..4, 1usize..4, 1i64..4).prop_flat_map(
        |(n, sn, q, t, s, groups)| {
            let opt = move || prop::option::of(matrix(n, q));
            (
                (
                    matrix(n, sn),
                    matrix(n, q),
                    prop::option::of(stack(n, t, q)),
                    prop::option::of(prop::collection::vec(finite(), n)),
                ),
                prop::option::of(prop::collection::vec(0..groups, n)),
                (opt(), opt(), opt(), opt(), opt()),
                prop::option::of(stack(groups as usize, s, t)),
                metadata(),
            )
                .prop_map(
                    |(
                        (x, u, jacobian, t),
                        group,
                        (pi, ns_u, u_obs, ts_u, pi_hat),
                        lambda,
                        meta,
                    )| {
                        Dataset {
                            x,
                            u,
                            jacobian,
                            t,
                            group,
                            pi,
                            ns_u,
                            lambda,
                            u_obs,
                            ts_u,
                            pi_hat,
                            meta,
                        }
                    },
                )
        },
    )
}

/// Equality down to the bit pattern of every float (`-0.0` differs from `0.0`).
pub fn bitwise_eq(a: &Dataset, b: &Dataset) -> bool {
    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }
    fn m(a: &Option<Matrix>, b: &Option<Matrix>) -> bool {
        match (a, b) {
            (None, None) => true,
            (Some(a), Some(b)) => {
                a.shape() == b.shape() && bits(a.as_slice()) == bits(b.as_slice())
            }
            _ => false,
        }
    }
    a.x.shape() == b.x.shape()
        && bits(a.x.as_slice()) == bits(b.x.as_slice())
        && a.u.shape() == b.u.shape()
        && bits(a.u.as_slice()) == bits(b.u.as_slice())
        && a.jacobian.as_ref().map(|j| j.shape()) == b.jacobian.as_ref().map(|j| j.shape())
        && a.jacobian.as_ref().map(|j| bits(j.as_slice()))
            == b.jacobian.as_ref().map(|j| bits(j.as_slice()))
        && a.t.as_ref().map(|t| bits(t)) == b.t.as_ref().map(|t| bits(t))
        && a.group == b.group
        && m(&a.pi, &b.pi)
        && m(&a.ns_u, &b.ns_u)
        && m(&a.u_obs, &b.u_obs)
        && m(&a.ts_u, &b.ts_u)
        && m(&a.pi_hat, &b.pi_hat)
        && a.lambda.as_ref().map(|l| (l.shape(), bits(l.as_slice())))
            == b.lambda.as_ref().map(|l| (l.shape(), bits(l.as_slice())))
        && a.meta == b.meta
}

/// `got` equals `orig` except that some optional arrays may have vanished.
pub fn equal_or_lost_optional(orig: &Dataset, got: &Dataset) -> bool {
    let mut o = orig.clone();
    if got.group.is_none() {
        o.group = None;
    }
    for (slot, present) in [
        (&mut o.pi, got.pi.is_some()),
        (&mut o.ns_u, got.ns_u.is_some()),
        (&mut o.u_obs, got.u_obs.is_some()),
        (&mut o.ts_u, got.ts_u.is_some()),
        (&mut o.pi_hat, got.pi_hat.is_some()),
    ] {
        if !present {
            *slot = None;
        }
    }
    if got.lambda.is_none() {
        o.lambda = None;
    }
    if got.jacobian.is_none() {
        o.jacobian = None;
    }
    if got.t.is_none() {
        o.t = None;
    }
    if got.meta == Metadata::default() {
        o.meta = Metadata::default();
    }
    bitwise_eq(&o, got)
}

/// A small fixed data set: 4 samples, n = 2, q = 3, t = 2, two groups, everything present.
pub fn fixture() -> Dataset {
    let n = 4;
    let seq = |len: usize, k: f64| (0..len).map(|i| (i as f64 + 1.0) * k).collect::<Vec<_>>();
    let mq = |k: f64| Some(Matrix::new(n, 3, seq(n * 3, k)).unwrap());
    Dataset {
        x: Matrix::new(n, 2, seq(n * 2, 0.5)).unwrap(),
        u: Matrix::new(n, 3, seq(n * 3, 0.25)).unwrap(),
        jacobian: Some(Stack::new(n, 2, 3, seq(n * 6, -0.125)).unwrap()),
        t: Some(seq(n, 0.01)),
        group: Some(vec![0, 1, 1, 0]),
        pi: mq(1.0),
        ns_u: mq(2.0),
        lambda: Some(Stack::new(2, 1, 2, vec![1.0, 0.0, 0.0, 1.0]).unwrap()),
        u_obs: mq(3.0),
        ts_u: mq(4.0),
        pi_hat: mq(5.0),
        meta: Metadata {
            version: 1,
            generator: "fixture".into(),
            seed: Some(42),
            config: Some(r#"{"radius": 0.04}"#.into()),
        },
    }
}
