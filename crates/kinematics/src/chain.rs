//! Building a serial chain from a URDF robot.

use std::collections::HashMap;
use std::path::Path;

use crate::math::{self, Fixed, Mat3, Rigid, Vec3};
use crate::Error;

/// How a joint moves.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis, within position limits.
    Prismatic,
}

impl std::fmt::Display for JointKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        })
    }
}

/// Position and velocity limits of one joint, in radians (metres) and per second.
///
/// A continuous joint has `lower = -inf`, `upper = +inf`; URDF 1.2 files may also leave
/// any limit out, which reads as infinite.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Lower position limit.
    pub lower: f64,
    /// Upper position limit.
    pub upper: f64,
    /// Largest speed in either direction.
    pub velocity: f64,
}

impl Limits {
    /// Whether `value` lies in `[lower, upper]`.
    pub fn contains(&self, value: f64) -> bool {
        self.lower <= value && value <= self.upper
    }
}

/// One moving joint of a chain, in order from base to tip.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Joint {
    /// The URDF joint name.
    pub name: String,
    /// How it moves.
    pub kind: JointKind,
    /// Its limits; `None` only for a continuous joint without a `<limit>` element.
    pub limits: Option<Limits>,
}

/// The motion of a joint after its axis has been turned onto the local z axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Motion {
    /// `Rz(q)`.
    Rotation,
    /// `Tz(q)`.
    Translation,
}

/// One moving joint of the precomposed chain: `fixed`, then the motion along local z.
#[derive(Clone, Debug)]
pub(crate) struct Step {
    /// Everything fixed between the previous joint's (z-aligned) frame and this one's:
    /// the previous alignment undone, fixed joints, this joint's origin, this alignment.
    pub(crate) fixed: Fixed,
    pub(crate) motion: Motion,
    /// `C` with `C e_z = axis`: the z-aligned frame is the URDF child frame times `C`.
    pub(crate) align: Mat3,
}

/// A serial kinematic chain from a base link to a tip link.
///
/// Fixed joints and joint origins are multiplied out when the chain is built, and every
/// joint axis is turned onto the local z axis, so evaluating the chain costs one
/// multiplication by a constant transform and one elementary rotation per moving joint.
///
/// `Chain` is `Clone + Send + Sync`; evaluation takes `&self`.
#[derive(Clone, Debug)]
pub struct Chain {
    pub(crate) robot_name: String,
    pub(crate) base: String,
    pub(crate) tip: String,
    pub(crate) joints: Vec<Joint>,
    pub(crate) links: Vec<String>,
    pub(crate) axes: Vec<Vec3>,
    pub(crate) steps: Vec<Step>,
    /// From the last joint's z-aligned frame (or the base, for a chain with no moving
    /// joint) to the tip link frame.
    pub(crate) tip_fixed: Fixed,
    /// Every moving joint rotates (no prismatic joint): the Jacobians' hot path then
    /// needs no translation columns.
    pub(crate) revolute: bool,
}

impl Chain {
    /// Reads a URDF file and builds the chain from its root link to its single leaf.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read, and every error of
    /// [`Chain::from_robot`].
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Chain, Error> {
        Chain::from_urdf_file_between(path, None, None)
    }

