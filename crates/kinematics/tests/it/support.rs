//! Shared helpers: tolerances, finite differences and random chains.

use nullspace_kinematics::{Chain, Pose};

/// Largest absolute entrywise difference of two poses.
pub fn pose_distance(a: &Pose, b: &Pose) -> f64 {
    let rot = a.rotation.iter().flatten().zip(b.rotation.iter().flatten());
    let pos = a.position.iter().zip(&b.position);
    rot.chain(pos).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// `[p; x_axis; y_axis]`: the quantity the frame Jacobian differentiates.
pub fn frame_vector(pose: &Pose) -> [f64; 9] {
    let (x, y) = (pose.axis(0), pose.axis(1));
    let p = pose.position;
    [p[0], p[1], p[2], x[0], x[1], x[2], y[0], y[1], y[2]]
}

/// Central differences of [`frame_vector`], 9 x n row-major, and of the rotation read as
/// an angular velocity (`w = vee(dR R^T)`), 3 x n row-major.
pub fn finite_differences(chain: &Chain, q: &[f64], h: f64) -> (Vec<f64>, Vec<f64>) {
    let n = q.len();
    let mut frame = vec![0.0; 9 * n];
    let mut angular = vec![0.0; 3 * n];
    for i in 0..n {
        let mut plus = q.to_vec();
        let mut minus = q.to_vec();
        plus[i] += h;
        minus[i] -= h;
        let (pp, pm) = (chain.forward(&plus).unwrap(), chain.forward(&minus).unwrap());
        let (fp, fm) = (frame_vector(&pp), frame_vector(&pm));
        for r in 0..9 {
            frame[r * n + i] = (fp[r] - fm[r]) / (2.0 * h);
        }
        // dR/dq R^T = [w]_x at the midpoint.
        let r0 = chain.forward(q).unwrap().rotation;
        let mut dr = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                dr[a][b] = (pp.rotation[a][b] - pm.rotation[a][b]) / (2.0 * h);
            }
        }
        let s = |a: usize, b: usize| (0..3).map(|k| dr[a][k] * r0[b][k]).sum::<f64>();
        angular[i] = s(2, 1);
        angular[n + i] = s(0, 2);
        angular[2 * n + i] = s(1, 0);
    }
    (frame, angular)
}

/// Asserts `|a - b| <= tol * max(1, max|b|)` entrywise.
pub fn assert_all_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol * scale, "{what}[{i}]: {x} vs {y} (tol {tol}, scale {scale})");
    }
}

/// One joint of a generated URDF chain.
#[derive(Clone, Debug)]
pub struct JointSpec {
    pub kind: &'static str,
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
    pub axis: [f64; 3],
}

/// A URDF serial chain `l0 -> l1 -> ... -> lN` with the given joints.
pub fn serial_urdf(joints: &[JointSpec]) -> String {
    let mut s = String::from("<robot name=\"generated\">\n<link name=\"l0\"/>\n");
    for (i, j) in joints.iter().enumerate() {
        let f = |v: [f64; 3]| format!("{:?} {:?} {:?}", v[0], v[1], v[2]);
        let limit = match j.kind {
            "revolute" | "prismatic" => {
                "<limit lower=\"-3\" upper=\"3\" velocity=\"1\" effort=\"1\"/>"
            }
            _ => "",
        };
        s += &format!(
            "<link name=\"l{n}\"/>\n<joint name=\"j{n}\" type=\"{kind}\">\
             <parent link=\"l{i}\"/><child link=\"l{n}\"/>\
             <origin xyz=\"{xyz}\" rpy=\"{rpy}\"/><axis xyz=\"{axis}\"/>{limit}</joint>\n",
            n = i + 1,
            kind = j.kind,
            xyz = f(j.xyz),
            rpy = f(j.rpy),
            axis = f(j.axis),
        );
    }
    s + "</robot>\n"
}
