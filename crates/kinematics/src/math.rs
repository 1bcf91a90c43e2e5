//! Small fixed-size 3-D algebra: rotations as row-major `[[f64; 3]; 3]`, rigid transforms.
//!
//! Seven joints need a few hundred flops; a general matrix library would only add
//! indirection, so the hot path uses plain arrays the compiler keeps in registers.

// Index loops over 0..3 state the matrix formulas directly; the compiler unrolls them.
#![allow(clippy::needless_range_loop)]

/// A 3 x 3 matrix, row-major: `m[row][col]`.
pub(crate) type Mat3 = [[f64; 3]; 3];
/// A 3-vector.
pub(crate) type Vec3 = [f64; 3];

pub(crate) const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A rigid transform `x -> rotation * x + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rigid {
    pub(crate) rotation: Mat3,
    pub(crate) translation: Vec3,
}

impl Rigid {
    pub(crate) const IDENTITY: Rigid = Rigid { rotation: IDENTITY, translation: [0.0; 3] };

    /// `self * other`: first `other`, then `self`.
    #[inline(always)]
    pub(crate) fn compose(&self, other: &Rigid) -> Rigid {
        let t = mat_vec(&self.rotation, &other.translation);
        Rigid {
            rotation: mat_mul(&self.rotation, &other.rotation),
            translation: add(&t, &self.translation),
        }
    }

    /// The URDF `<origin xyz rpy>` transform: `Trans(xyz) * Rz(yaw) Ry(pitch) Rx(roll)`.
    pub(crate) fn from_xyz_rpy(xyz: Vec3, rpy: Vec3) -> Rigid {
        Rigid { rotation: rpy_to_matrix(rpy), translation: xyz }
    }
}

#[inline(always)]
pub(crate) fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

#[inline(always)]
pub(crate) fn mat_vec(a: &Mat3, v: &Vec3) -> Vec3 {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

pub(crate) fn transpose(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

#[inline(always)]
pub(crate) fn add(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
pub(crate) fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
pub(crate) fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub(crate) fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: &Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// `Rz(yaw) Ry(pitch) Rx(roll)`, the URDF (fixed-axis XYZ) convention.
pub(crate) fn rpy_to_matrix([roll, pitch, yaw]: Vec3) -> Mat3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// A rotation `C` whose third column is the unit vector `axis`: `C e_z = axis`.
///
/// Used to rewrite every joint as a motion about (or along) its local z axis:
/// `Rot(axis, q) = C Rz(q) C^T`. Axes along a coordinate direction give a signed
/// permutation matrix, so models written with `axis="0 0 1"` (every DH-style model)
/// stay bit-exact.
pub(crate) fn frame_with_z_along(axis: &Vec3) -> Mat3 {
    if *axis == [0.0, 0.0, 1.0] {
        return IDENTITY;
    }
    if *axis == [0.0, 0.0, -1.0] {
        return [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    }
    // Helper direction: the coordinate axis least aligned with `axis`.
    let abs = axis.map(f64::abs);
    let k = if abs[0] <= abs[1] && abs[0] <= abs[2] {
        0
    } else if abs[1] <= abs[2] {
        1
    } else {
        2
    };
    let mut h = [0.0; 3];
    h[k] = 1.0;
    let proj = dot(&h, axis);
    let x = sub(&h, &axis.map(|a| a * proj));
    let nx = norm(&x);
    let x = x.map(|v| v / nx);
    let y = cross(axis, &x);
    [[x[0], y[0], axis[0]], [x[1], y[1], axis[1]], [x[2], y[2], axis[2]]]
}

/// A frame in column form: its axes x, y, z and its origin, in base coordinates.
///
/// Columns, because every operation of the hot path moves whole axes: an elementary
/// rotation mixes two of them and a permutation only reorders them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Frame {
    pub(crate) axes: [Vec3; 3],
    pub(crate) origin: Vec3,
}

impl Frame {
    pub(crate) const IDENTITY: Frame =
        Frame { axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], origin: [0.0; 3] };

    /// `self = self * fixed`.
    #[inline(always)]
    pub(crate) fn then(&mut self, fixed: &Fixed) {
        let a = self.axes;
        match fixed.translation {
            Translation::Zero => {}
            Translation::AlongZ(d) => {
                for k in 0..3 {
                    self.origin[k] += a[2][k] * d;
                }
            }
            Translation::General(t) => {
                for k in 0..3 {
                    self.origin[k] += a[0][k] * t[0] + a[1][k] * t[1] + a[2][k] * t[2];
                }
            }
        }
        match fixed.rotation {
            FixedRotation::Identity => {}
            // Loops rather than `array::map`, which is not inlined into code compiled
            // for another instruction set (the AVX2 path of the Jacobians).
            FixedRotation::QuarterTurnX { sign } => {
                let [_, y, z] = a;
                for k in 0..3 {
                    self.axes[1][k] = z[k] * sign;
                    self.axes[2][k] = -y[k] * sign;
                }
            }
            FixedRotation::Permutation { source, sign } => {
                // A match, not `a[source[j]]`: indexing with a runtime value would keep
                // the whole frame in memory instead of registers on every path.
                let pick = |k: usize| match k {
                    0 => a[0],
                    1 => a[1],
                    _ => a[2],
                };
                for j in 0..3 {
                    let column = pick(source[j]);
                    for k in 0..3 {
                        self.axes[j][k] = column[k] * sign[j];
                    }
                }
            }
            FixedRotation::General(m) => {
                for j in 0..3 {
                    for k in 0..3 {
                        self.axes[j][k] = a[0][k] * m[0][j] + a[1][k] * m[1][j] + a[2][k] * m[2][j];
                    }
                }
            }
        }
    }

    /// `self = self * Rz(q)` given `(sin q, cos q)`: `x' = c x + s y`, `y' = c y - s x`.
    #[inline(always)]
    pub(crate) fn rotate_z(&mut self, s: f64, c: f64) {
        let [x, y, _] = self.axes;
        for k in 0..3 {
            self.axes[0][k] = c * x[k] + s * y[k];
            self.axes[1][k] = c * y[k] - s * x[k];
        }
    }

    /// `self = self * Tz(q)`.
    #[inline(always)]
    pub(crate) fn translate_z(&mut self, q: f64) {
        for k in 0..3 {
            self.origin[k] += q * self.axes[2][k];
        }
    }

    pub(crate) fn to_rigid(self) -> Rigid {
        let [x, y, z] = self.axes;
        Rigid {
            rotation: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]],
            translation: self.origin,
        }
    }
}

/// A constant rigid transform, prepared for right-multiplying a [`Frame`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Fixed {
    rotation: FixedRotation,
    translation: Translation,
}

/// The translation of a [`Fixed`], by the work it needs (DH offsets are along z).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Translation {
    Zero,
    AlongZ(f64),
    General(Vec3),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum FixedRotation {
    Identity,
    /// `Rx(sign * pi/2)`, the twist of almost every DH-style joint: `y' = sign z`,
    /// `z' = -sign y`. Its own variant so the axes stay in registers.
    QuarterTurnX {
        sign: f64,
    },
    /// Column `j` of the product is `sign[j]` times column `source[j]` of the frame.
    Permutation {
        source: [usize; 3],
        sign: [f64; 3],
    },
    General(Mat3),
}

