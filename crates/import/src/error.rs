//! The error type of this crate.

use std::fmt;

/// A message field or a byte range the CDR reader could not read.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CdrProblem {
    /// The message ended before the field (`needed` bytes from `offset`).
    Truncated {
        /// Byte offset in the message (from its first byte, the encapsulation header).
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
    },
    /// The encapsulation header names a representation this reader does not decode.
    Encapsulation {
        /// The two representation-identifier bytes.
        id: [u8; 2],
    },
    /// A string without its terminating NUL.
    BadString {
        /// Byte offset of the string's length field.
        offset: usize,
    },
    /// `nanosec` of the stamp is not below 10^9.
    Nanoseconds {
        /// The value read.
        value: u32,
    },
}

impl fmt::Display for CdrProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CdrProblem::Truncated { offset, needed } => {
                write!(f, "truncated: {needed} bytes needed at byte {offset}")
            }
            CdrProblem::Encapsulation { id } => write!(
                f,
                "encapsulation {:02x}{:02x} is not plain CDR (0000 big or 0001 little endian)",
                id[0], id[1]
            ),
            CdrProblem::BadString { offset } => {
                write!(f, "the string at byte {offset} does not end in NUL")
            }
            CdrProblem::Nanoseconds { value } => {
                write!(f, "header.stamp.nanosec = {value} is not below 1e9")
            }
        }
    }
}

/// Everything that can go wrong reading a recording. Each variant names the input at fault:
/// the message (its index on the topic in file order, from 0), the CSV line (from 1), the
/// joint, the stamp.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter of [`ImportParams`](crate::ImportParams) is unusable.
    #[error("parameter {name}: {problem}")]
    Param {
        /// The field of `ImportParams`.
        name: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// Reading the input failed.
    #[error("reading: {error}")]
    Io {
        /// The cause.
        #[from]
        error: std::io::Error,
    },
    /// The MCAP container is malformed or truncated.
    #[error("MCAP container broken after {messages} message(s) on the topic, near byte {offset}: {error}")]
    Mcap {
        /// Messages of the topic read before the failure.
        messages: usize,
        /// Bytes of the file read when the failure was found.
        offset: u64,
        /// The container reader's diagnosis.
        error: mcap::McapError,
    },
    /// No channel in the file has the topic.
    #[error("no topic {topic} in the file; it has {}", list_topics(.available))]
    TopicNotFound {
        /// The topic asked for.
        topic: String,
        /// `(topic, schema name)` of every channel in the file.
        available: Vec<(String, String)>,
    },
    /// The topic carries another message type.
    #[error("topic {topic} has schema {found:?} encoded as {encoding:?}, not sensor_msgs/msg/JointState in cdr")]
    WrongSchema {
        /// The topic.
        topic: String,
        /// Its schema name.
        found: String,
        /// Its message encoding.
        encoding: String,
    },
    /// A message could not be decoded as a CDR `sensor_msgs/msg/JointState`.
    #[error("message {index} on the topic: {problem}")]
    Cdr {
        /// Index of the message on the topic, in file order, from 0.
        index: usize,
        /// What is wrong.
        problem: CdrProblem,
    },
    /// A message lacks joints of the joint order.
    #[error("{at}: missing joint(s) {missing:?}; it has {found:?}")]
    MissingJoints {
        /// Where (`message 3`, `the CSV header`).
        at: String,
        /// The joints of the joint order not there.
        missing: Vec<String>,
        /// The joint names it has.
        found: Vec<String>,
    },
    /// A joint name appears twice in one message or header.
    #[error("{at}: joint {name:?} appears more than once")]
    DuplicateJoint {
        /// Where (`message 3`, `the CSV header`).
        at: String,
        /// The joint name.
        name: String,
    },
    /// A message's array has neither the length of its `name` array nor (for `velocity`)
    /// zero length.
    #[error("message {index}: {field} has {len} values for {names} joint names")]
    FieldLength {
        /// Index of the message on the topic, in file order, from 0.
        index: usize,
        /// `position` or `velocity`.
        field: &'static str,
        /// Its length.
        len: usize,
        /// Length of `name`.
        names: usize,
    },
    /// A position, velocity or time stamp is NaN or infinite.
    #[error("{at}: {what} is {value}")]
    NonFinite {
        /// Where (`message 3`, `line 12`).
        at: String,
        /// Which value (`position of lwr4_joint_2`, `t`).
        what: String,
        /// The value.
        value: f64,
    },
    /// Two messages carry the same header stamp.
    #[error("messages {first} and {second} have the same stamp {stamp_ns} ns")]
    DuplicateStamp {
        /// Index of the first, in file order, from 0.
        first: usize,
        /// Index of the second.
        second: usize,
        /// The stamp in nanoseconds.
        stamp_ns: i64,
    },
    /// A CSV time stamp is not greater than the one before it.
    #[error("line {line}: t = {t} is not after t = {previous} on the line before")]
    TimeNotIncreasing {
        /// CSV line, from 1.
        line: usize,
        /// Its time.
        t: f64,
        /// The previous row's time.
        previous: f64,
    },
    /// A step between consecutive stamps far longer than the typical one.
    #[error(
        "gap of {step} s at t = {at} s ({factor:.1} x the median period {median} s; \
             allow gaps or raise gap_factor to keep it)"
    )]
    Gap {
        /// Time of the sample before the gap (the output's `t`).
        at: f64,
        /// The step.
        step: f64,
        /// The median step.
        median: f64,
        /// `step / median`.
        factor: f64,
    },
    /// The recording holds no samples.
    #[error("{what}")]
    Empty {
        /// What is empty.
        what: String,
    },
    /// Velocities must be differentiated but there are too few samples.
    #[error("{found} sample(s): differentiating positions needs at least 2")]
    TooFewSamples {
        /// Samples read.
        found: usize,
    },
    /// Recorded velocities were required but a message has none.
    #[error("message {index} has no velocity; use VelocitySource::Auto or Differentiate")]
    NoVelocity {
        /// Index of the message on the topic, in file order, from 0.
        index: usize,
    },
    /// A CSV line is malformed.
    #[error("line {line}: {problem}")]
    Csv {
        /// CSV line, from 1.
        line: usize,
        /// What is wrong.
        problem: String,
    },
}

fn list_topics(available: &[(String, String)]) -> String {
    if available.is_empty() {
        return "no channels".to_string();
    }
    available.iter().map(|(t, s)| format!("{t} ({s})")).collect::<Vec<_>>().join(", ")
}
