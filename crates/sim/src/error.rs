//! The crate's error type.

/// Everything that can go wrong while configuring or running the wiping simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of its admissible range.
    #[error("invalid wiping configuration: `{field}` = {value} ({reason})")]
    InvalidConfig {
        /// The offending field of [`WipingConfig`](crate::WipingConfig).
        field: &'static str,
        /// Its value, formatted.
        value: String,
        /// What the admissible range is.
        reason: &'static str,
    },
    /// A demonstration configuration value is out of its admissible range.
    #[error("invalid demonstration configuration: `{field}` = {value} ({reason})")]
    InvalidDemonstrationConfig {
        /// The offending field of
        /// [`DemonstrationConfig`](crate::DemonstrationConfig).
        field: &'static str,
        /// Its value, formatted.
        value: String,
        /// What the admissible range is.
        reason: &'static str,
    },
    /// A rollout configuration value is out of its admissible range.
    #[error("invalid rollout configuration: `{field}` = {value} ({reason})")]
    InvalidRolloutConfig {
        /// The offending field of [`RolloutConfig`](crate::RolloutConfig).
        field: &'static str,
        /// Its value, formatted.
        value: String,
        /// What the admissible range is.
        reason: &'static str,
    },
    /// The learned policy or projector of a rollout failed.
    #[error("rollout step {step}: the {what} failed: {source}")]
    Controller {
        /// `policy` or `projector`.
        what: &'static str,
        /// The integration step at which it failed.
        step: usize,
        /// What it reported.
        source: crate::ControllerError,
    },
    /// A request (number of configurations, constraint sets, normals) is unusable.
    #[error("invalid generation request: `{what}` = {value} ({reason})")]
    InvalidRequest {
        /// The offending argument.
        what: &'static str,
        /// Its value, formatted.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A state, Jacobian or output slice has the wrong length.
    #[error("`{what}` has length {found}, expected {expected}")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// The robot model does not fit the wiping task (7 revolute joints with limits).
    #[error("robot model unsuitable for the wiping task: {reason}")]
    UnsuitableRobot {
        /// What is missing.
        reason: String,
    },
    /// A Gram matrix `M M^T` needed for a pseudo-inverse is (numerically) singular.
    #[error("`{what}` is singular at this state (smallest Cholesky pivot {pivot:e})")]
    Singular {
        /// Which matrix (`J_xy`, `A`).
        what: &'static str,
        /// The smallest pivot met.
        pivot: f64,
    },
    /// No acceptable trajectory was found for an episode within the attempt budget.
    #[error(
        "episode (group {group}, configuration {configuration}) found no acceptable \
         trajectory in {attempts} attempts (last rejection: {last})"
    )]
    EpisodeFailed {
        /// Constraint set.
        group: usize,
        /// Start configuration index within the set.
        configuration: usize,
        /// Attempts made.
        attempts: usize,
        /// Why the last attempt was rejected.
        last: crate::Rejection,
    },
    /// No acceptable demonstration was found within the attempt budget.
    #[error(
        "demonstration (orientation {orientation}, repeat {repeat}) found no acceptable \
         trajectory in {attempts} attempts (last rejection: {last})"
    )]
    DemonstrationFailed {
        /// Surface orientation.
        orientation: usize,
        /// Demonstration index within the orientation.
        repeat: usize,
        /// Attempts made.
        attempts: usize,
        /// Why the last attempt was rejected.
        last: crate::Rejection,
    },
    /// A reaching demonstration found no acceptable draw within the attempt budget.
    #[error("reaching demonstration {demonstration} found no acceptable draw in {attempts} attempts (limits or singularities)")]
    ReachingFailed {
        /// The demonstration.
        demonstration: usize,
        /// Attempts made.
        attempts: usize,
    },
    /// A kinematics call failed.
    #[error(transparent)]
    Kinematics {
        /// What the kinematics reported.
        #[from]
        source: nullspace_kinematics::Error,
    },
    /// Assembling the data set failed.
    #[error(transparent)]
    Data {
        /// What the data crate reported.
        #[from]
        source: nullspace_data::Error,
    },
    /// Serialising the configuration into the metadata failed.
    #[error("serialising the configuration: {source}")]
    Json {
        /// What the JSON serialiser reported.
        #[from]
        source: serde_json::Error,
    },
}