/// Entries this close to 0 or +-1 in a fixed rotation are taken as exact.
///
/// `rpy="1.5707963267948966 0 0"` means a quarter turn, but `cos` of that double is
/// 6.1e-17, not 0. Reading such matrices as the signed permutations they were meant to
/// be changes the model by less than 1e-15 and turns a 27-multiplication product into
/// a reordering of axes, which is most of the speed on DH-style models.
const SNAP: f64 = 1e-15;

impl Fixed {
    pub(crate) fn new(t: &Rigid) -> Fixed {
        let translation = match t.translation {
            [0.0, 0.0, 0.0] => Translation::Zero,
            [0.0, 0.0, d] => Translation::AlongZ(d),
            general => Translation::General(general),
        };
        Fixed {
            rotation: Self::permutation(&t.rotation).unwrap_or(FixedRotation::General(t.rotation)),
            translation,
        }
    }

    /// The signed permutation `m` is within [`SNAP`] of, if any.
    fn permutation(m: &Mat3) -> Option<FixedRotation> {
        let mut source = [usize::MAX; 3];
        let mut sign = [0.0; 3];
        for j in 0..3 {
            for k in 0..3 {
                let v = m[k][j];
                if (v.abs() - 1.0).abs() <= SNAP {
                    if source[j] != usize::MAX {
                        return None;
                    }
                    source[j] = k;
                    sign[j] = v.signum();
                } else if v.abs() > SNAP {
                    return None;
                }
            }
        }
        let distinct = source[0] != source[1] && source[1] != source[2] && source[0] != source[2];
        if !(source.iter().all(|&k| k < 3) && distinct) {
            return None;
        }
        Some(match (source, sign) {
            ([0, 1, 2], [1.0, 1.0, 1.0]) => FixedRotation::Identity,
            ([0, 2, 1], [1.0, s, t]) if s == -t => FixedRotation::QuarterTurnX { sign: s },
            _ => FixedRotation::Permutation { source, sign },
        })
    }
}