    /// Reads a URDF file and builds the chain between `base` and `tip` (each defaulting
    /// as in [`Chain::from_robot`]).
    ///
    /// # Errors
    /// As [`Chain::from_urdf_file`].
    pub fn from_urdf_file_between(
        path: impl AsRef<Path>,
        base: Option<&str>,
        tip: Option<&str>,
    ) -> Result<Chain, Error> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path)
            .map_err(|cause| Error::Io { path: path.to_owned(), cause })?;
        Chain::from_urdf_str_between(&xml, base, tip)
    }

    /// Parses URDF text and builds the chain from its root link to its single leaf.
    ///
    /// # Errors
    /// [`Error::Urdf`] for text that is not a URDF document, and every error of
    /// [`Chain::from_robot`].
    pub fn from_urdf_str(xml: &str) -> Result<Chain, Error> {
        Chain::from_urdf_str_between(xml, None, None)
    }

    /// Parses URDF text and builds the chain between `base` and `tip`.
    ///
    /// # Errors
    /// As [`Chain::from_urdf_str`].
    pub fn from_urdf_str_between(
        xml: &str,
        base: Option<&str>,
        tip: Option<&str>,
    ) -> Result<Chain, Error> {
        let robot = urdf_rs::read_from_string(xml)?;
        Chain::from_robot(&robot, base, tip)
    }

    /// Builds the chain between `base` (default: the root link) and `tip` (default: the
    /// only leaf below `base`).
    ///
    /// The whole robot is checked, not only the chain: links must form one tree, every
    /// origin and axis must be finite, moving joints need a non-zero axis and revolute
    /// and prismatic joints need limits.
    ///
    /// # Errors
    /// A variant of [`Error`] naming the joint or link at fault: duplicate or unknown
    /// links, a link with several parents, a loop, several roots, an unknown or
    /// ambiguous base or tip, a tip not below the base, non-finite numbers, missing or
    /// inconsistent limits, a zero axis, or an unsupported joint type on the chain.
    pub fn from_robot(
        robot: &urdf_rs::Robot,
        base: Option<&str>,
        tip: Option<&str>,
    ) -> Result<Chain, Error> {
        let tree = Tree::new(robot)?;
        for joint in &robot.joints {
            validate_joint(joint)?;
        }
        let base_index = match base {
            Some(name) => {
                *tree.link.get(name).ok_or_else(|| Error::UnknownBase { link: name.to_owned() })?
            }
            None => tree.root,
        };
        let tip_index = match tip {
            Some(name) => {
                *tree.link.get(name).ok_or_else(|| Error::UnknownTip { link: name.to_owned() })?
            }
            None => tree.single_leaf_below(robot, base_index)?,
        };

        // Joints from tip up to base, then reversed.
        let mut path = Vec::new();
        let mut link = tip_index;
        while link != base_index {
            let Some(joint) = tree.parent_joint[link] else {
                return Err(Error::TipNotBelowBase {
                    base: robot.links[base_index].name.clone(),
                    tip: robot.links[tip_index].name.clone(),
                });
            };
            path.push(&robot.joints[joint]);
            link = tree.link[robot.joints[joint].parent.link.as_str()];
        }
        path.reverse();

        let mut joints = Vec::new();
        let mut links = Vec::new();
        let mut axes = Vec::new();
        let mut steps = Vec::new();
        // The transform accumulated since the last moving joint's z-aligned frame.
        let mut acc = Rigid::IDENTITY;
        for joint in path {
            let origin = Rigid::from_xyz_rpy(joint.origin.xyz.0, joint.origin.rpy.0);
            acc = acc.compose(&origin);
            let (kind, motion) = match joint.joint_type {
                urdf_rs::JointType::Fixed => continue,
                urdf_rs::JointType::Revolute => (JointKind::Revolute, Motion::Rotation),
                urdf_rs::JointType::Continuous => (JointKind::Continuous, Motion::Rotation),
                urdf_rs::JointType::Prismatic => (JointKind::Prismatic, Motion::Translation),
                ref other => {
                    return Err(Error::UnsupportedJoint {
                        joint: joint.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            };
            let axis = unit_axis(joint)?;
            let align = math::frame_with_z_along(&axis);
            let fixed = acc.compose(&Rigid { rotation: align, translation: [0.0; 3] });
            steps.push(Step { fixed: Fixed::new(&fixed), motion, align });
            // The moving frame is the URDF child frame times `align`; undo it next.
            acc = Rigid { rotation: math::transpose(&align), translation: [0.0; 3] };
            joints.push(Joint { name: joint.name.clone(), kind, limits: limits_of(joint, kind) });
            links.push(joint.child.link.clone());
            axes.push(axis);
        }
        Ok(Chain {
            robot_name: robot.name.clone(),
            base: robot.links[base_index].name.clone(),
            tip: robot.links[tip_index].name.clone(),
            joints,
            links,
            axes,
            revolute: steps.iter().all(|s: &Step| s.motion == Motion::Rotation),
            steps,
            tip_fixed: Fixed::new(&acc),
        })
    }

    /// The number of moving joints, `n`.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The moving joints from base to tip.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The `<robot name>` of the URDF.
    pub fn robot_name(&self) -> &str {
        &self.robot_name
    }

    /// The base link: poses and Jacobians are expressed in its frame.
    pub fn base_link(&self) -> &str {
        &self.base
    }

    /// The tip link whose pose is computed.
    pub fn tip_link(&self) -> &str {
        &self.tip
    }

    /// The child link of each moving joint, whose frames [`Chain::joint_frames`] returns.
    pub fn joint_links(&self) -> &[String] {
        &self.links
    }

    /// The unit axis of each moving joint, in its own joint frame (as in the URDF,
    /// normalised).
    pub fn joint_axes(&self) -> &[[f64; 3]] {
        &self.axes
    }

    /// Index of the first joint whose position limits do not contain `q[i]`, if any.
    ///
    /// # Errors
    /// [`Error::ConfigurationLength`] or [`Error::NonFiniteConfiguration`].
    pub fn first_limit_violation(&self, q: &[f64]) -> Result<Option<usize>, Error> {
        self.check_configuration(q)?;
        Ok(self
            .joints
            .iter()
            .zip(q)
            .position(|(joint, &value)| joint.limits.is_some_and(|l| !l.contains(value))))
    }

    /// Checks that `q` has one finite value per joint.
    pub(crate) fn check_configuration(&self, q: &[f64]) -> Result<(), Error> {
        if q.len() != self.joints.len() {
            return Err(Error::ConfigurationLength { expected: self.joints.len(), found: q.len() });
        }
        match q.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(Error::NonFiniteConfiguration { index, value: q[index] }),
            None => Ok(()),
        }
    }
}

impl TryFrom<&urdf_rs::Robot> for Chain {
    type Error = Error;

    /// [`Chain::from_robot`] with the default base and tip.
    fn try_from(robot: &urdf_rs::Robot) -> Result<Chain, Error> {
        Chain::from_robot(robot, None, None)
    }
}

/// The link tree of a robot: names to indices, each link's parent joint, the root.
struct Tree<'a> {
    link: HashMap<&'a str, usize>,
    parent_joint: Vec<Option<usize>>,
    root: usize,
}

