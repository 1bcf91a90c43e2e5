//! Every kind of bad input gives its typed error, naming the joint or link.

use nullspace_kinematics::{Chain, Error, Jacobians, JointKind};

fn link(name: &str) -> String {
    format!("<link name=\"{name}\"/>")
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><parent link=\"{parent}\"/>\
         <child link=\"{child}\"/>{extra}</joint>"
    )
}

const LIMIT: &str = "<limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/>";

fn robot(parts: &[String]) -> String {
    format!("<robot name=\"r\">{}</robot>", parts.concat())
}

/// `a -> b -> c` through revolute joints `j1`, `j2`, with `extra` in `j2`.
fn two_joints(j2_extra: &str) -> String {
    robot(&[
        link("a"),
        link("b"),
        link("c"),
        joint("j1", "revolute", "a", "b", LIMIT),
        joint("j2", "revolute", "b", "c", j2_extra),
    ])
}

#[test]
fn a_valid_robot_builds() {
    let chain = Chain::from_urdf_str(&two_joints(LIMIT)).unwrap();
    assert_eq!(chain.dof(), 2);
    assert_eq!((chain.base_link(), chain.tip_link()), ("a", "c"));
}

#[test]
fn malformed_xml() {
    assert!(matches!(Chain::from_urdf_str("<robot name=\"r\"><link"), Err(Error::Urdf(_))));
    let no_velocity = two_joints("<limit lower=\"-1\" upper=\"1\" effort=\"1\"/>");
    assert!(matches!(Chain::from_urdf_str(&no_velocity), Err(Error::Urdf(_))));
}

#[test]
fn missing_file_names_the_path() {
    let err = Chain::from_urdf_file("/nonexistent/robot.urdf").unwrap_err();
    assert!(matches!(&err, Error::Io { path, .. } if path.ends_with("robot.urdf")));
    assert!(err.to_string().contains("/nonexistent/robot.urdf"));
}

#[test]
fn unknown_parent_link() {
    let xml = robot(&[link("a"), link("b"), joint("j1", "revolute", "ghost", "b", LIMIT)]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(&err, Error::UnknownParentLink { joint, link } if joint == "j1" && link == "ghost")
    );
    assert!(err.to_string().contains("ghost"));
}

#[test]
fn unknown_child_link() {
    let xml = robot(&[link("a"), joint("j1", "revolute", "a", "ghost", LIMIT)]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(err, Error::UnknownChildLink { joint, link } if joint == "j1" && link == "ghost")
    );
}

#[test]
fn duplicate_names() {
    let xml = robot(&[link("a"), link("a")]);
    assert!(
        matches!(Chain::from_urdf_str(&xml), Err(Error::DuplicateLink { link }) if link == "a")
    );
    let xml = robot(&[
        link("a"),
        link("b"),
        link("c"),
        joint("j", "revolute", "a", "b", LIMIT),
        joint("j", "revolute", "b", "c", LIMIT),
    ]);
    assert!(
        matches!(Chain::from_urdf_str(&xml), Err(Error::DuplicateJoint { joint }) if joint == "j")
    );
}

