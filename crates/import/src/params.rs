//! What to read and how: [`ImportParams`].

use crate::{Error, Smoothing};

/// The joints to read and their order in the output columns.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum JointOrder {
    /// These joints in this order (a robot's movable joints base to tip, or a user's list);
    /// each is matched by name, other joints in the recording are ignored.
    Names(Vec<String>),
    /// The joints as recorded: the CSV columns, or the `name` array of the first message
    /// (file order) of an MCAP topic.
    #[default]
    AsRecorded,
}

/// Where the output velocities `u` come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum VelocitySource {
    /// The recorded velocities when every message has them, else [`Differentiate`](Self::Differentiate).
    #[default]
    Auto,
    /// The recorded velocities; a message without them is an error.
    Recorded,
    /// Differentiate the positions over the time stamps, with [`ImportParams::smoothing`].
    Differentiate,
}

/// What to read and how. Check it with [`ImportParams::check`] (the readers do).
#[derive(Clone, Debug, PartialEq)]
pub struct ImportParams {
    /// The MCAP topic of `sensor_msgs/msg/JointState` messages (unused for CSV).
    pub topic: String,
    /// The joints and their output order.
    pub joints: JointOrder,
    /// Recorded or differentiated velocities.
    pub velocity: VelocitySource,
    /// Smoothing when differentiating.
    pub smoothing: Smoothing,
    /// A step between stamps longer than `gap_factor` x the median step is a gap.
    pub gap_factor: f64,
    /// Keep recordings with gaps (listed in [`Recording::gaps`](crate::Recording::gaps))
    /// instead of refusing them with [`Error::Gap`].
    pub allow_gaps: bool,
}

impl Default for ImportParams {
    fn default() -> Self {
        ImportParams {
            topic: "/joint_states".to_string(),
            joints: JointOrder::AsRecorded,
            velocity: VelocitySource::Auto,
            smoothing: Smoothing::None,
            gap_factor: 10.0,
            allow_gaps: false,
        }
    }
}

impl ImportParams {
    /// Checks the parameters: a non-empty topic, a non-empty joint list without repeats,
    /// `gap_factor > 1`, a smoothing half-width of at least 1.
    ///
    /// # Errors
    /// [`Error::Param`] naming the field.
    pub fn check(&self) -> Result<&Self, Error> {
        let bad = |name, problem: String| Err(Error::Param { name, problem });
        if self.topic.is_empty() {
            return bad("topic", "is empty".into());
        }
        if let JointOrder::Names(names) = &self.joints {
            if names.is_empty() {
                return bad("joints", "the joint list is empty".into());
            }
            for (i, name) in names.iter().enumerate() {
                if name.is_empty() {
                    return bad("joints", format!("entry {} is an empty name", i + 1));
                }
                if names[..i].contains(name) {
                    return bad("joints", format!("{name:?} is listed twice"));
                }
            }
        }
        if self.gap_factor.is_nan() || self.gap_factor <= 1.0 {
            return bad("gap_factor", format!("{} is not a number above 1", self.gap_factor));
        }
        if let Smoothing::LocalQuadratic { half_width: 0 } = self.smoothing {
            return bad("smoothing", "half_width must be at least 1".into());
        }
        Ok(self)
    }
}
