//! The crate's error type.

use std::path::PathBuf;

use crate::JointKind;

/// What went wrong building a chain or evaluating it.
///
/// Model errors name the joint or link at fault; configuration errors name the index.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The URDF file could not be read.
    #[error("cannot read URDF file {}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error (already part of the message, so not a `source`).
        cause: std::io::Error,
    },
    /// The text is not a well-formed URDF document (XML syntax, missing required
    /// attributes, numbers that do not parse).
    #[error("malformed URDF: {0}")]
    Urdf(urdf_rs::UrdfError),
    /// The robot has no links.
    #[error("the robot has no links")]
    NoLinks,
    /// Two links share a name.
    #[error("link `{link}` is defined more than once")]
    DuplicateLink {
        /// The repeated name.
        link: String,
    },
    /// Two joints share a name.
    #[error("joint `{joint}` is defined more than once")]
    DuplicateJoint {
        /// The repeated name.
        joint: String,
    },
    /// A joint's parent link does not exist.
    #[error("joint `{joint}` has unknown parent link `{link}`")]
    UnknownParentLink {
        /// The joint.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// A joint's child link does not exist.
    #[error("joint `{joint}` has unknown child link `{link}`")]
    UnknownChildLink {
        /// The joint.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// A link is the child of more than one joint, which closes a loop in the link graph.
    #[error("link `{link}` is the child of several joints ({}): the links do not form a tree", joints.join(", "))]
    MultipleParents {
        /// The link.
        link: String,
        /// The joints that all claim it as their child.
        joints: Vec<String>,
    },
    /// Following parent joints from this link leads back to it.
    #[error("the joints form a loop through link `{link}`")]
    Loop {
        /// A link on the loop.
        link: String,
    },
    /// More than one link has no parent joint.
    #[error("the robot has several root links ({}): a URDF must form a single tree", roots.join(", "))]
    MultipleRoots {
        /// The links without a parent.
        roots: Vec<String>,
    },
    /// The requested base link does not exist.
    #[error("unknown base link `{link}`")]
    UnknownBase {
        /// The requested name.
        link: String,
    },
    /// The requested tip link does not exist.
    #[error("unknown tip link `{link}`")]
    UnknownTip {
        /// The requested name.
        link: String,
    },
    /// No tip was given and the tree below the base has several leaves.
    #[error("no tip link given and the tree below `{base}` has several leaves; choose one of: {}", candidates.join(", "))]
    AmbiguousTip {
        /// The base link.
        base: String,
        /// The leaf links below it.
        candidates: Vec<String>,
    },
    /// The tip is not a descendant of the base.
    #[error("tip link `{tip}` is not below base link `{base}`")]
    TipNotBelowBase {
        /// The base link.
        base: String,
        /// The tip link.
        tip: String,
    },
    /// A number in the model is NaN or infinite.
    #[error("joint `{joint}`: {field} is not finite ({value})")]
    NonFinite {
        /// The joint.
        joint: String,
        /// Which number, e.g. `origin xyz`.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A revolute or prismatic joint has no `<limit>` element.
    #[error("{kind} joint `{joint}` has no <limit> (position and velocity limits are required)")]
    MissingLimits {
        /// The joint.
        joint: String,
        /// `revolute` or `prismatic`.
        kind: JointKind,
    },
    /// A joint's limits are inconsistent (lower above upper, or a negative velocity limit).
    #[error(
        "joint `{joint}` has invalid limits: lower {lower}, upper {upper}, velocity {velocity}"
    )]
    InvalidLimits {
        /// The joint.
        joint: String,
        /// Lower position limit.
        lower: f64,
        /// Upper position limit.
        upper: f64,
        /// Velocity limit.
        velocity: f64,
    },
    /// A moving joint has a zero axis, so its motion is undefined.
    #[error("joint `{joint}` has a zero axis")]
    ZeroAxis {
        /// The joint.
        joint: String,
    },
    /// A joint type this crate cannot put in a serial chain (floating, planar, spherical).
    #[error("joint `{joint}` between base and tip is of unsupported type `{kind}` (supported: revolute, continuous, prismatic, fixed)")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// The URDF type name.
        kind: String,
    },
    /// A configuration has the wrong number of entries.
    #[error("configuration has {found} values but the chain has {expected} joints")]
    ConfigurationLength {
        /// The chain's degrees of freedom.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A configuration entry is NaN or infinite.
    #[error("joint value q[{index}] = {value} is not finite")]
    NonFiniteConfiguration {
        /// The index of the entry.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// A batch of configurations is not a whole number of rows of `n` values.
    #[error(
        "batch of configurations has {found} values, not a multiple of the chain's {dof} joints"
    )]
    BatchConfigurations {
        /// The chain's degrees of freedom `n`.
        dof: usize,
        /// The number of values given.
        found: usize,
    },
    /// A Jacobian output buffer has the wrong length (`N x rows x n` for a batch).
    #[error("Jacobian output buffer has {found} values but {expected} are needed")]
    BatchBufferSize {
        /// The length needed.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A configuration of a batch has a NaN or infinite entry.
    #[error("configuration {sample}: joint value q[{index}] = {value} is not finite")]
    NonFiniteInBatch {
        /// The sample (row of the batch), 0-based.
        sample: usize,
        /// The joint, 0-based.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// An output buffer was sized for another chain.
    #[error("output buffer is sized for {found} joints but the chain has {expected}")]
    BufferSize {
        /// The chain's degrees of freedom.
        expected: usize,
        /// The buffer's.
        found: usize,
    },
}

// By hand rather than `#[from]`, which would also make the parser's error the `source`
// and print its message twice in a `{:#}` chain.
impl From<urdf_rs::UrdfError> for Error {
    fn from(err: urdf_rs::UrdfError) -> Error {
        Error::Urdf(err)
    }
}