impl<'a> Tree<'a> {
    fn new(robot: &'a urdf_rs::Robot) -> Result<Tree<'a>, Error> {
        if robot.links.is_empty() {
            return Err(Error::NoLinks);
        }
        let mut link = HashMap::with_capacity(robot.links.len());
        for (i, l) in robot.links.iter().enumerate() {
            if link.insert(l.name.as_str(), i).is_some() {
                return Err(Error::DuplicateLink { link: l.name.clone() });
            }
        }
        let mut joint_names = HashMap::with_capacity(robot.joints.len());
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            if joint_names.insert(joint.name.as_str(), j).is_some() {
                return Err(Error::DuplicateJoint { joint: joint.name.clone() });
            }
            if !link.contains_key(joint.parent.link.as_str()) {
                return Err(Error::UnknownParentLink {
                    joint: joint.name.clone(),
                    link: joint.parent.link.clone(),
                });
            }
            let Some(&child) = link.get(joint.child.link.as_str()) else {
                return Err(Error::UnknownChildLink {
                    joint: joint.name.clone(),
                    link: joint.child.link.clone(),
                });
            };
            if let Some(previous) = parent_joint[child] {
                return Err(Error::MultipleParents {
                    link: joint.child.link.clone(),
                    joints: vec![robot.joints[previous].name.clone(), joint.name.clone()],
                });
            }
            parent_joint[child] = Some(j);
        }
        // With one parent per link, walking up either ends at a root or cycles; a walk
        // longer than the number of links must have cycled.
        for start in 0..robot.links.len() {
            let mut current = start;
            for _ in 0..=robot.links.len() {
                match parent_joint[current] {
                    None => break,
                    Some(j) => current = link[robot.joints[j].parent.link.as_str()],
                }
            }
            if parent_joint[current].is_some() {
                return Err(Error::Loop { link: robot.links[current].name.clone() });
            }
        }
        let roots: Vec<usize> =
            (0..robot.links.len()).filter(|&i| parent_joint[i].is_none()).collect();
        match roots.as_slice() {
            [root] => Ok(Tree { link, parent_joint, root: *root }),
            _ => Err(Error::MultipleRoots {
                roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect(),
            }),
        }
    }

