//! The shipped robot models and their Denavit-Hartenberg tables (`docs/kinematics.md` lists them).

use std::f64::consts::FRAC_PI_2;
use std::sync::OnceLock;

use crate::{Chain, Error, Pose};

/// The URDF text of the KUKA LBR iiwa 7 R800 model (`models/kuka_iiwa7_r800.urdf`).
pub const IIWA7_URDF: &str = include_str!("../models/kuka_iiwa7_r800.urdf");
/// The URDF text of the KUKA LWR 4 model (`models/kuka_lwr4.urdf`).
pub const LWR4_URDF: &str = include_str!("../models/kuka_lwr4.urdf");

/// One row of a standard Denavit-Hartenberg table with `theta = q`:
/// `T_i = Rz(q_i) Tz(d) Tx(a) Rx(alpha)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhRow {
    /// Link length `a` (m).
    pub a: f64,
    /// Link twist `alpha` (rad).
    pub alpha: f64,
    /// Link offset `d` (m).
    pub d: f64,
}

const fn row(alpha: f64, d: f64) -> DhRow {
    DhRow { a: 0.0, alpha, d }
}

/// The iiwa 7 R800 table; the product ends at the flange.
pub const IIWA7_DH: [DhRow; 7] = [
    row(-FRAC_PI_2, 0.34),
    row(FRAC_PI_2, 0.0),
    row(FRAC_PI_2, 0.40),
    row(-FRAC_PI_2, 0.0),
    row(-FRAC_PI_2, 0.40),
    row(FRAC_PI_2, 0.0),
    row(0.0, 0.126),
];

/// The LWR 4 table; the product ends at the flange.
pub const LWR4_DH: [DhRow; 7] = [
    row(FRAC_PI_2, 0.3105),
    row(-FRAC_PI_2, 0.0),
    row(-FRAC_PI_2, 0.40),
    row(FRAC_PI_2, 0.0),
    row(FRAC_PI_2, 0.39),
    row(-FRAC_PI_2, 0.0),
    row(0.0, 0.078),
];

/// The pose of the last DH frame: the product of the 4 x 4 DH matrices, multiplied out
/// naively. It shares no code with [`Chain`] and serves as an independent reference.
///
/// # Errors
/// [`Error::ConfigurationLength`] if `q` and `table` differ in length,
/// [`Error::NonFiniteConfiguration`] for a NaN or infinite entry.
pub fn dh_forward(table: &[DhRow], q: &[f64]) -> Result<Pose, Error> {
    if q.len() != table.len() {
        return Err(Error::ConfigurationLength { expected: table.len(), found: q.len() });
    }
    if let Some(index) = q.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFiniteConfiguration { index, value: q[index] });
    }
    let mut t = [[0.0; 4]; 4];
    for (i, ti) in t.iter_mut().enumerate() {
        ti[i] = 1.0;
    }
    for (dh, &theta) in table.iter().zip(q) {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = dh.alpha.sin_cos();
        let link = [
            [ct, -st * ca, st * sa, dh.a * ct],
            [st, ct * ca, -ct * sa, dh.a * st],
            [0.0, sa, ca, dh.d],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut next = [[0.0; 4]; 4];
        for (r, next_row) in next.iter_mut().enumerate() {
            for (c, entry) in next_row.iter_mut().enumerate() {
                *entry = (0..4).map(|k| t[r][k] * link[k][c]).sum();
            }
        }
        t = next;
    }
    Ok(Pose {
        rotation: [
            [t[0][0], t[0][1], t[0][2]],
            [t[1][0], t[1][1], t[1][2]],
            [t[2][0], t[2][1], t[2][2]],
        ],
        position: [t[0][3], t[1][3], t[2][3]],
    })
}

/// Parses a shipped model once per process; later calls clone it.
fn shipped(cell: &'static OnceLock<Chain>, xml: &'static str, what: &str) -> Chain {
    cell.get_or_init(|| {
        // The text is compiled in and `tests` parse it: failing here is a bug in this
        // crate, not bad user input, so a panic with a message is the honest outcome.
        #[allow(clippy::expect_used)]
        Chain::from_urdf_str(xml).expect(what)
    })
    .clone()
}

impl Chain {
    /// The KUKA LBR iiwa 7 R800 (7 revolute joints, `iiwa7_link_0` to `iiwa7_flange`),
    /// matching [`IIWA7_DH`].
    pub fn iiwa7() -> Chain {
        static CELL: OnceLock<Chain> = OnceLock::new();
        shipped(&CELL, IIWA7_URDF, "the shipped iiwa7 URDF is valid")
    }

    /// The KUKA LWR 4 (7 revolute joints, `lwr4_link_0` to `lwr4_flange`), matching
    /// [`LWR4_DH`].
    pub fn lwr4() -> Chain {
        static CELL: OnceLock<Chain> = OnceLock::new();
        shipped(&CELL, LWR4_URDF, "the shipped lwr4 URDF is valid")
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn shipped_models_parse_with_seven_limited_joints() {
        for (chain, vel0) in [(Chain::iiwa7(), 98.0f64), (Chain::lwr4(), 110.0)] {
            assert_eq!(chain.dof(), 7);
            let l = chain.joints()[0].limits.unwrap();
            assert_eq!(l.upper, 170f64.to_radians());
            assert_eq!(l.lower, -170f64.to_radians());
            assert_eq!(l.velocity, vel0.to_radians());
        }
        assert_eq!(Chain::iiwa7().tip_link(), "iiwa7_flange");
        assert_eq!(Chain::lwr4().base_link(), "lwr4_link_0");
    }

    #[test]
    fn dh_forward_at_zero_is_straight_up() {
        let pose = dh_forward(&IIWA7_DH, &[0.0; 7]).unwrap();
        let height: f64 = IIWA7_DH.iter().map(|r| r.d).sum();
        assert!((pose.position[2] - height).abs() < 1e-15);
        assert!(pose.position[0].abs() < 1e-15 && pose.position[1].abs() < 1e-15);
    }
}
