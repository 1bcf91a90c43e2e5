//! Small fixed-size 3-D algebra: rotations as row-major `[[f64; 3]; 3]`, rigid transforms.
//!
//! Seven joints need a few hundred flops; a general matrix library would only add
//! indirection, so the hot path uses plain arrays the compiler keeps in registers.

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

/// `(sin x, cos x)` to within about one ulp, several times faster than `f64::sin_cos`.
///
/// Seven joint angles per evaluation made the libm calls the largest cost of the whole
/// forward pass. This is the classic fdlibm scheme: reduce by `n pi/2` with a two-part
/// Cody-Waite constant, then the fdlibm minimax kernels on `[-pi/4, pi/4]` (absolute
/// error below 2^-58 before rounding). Arguments beyond `1e5` (never a joint angle in
/// practice) and non-finite ones go to the standard library.
#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    // pi/2 = PIO2_1 + PIO2_1T; PIO2_1 has 33 significant bits, so n * PIO2_1 is exact
    // for |n| < 2^20.
    const PIO2_1: f64 = 1.5707963267341256;
    const PIO2_1T: f64 = 6.077100506506192e-11;
    if x.is_nan() || x.abs() > 1e5 {
        return x.sin_cos();
    }
    let k = x * std::f64::consts::FRAC_2_PI;
    // Round half away from zero with a truncating conversion (no SSE4.1 `round` needed).
    let n = (k + 0.5f64.copysign(k)) as i64;
    let nf = n as f64;
    let r = (x - nf * PIO2_1) - nf * PIO2_1T;
    let (s, c) = (kernel_sin(r), kernel_cos(r));
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// fdlibm `__kernel_sin` for `|x| <= pi/4` (tail `y = 0`).
#[inline(always)]
fn kernel_sin(x: f64) -> f64 {
    const S1: f64 = -0.16666666666666632;
    const S2: f64 = 0.00833333333332249;
    const S3: f64 = -0.0001984126982985795;
    const S4: f64 = 2.7557313707070068e-06;
    const S5: f64 = -2.5050760253406863e-08;
    const S6: f64 = 1.58969099521155e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    x + z * x * (S1 + z * r)
}

/// fdlibm `__kernel_cos` for `|x| <= pi/4` (tail `y = 0`).
#[inline(always)]
fn kernel_cos(x: f64) -> f64 {
    const C1: f64 = 0.0416666666666666;
    const C2: f64 = -0.001388888888887411;
    const C3: f64 = 2.480158728947673e-05;
    const C4: f64 = -2.7557314351390663e-07;
    const C5: f64 = 2.087572321298175e-09;
    const C6: f64 = -1.1359647557788195e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + z * r)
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
}