    /// The only leaf at or below `base`, or an error listing all of them.
    fn single_leaf_below(&self, robot: &urdf_rs::Robot, base: usize) -> Result<usize, Error> {
        let mut has_child = vec![false; robot.links.len()];
        for joint in &robot.joints {
            has_child[self.link[joint.parent.link.as_str()]] = true;
        }
        let leaves: Vec<usize> = (0..robot.links.len())
            .filter(|&i| !has_child[i] && self.is_at_or_below(robot, i, base))
            .collect();
        match leaves.as_slice() {
            [leaf] => Ok(*leaf),
            _ => Err(Error::AmbiguousTip {
                base: robot.links[base].name.clone(),
                candidates: leaves.iter().map(|&i| robot.links[i].name.clone()).collect(),
            }),
        }
    }

    fn is_at_or_below(&self, robot: &urdf_rs::Robot, mut link: usize, base: usize) -> bool {
        loop {
            if link == base {
                return true;
            }
            match self.parent_joint[link] {
                None => return false,
                Some(j) => link = self.link[robot.joints[j].parent.link.as_str()],
            }
        }
    }
}

/// Checks one joint's numbers, whether or not it ends up on the chain.
fn validate_joint(joint: &urdf_rs::Joint) -> Result<(), Error> {
    let non_finite = |field: &'static str, values: &[f64]| -> Result<(), Error> {
        match values.iter().find(|v| !v.is_finite()) {
            Some(&value) => Err(Error::NonFinite { joint: joint.name.clone(), field, value }),
            None => Ok(()),
        }
    };
    non_finite("origin xyz", &joint.origin.xyz.0)?;
    non_finite("origin rpy", &joint.origin.rpy.0)?;
    let kind = match joint.joint_type {
        urdf_rs::JointType::Revolute => JointKind::Revolute,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        urdf_rs::JointType::Continuous => JointKind::Continuous,
        _ => return Ok(()),
    };
    non_finite("axis", &joint.axis.xyz.0)?;
    if joint.axis.xyz.0 == [0.0; 3] {
        return Err(Error::ZeroAxis { joint: joint.name.clone() });
    }
    let limit = &joint.limit;
    // Infinite limits are URDF 1.2's "no limit"; NaN is never meaningful.
    for (field, value) in [
        ("limit lower", limit.lower),
        ("limit upper", limit.upper),
        ("limit velocity", limit.velocity),
    ] {
        if value.is_nan() {
            return Err(Error::NonFinite { joint: joint.name.clone(), field, value });
        }
    }
    if kind == JointKind::Continuous {
        return Ok(());
    }
    if !has_limit_element(joint) {
        return Err(Error::MissingLimits { joint: joint.name.clone(), kind });
    }
    if limit.lower > limit.upper || limit.velocity < 0.0 {
        return Err(Error::InvalidLimits {
            joint: joint.name.clone(),
            lower: limit.lower,
            upper: limit.upper,
            velocity: limit.velocity,
        });
    }
    Ok(())
}

/// urdf-rs fills a missing `<limit>` with its default (all zero); a written one must
/// carry a velocity (or, in URDF 1.2, reads as unlimited), so the default means absent.
fn has_limit_element(joint: &urdf_rs::Joint) -> bool {
    joint.limit != urdf_rs::JointLimit::default()
}

fn limits_of(joint: &urdf_rs::Joint, kind: JointKind) -> Option<Limits> {
    let velocity = joint.limit.velocity;
    match kind {
        JointKind::Continuous if has_limit_element(joint) => {
            Some(Limits { lower: f64::NEG_INFINITY, upper: f64::INFINITY, velocity })
        }
        JointKind::Continuous => None,
        _ => Some(Limits { lower: joint.limit.lower, upper: joint.limit.upper, velocity }),
    }
}

/// The joint's axis, normalised (already checked finite and non-zero).
fn unit_axis(joint: &urdf_rs::Joint) -> Result<Vec3, Error> {
    let axis = joint.axis.xyz.0;
    let n = math::norm(&axis);
    // A finite axis can still have a norm that underflows or overflows.
    if !(n.is_finite() && n > 0.0) {
        return Err(Error::ZeroAxis { joint: joint.name.clone() });
    }
    Ok(if n == 1.0 { axis } else { axis.map(|a| a / n) })
}