/// `(sin x, cos x)` to within about one ulp, several times faster than `f64::sin_cos`.
///
/// Seven joint angles per evaluation made the libm calls the largest cost of the whole
/// forward pass. This is the classic fdlibm scheme: reduce by `n pi/2` with a two-part
/// Cody-Waite constant, then the fdlibm minimax kernels on `[-pi/4, pi/4]` (absolute
/// error below 2^-58 before rounding). Arguments beyond `1e5` (never a joint angle in
/// practice) and non-finite ones go to the standard library.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() > REDUCTION_LIMIT {
        return x.sin_cos();
    }
    reduced_sin_cos(x)
}

/// [`sin_cos`] of every entry, in a branch-free loop the compiler can vectorise.
#[inline(always)]
pub(crate) fn sin_cos_array<const N: usize>(x: &[f64; N]) -> ([f64; N], [f64; N]) {
    let mut s = [0.0; N];
    let mut c = [0.0; N];
    if x.iter().all(|v| v.abs() <= REDUCTION_LIMIT) {
        if N <= 8 {
            // Padded to eight lanes (two AVX2 registers, no scalar tail for N = 6 or 7).
            let mut xp = [0.0; 8];
            xp[..N].copy_from_slice(x);
            let (mut sp, mut cp) = ([0.0; 8], [0.0; 8]);
            for i in 0..8 {
                (sp[i], cp[i]) = reduced_sin_cos(xp[i]);
            }
            s.copy_from_slice(&sp[..N]);
            c.copy_from_slice(&cp[..N]);
            return (s, c);
        }
        for i in 0..N {
            (s[i], c[i]) = reduced_sin_cos(x[i]);
        }
    } else {
        for i in 0..N {
            (s[i], c[i]) = x[i].sin_cos();
        }
    }
    (s, c)
}

/// Largest argument of the fast path: `n pi/2` below is exact for `|n| < 2^20`.
const REDUCTION_LIMIT: f64 = 1e5;