#[test]
fn a_loop_of_joints() {
    // `a` is the root; `b` and `c` are each other's parent.
    let xml = robot(&[
        link("a"),
        link("b"),
        link("c"),
        joint("j1", "revolute", "b", "c", LIMIT),
        joint("j2", "revolute", "c", "b", LIMIT),
    ]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(matches!(&err, Error::Loop { link } if link == "b" || link == "c"), "{err}");
    // A joint from a link to itself.
    let xml = robot(&[
        link("a"),
        link("b"),
        joint("j1", "revolute", "a", "b", LIMIT),
        joint("j2", "fixed", "b", "b", ""),
    ]);
    assert!(
        matches!(Chain::from_urdf_str(&xml), Err(Error::MultipleParents { link, .. }) if link == "b")
    );
}

#[test]
fn a_link_with_two_parents() {
    let xml = robot(&[
        link("a"),
        link("b"),
        link("c"),
        joint("j1", "revolute", "a", "b", LIMIT),
        joint("j2", "revolute", "b", "c", LIMIT),
        joint("j3", "fixed", "a", "c", ""),
    ]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(&err, Error::MultipleParents { link, joints } if link == "c" && joints == &["j2", "j3"]),
        "{err}"
    );
}

#[test]
fn two_roots() {
    let xml = robot(&[link("a"), link("b"), link("z"), joint("j1", "revolute", "a", "b", LIMIT)]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(matches!(&err, Error::MultipleRoots { roots } if roots == &["a", "z"]));
    assert!(err.to_string().contains("a, z"));
}

#[test]
fn no_links() {
    assert!(matches!(Chain::from_urdf_str("<robot name=\"r\"></robot>"), Err(Error::NoLinks)));
}

#[test]
fn unknown_base_and_tip() {
    let xml = two_joints(LIMIT);
    let err = Chain::from_urdf_str_between(&xml, None, Some("hand")).unwrap_err();
    assert!(matches!(err, Error::UnknownTip { link } if link == "hand"));
    let err = Chain::from_urdf_str_between(&xml, Some("world"), None).unwrap_err();
    assert!(matches!(err, Error::UnknownBase { link } if link == "world"));
}

#[test]
fn tip_not_below_base() {
    let err = Chain::from_urdf_str_between(&two_joints(LIMIT), Some("c"), Some("a")).unwrap_err();
    assert!(matches!(err, Error::TipNotBelowBase { base, tip } if base == "c" && tip == "a"));
}

#[test]
fn ambiguous_tip_lists_the_leaves() {
    let xml = robot(&[
        link("a"),
        link("left"),
        link("right"),
        joint("j1", "revolute", "a", "left", LIMIT),
        joint("j2", "revolute", "a", "right", LIMIT),
    ]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(&err, Error::AmbiguousTip { candidates, .. } if candidates == &["left", "right"])
    );
    assert!(err.to_string().contains("left, right"));
    // Naming the tip resolves it.
    assert_eq!(Chain::from_urdf_str_between(&xml, None, Some("right")).unwrap().dof(), 1);
}

#[test]
fn non_finite_numbers() {
    for (extra, field) in [
        (format!("<origin xyz=\"0 NaN 0\"/>{LIMIT}"), "origin xyz"),
        (format!("<origin rpy=\"0 0 inf\"/>{LIMIT}"), "origin rpy"),
        (format!("<axis xyz=\"0 0 NaN\"/>{LIMIT}"), "axis"),
        ("<limit lower=\"NaN\" upper=\"1\" velocity=\"1\"/>".to_owned(), "limit lower"),
    ] {
        let err = Chain::from_urdf_str(&two_joints(&extra)).unwrap_err();
        assert!(
            matches!(&err, Error::NonFinite { joint, field: f, .. } if joint == "j2" && *f == field),
            "{extra}: {err}"
        );
    }
}

#[test]
fn missing_limits() {
    let err = Chain::from_urdf_str(&two_joints("")).unwrap_err();
    assert!(
        matches!(&err, Error::MissingLimits { joint, kind: JointKind::Revolute } if joint == "j2")
    );
    assert!(err.to_string().contains("j2"));
    let xml = robot(&[link("a"), link("b"), joint("slide", "prismatic", "a", "b", "")]);
    assert!(matches!(
        Chain::from_urdf_str(&xml),
        Err(Error::MissingLimits { joint, kind: JointKind::Prismatic }) if joint == "slide"
    ));
    // A continuous joint needs none.
    let xml = robot(&[link("a"), link("b"), joint("spin", "continuous", "a", "b", "")]);
    let chain = Chain::from_urdf_str(&xml).unwrap();
    assert_eq!(chain.joints()[0].limits, None);
}

#[test]
fn inconsistent_limits() {
    let err = Chain::from_urdf_str(&two_joints("<limit lower=\"1\" upper=\"-1\" velocity=\"1\"/>"))
        .unwrap_err();
    assert!(
        matches!(err, Error::InvalidLimits { joint, lower, upper, .. } if joint == "j2" && lower == 1.0 && upper == -1.0)
    );
}

#[test]
fn zero_axis() {
    let err =
        Chain::from_urdf_str(&two_joints(&format!("<axis xyz=\"0 0 0\"/>{LIMIT}"))).unwrap_err();
    assert!(matches!(&err, Error::ZeroAxis { joint } if joint == "j2"));
    assert!(err.to_string().contains("j2"));
    // A fixed joint's axis is irrelevant.
    let xml =
        robot(&[link("a"), link("b"), joint("f", "fixed", "a", "b", "<axis xyz=\"0 0 0\"/>")]);
    assert_eq!(Chain::from_urdf_str(&xml).unwrap().dof(), 0);
}

#[test]
fn unsupported_joint_on_the_chain() {
    let xml = robot(&[link("a"), link("b"), joint("float", "floating", "a", "b", "")]);
    let err = Chain::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(&err, Error::UnsupportedJoint { joint, kind } if joint == "float" && kind == "floating")
    );
}

#[test]
fn wrong_configuration_length() {
    let chain = Chain::iiwa7();
    for q in [&[0.0; 6][..], &[0.0; 8][..], &[][..]] {
        assert!(matches!(
            chain.forward(q),
            Err(Error::ConfigurationLength { expected: 7, found }) if found == q.len()
        ));
        let mut out = Jacobians::new(7);
        assert!(matches!(
            chain.jacobians_into(q, &mut out),
            Err(Error::ConfigurationLength { .. })
        ));
        assert!(matches!(chain.joint_frames(q), Err(Error::ConfigurationLength { .. })));
    }
}

#[test]
fn nan_or_infinite_configuration() {
    let chain = Chain::iiwa7();
    let mut out = Jacobians::new(7);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut q = [0.1; 7];
        q[4] = bad;
        assert!(matches!(chain.forward(&q), Err(Error::NonFiniteConfiguration { index: 4, .. })));
        let before = out.frame().to_vec();
        assert!(matches!(
            chain.jacobians_into(&q, &mut out),
            Err(Error::NonFiniteConfiguration { index: 4, .. })
        ));
        // Nothing half-written.
        assert_eq!(out.frame(), &before[..]);
    }
}

#[test]
fn buffer_for_another_chain() {
    let mut out = Jacobians::new(6);
    let err = Chain::iiwa7().jacobians_into(&[0.0; 7], &mut out).unwrap_err();
    assert!(matches!(err, Error::BufferSize { expected: 7, found: 6 }));
}