/// The fast path of [`sin_cos`], for `|x| <= REDUCTION_LIMIT`.
#[inline(always)]
fn reduced_sin_cos(x: f64) -> (f64, f64) {
    // pi/2 = PIO2_1 + PIO2_1T; PIO2_1 has 33 significant bits, so n * PIO2_1 is exact.
    const PIO2_1: f64 = 1.5707963267341256;
    const PIO2_1T: f64 = 6.077100506506192e-11;
    // Adding 1.5 * 2^52 rounds to an integer held in the low mantissa bits: no
    // float-to-int conversion, which SSE2 has no packed form of.
    const ROUND: f64 = 6755399441055744.0;
    let t = x * std::f64::consts::FRAC_2_PI + ROUND;
    let n = t.to_bits();
    let nf = t - ROUND;
    let r = (x - nf * PIO2_1) - nf * PIO2_1T;
    let (s, c) = kernel_sin_cos(r);
    // Quadrant n mod 4 gives (s, c), (c, -s), (-s, -c), (-c, s); selected with bit
    // operations because joint angles change quadrant unpredictably.
    let swap = (n & 1).wrapping_neg();
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let a = (sb & !swap) | (cb & swap);
    let b = (cb & !swap) | (sb & swap);
    let flip_sin = ((n >> 1) & 1) << 63;
    let flip_cos = ((n.wrapping_add(1) >> 1) & 1) << 63;
    (f64::from_bits(a ^ flip_sin), f64::from_bits(b ^ flip_cos))
}

/// fdlibm's `__kernel_sin` and `__kernel_cos` minimax polynomials for `|x| <= pi/4`,
/// evaluated by Horner's rule.
#[inline(always)]
fn kernel_sin_cos(x: f64) -> (f64, f64) {
    const S: [f64; 6] = [
        -0.16666666666666632,
        0.00833333333332249,
        -0.0001984126982985795,
        2.7557313707070068e-06,
        -2.5050760253406863e-08,
        1.58969099521155e-10,
    ];
    const C: [f64; 6] = [
        0.0416666666666666,
        -0.001388888888887411,
        2.480158728947673e-05,
        -2.7557314351390663e-07,
        2.087572321298175e-09,
        -1.1359647557788195e-11,
    ];
    let z = x * x;
    let ps = S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5]))));
    let pc = C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5]))));
    let sin = x + z * x * ps;
    // cos = 1 - z/2 + z^2 p, with the rounding error of 1 - z/2 added back (fdlibm).
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cos = w + (((1.0 - w) - hz) + z * z * pc);
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(a: &Mat3, b: &Mat3, tol: f64) {
        for i in 0..3 {
            for j in 0..3 {
                assert!((a[i][j] - b[i][j]).abs() <= tol, "{a:?} != {b:?}");
            }
        }
    }

    #[test]
    fn rpy_matches_elementary_rotations() {
        let r = rpy_to_matrix([0.3, 0.0, 0.0]);
        let (s, c) = 0.3f64.sin_cos();
        assert_close(&r, &[[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], 1e-15);
        let r = rpy_to_matrix([0.0, 0.0, 0.3]);
        assert_close(&r, &[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], 1e-15);
        let r = rpy_to_matrix([0.0, 0.3, 0.0]);
        assert_close(&r, &[[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], 1e-15);
        // Fixed axes: roll first, then pitch, then yaw.
        let composed = mat_mul(
            &rpy_to_matrix([0.0, 0.0, 0.7]),
            &mat_mul(&rpy_to_matrix([0.0, -0.4, 0.0]), &rpy_to_matrix([1.1, 0.0, 0.0])),
        );
        assert_close(&rpy_to_matrix([1.1, -0.4, 0.7]), &composed, 1e-15);
    }

    #[test]
    fn frame_with_z_along_is_a_rotation_with_the_axis_as_z() {
        let axes = [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.6, 0.0, -0.8],
            [1.0 / 3f64.sqrt(), -1.0 / 3f64.sqrt(), 1.0 / 3f64.sqrt()],
            [1e-9, 0.0, -1.0],
        ];
        for a in axes {
            let n = norm(&a);
            let a = a.map(|v| v / n);
            let c = frame_with_z_along(&a);
            assert_close(&mat_mul(&transpose(&c), &c), &IDENTITY, 1e-15);
            let det = dot(&[c[0][0], c[1][0], c[2][0]], &cross(&[c[0][1], c[1][1], c[2][1]], &a));
            assert!((det - 1.0).abs() < 1e-15, "det {det} for {a:?}");
            assert_eq!([c[0][2], c[1][2], c[2][2]], a);
        }
        // Coordinate axes give exact signed permutations.
        let c = frame_with_z_along(&[1.0, 0.0, 0.0]);
        assert!(c.iter().flatten().all(|v| *v == 0.0 || v.abs() == 1.0));
    }

    #[test]
    fn fast_sin_cos_agrees_with_libm() {
        let mut worst = 0.0f64;
        let mut check = |x: f64| {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        };
        // A dense grid over several turns, the quadrant boundaries and their neighbours.
        for i in -200_000..=200_000 {
            check(f64::from(i) * 1e-4);
        }
        for k in -64..=64 {
            let b = f64::from(k) * std::f64::consts::FRAC_PI_4;
            let (up, down) =
                (f64::from_bits(b.to_bits() + 1), f64::from_bits(b.to_bits().max(1) - 1));
            for x in [b, up, down, b + 1e-9, b - 1e-9] {
                check(x);
            }
        }
        for x in [0.0, -0.0, 1e-300, 123.456, -9999.5, 1e5, 1e5 + 1.0, 3e7] {
            check(x);
        }
        assert!(worst <= 3.4e-16, "worst deviation from libm {worst:e}");
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
    }

    #[test]
    fn fixed_transforms_act_like_the_matrices_they_stand_for() {
        let frame = Frame {
            axes: [[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]],
            origin: [0.1, -0.2, 0.3],
        };
        let rigid = frame.to_rigid();
        let cases = [
            rpy_to_matrix([std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
            rpy_to_matrix([-std::f64::consts::FRAC_PI_2, std::f64::consts::PI, 0.0]),
            rpy_to_matrix([0.3, -1.1, 2.0]),
            IDENTITY,
        ];
        for (i, m) in cases.iter().enumerate() {
            let t = Rigid { rotation: *m, translation: [0.0, 0.5 * i as f64, 0.126] };
            let fixed = Fixed::new(&t);
            let kind = match fixed.rotation {
                FixedRotation::Identity => 3,
                FixedRotation::QuarterTurnX { .. } => 0,
                FixedRotation::Permutation { .. } => 1,
                FixedRotation::General(_) => 2,
            };
            assert_eq!(kind, i, "case {i}: {:?}", fixed.rotation);
            let mut f = frame;
            f.then(&fixed);
            let want = rigid.compose(&t);
            let got = f.to_rigid();
            assert_close(&got.rotation, &want.rotation, 1e-15);
            for k in 0..3 {
                assert!((got.translation[k] - want.translation[k]).abs() < 1e-15);
            }
        }
        // Near a permutation but not within SNAP: general.
        let m = rpy_to_matrix([std::f64::consts::FRAC_PI_2 + 1e-9, 0.0, 0.0]);
        let fixed = Fixed::new(&Rigid { rotation: m, translation: [0.0; 3] });
        assert!(matches!(fixed.rotation, FixedRotation::General(_)));
    }

    #[test]
    fn sin_cos_array_is_the_scalar_function_entrywise() {
        let x = [0.3, -2.9, 1e-12, 3.0e4, -0.785, 2.356, 6.0];
        let (s, c) = sin_cos_array(&x);
        for i in 0..x.len() {
            assert_eq!((s[i], c[i]), sin_cos(x[i]));
        }
        // One argument past the fast path's range sends the whole array to libm.
        let y = [0.3, 2e5, -1.0];
        let (s, c) = sin_cos_array(&y);
        for i in 0..y.len() {
            assert_eq!((s[i], c[i]), y[i].sin_cos());
        }
    }
}
