//! ROS 2 bags in MCAP storage: [`read_mcap`].

use std::collections::BTreeSet;
use std::io::Read;

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::cdr::{self, JointState};
use crate::recording::{finish, MissingVelocity, Samples};
use crate::{Error, ImportParams, JointOrder, Recording};

/// The schema name of the messages this reader decodes.
pub const JOINT_STATE_SCHEMA: &str = "sensor_msgs/msg/JointState";

/// Larger records are refused: a corrupt length field must not make the reader allocate
/// gigabytes. Real chunks are a few MB (rosbag2 writes 768 kB by default).
const RECORD_LIMIT: usize = 1 << 28;

/// Message record header: channel id u16, sequence u32, log time u64, publish time u64.
const MESSAGE_HEADER: usize = 22;

/// Reads the `sensor_msgs/msg/JointState` messages of `params.topic` from an MCAP file,
/// streaming: memory grows with the samples kept and the largest chunk, not the file. Wrap a
/// file in a `BufReader`, or pass a byte slice.
///
/// Messages are sorted by header stamp (file order does not matter); joints are matched by
/// name to `params.joints`, extra joints are ignored; velocities are the messages' own when
/// every message has them (with [`VelocitySource::Auto`](crate::VelocitySource::Auto)), else
/// differentiated.
///
/// # Errors
/// A broken container ([`Error::Mcap`], with the byte offset), a missing topic
/// ([`Error::TopicNotFound`] listing the file's topics and schemas), another schema
/// ([`Error::WrongSchema`]), a malformed message ([`Error::Cdr`] with its index), missing
/// joints, repeated stamps, gaps, no messages. See [`Error`].
pub fn read_mcap<R: Read>(mut input: R, params: &ImportParams) -> Result<Recording, Error> {
    params.check()?;
    // Chunk CRCs checked over the whole chunk before its first record: one fast pass instead
    // of a hash update per record (25% less CPU on zstd chunks, 10% more on uncompressed
    // ones, which it reads twice), and a corrupt chunk yields no messages at all.
    let options = LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(RECORD_LIMIT);
    let mut reader = LinearReader::new_with_options(options);
    let mut state = State::new(params);
    let mut offset = 0u64;
    while let Some(event) = reader.next_event() {
        let mcap_error = |error, messages| Error::Mcap { messages, offset, error };
        match event.map_err(|e| mcap_error(e, state.messages))? {
            LinearReadEvent::ReadRequest(need) => {
                let buffer = reader.insert(need);
                let read = loop {
                    match input.read(buffer) {
                        Ok(read) => break read,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(e.into()),
                    }
                };
                reader.notify_read(read);
                offset += read as u64;
            }
            LinearReadEvent::Record { opcode, data } => {
                state.record(opcode, data).map_err(|e| match e {
                    Failure::Container(error) => mcap_error(error, state.messages),
                    Failure::Content(error) => error,
                })?;
            }
        }
    }
    state.finish()
}

enum Failure {
    Container(mcap::McapError),
    Content(Error),
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        Failure::Content(e)
    }
}

struct State<'p> {
    params: &'p ImportParams,
    /// `(id, name)` of each schema.
    schemas: Vec<(u16, String)>,
    /// `(topic, schema name)` of each channel, for the error when the topic is missing.
    channels: Vec<(String, String)>,
    /// Channel ids of the topic.
    wanted: Vec<u16>,
    /// The summary section repeats schemas and channels: ignore them there.
    past_data_end: bool,
    /// Messages of the topic so far (file order).
    messages: usize,
    /// The joint order, once known (`AsRecorded` takes the first message's).
    joints: Option<Vec<String>>,
    names: NameCache,
    ignored: BTreeSet<String>,
    stamps: Vec<i64>,
    positions: Vec<f64>,
    velocities: Vec<f64>,
    missing: MissingVelocity,
}

impl<'p> State<'p> {
    fn new(params: &'p ImportParams) -> Self {
        let joints = match &params.joints {
            JointOrder::Names(names) => Some(names.clone()),
            JointOrder::AsRecorded => None,
        };
        State {
            params,
            schemas: Vec::new(),
            channels: Vec::new(),
            wanted: Vec::new(),
            past_data_end: false,
            messages: 0,
            joints,
            names: NameCache::default(),
            ignored: BTreeSet::new(),
            stamps: Vec::new(),
            positions: Vec::new(),
            velocities: Vec::new(),
            missing: MissingVelocity::None,
        }
    }

    fn record(&mut self, opcode: u8, data: &[u8]) -> Result<(), Failure> {
        if self.past_data_end {
            return Ok(());
        }
        match opcode {
            op::MESSAGE => {
                let Some((head, payload)) = data.split_first_chunk::<MESSAGE_HEADER>() else {
                    return Err(Failure::Container(mcap::McapError::UnexpectedEof));
                };
                let channel = u16::from_le_bytes([head[0], head[1]]);
                if self.wanted.contains(&channel) {
                    self.message(payload)?;
                }
            }
            op::SCHEMA | op::CHANNEL => {
                match mcap::parse_record(opcode, data).map_err(Failure::Container)? {
                    Record::Schema { header, .. } => self.schemas.push((header.id, header.name)),
                    Record::Channel(channel) => self.channel(channel)?,
                    _ => {}
                }
            }
            op::DATA_END => self.past_data_end = true,
            _ => {}
        }
        Ok(())
    }

    fn channel(&mut self, channel: mcap::records::Channel) -> Result<(), Error> {
        let schema = self
            .schemas
            .iter()
            .find(|(id, _)| *id == channel.schema_id && channel.schema_id != 0)
            .map_or("(no schema)", |(_, name)| name.as_str());
        if channel.topic == self.params.topic {
            if schema != JOINT_STATE_SCHEMA || channel.message_encoding != "cdr" {
                return Err(Error::WrongSchema {
                    topic: channel.topic,
                    found: schema.to_string(),
                    encoding: channel.message_encoding,
                });
            }
            self.wanted.push(channel.id);
        }
        let entry = (channel.topic, schema.to_string());
        if !self.channels.contains(&entry) {
            self.channels.push(entry);
        }
        Ok(())
    }

    fn message(&mut self, payload: &[u8]) -> Result<(), Error> {
        let index = self.messages;
        let m = cdr::decode(payload).map_err(|problem| Error::Cdr { index, problem })?;
        let count = m.name_count();
        if m.position.len() != count {
            let len = m.position.len();
            return Err(Error::FieldLength { index, field: "position", len, names: count });
        }
        let has_velocity = m.velocity.len() == count && count > 0;
        if m.velocity.len() != 0 && !has_velocity {
            let len = m.velocity.len();
            return Err(Error::FieldLength { index, field: "velocity", len, names: count });
        }
        let joints = match &self.joints {
            Some(joints) => joints,
            None => self
                .joints
                .insert(m.names().map(|n| String::from_utf8_lossy(n).into_owned()).collect()),
        };
        let map = self.names.columns(&m, index, joints, &mut self.ignored)?;
        for (&column, joint) in map.iter().zip(joints) {
            let at = || format!("message {index}");
            // `columns` only returns indices below `count`, the length of both arrays.
            let q = m.position.get(column).unwrap_or(f64::NAN);
            if !q.is_finite() {
                return Err(Error::NonFinite {
                    at: at(),
                    what: format!("position of {joint}"),
                    value: q,
                });
            }
            self.positions.push(q);
            let v = if has_velocity { m.velocity.get(column).unwrap_or(f64::NAN) } else { 0.0 };
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    at: at(),
                    what: format!("velocity of {joint}"),
                    value: v,
                });
            }
            self.velocities.push(v);
        }
        if !has_velocity && matches!(self.missing, MissingVelocity::None) {
            self.missing = MissingVelocity::Message(index);
        }
        self.stamps.push(m.stamp_ns());
        self.messages += 1;
        Ok(())
    }

    fn finish(self) -> Result<Recording, Error> {
        if self.wanted.is_empty() {
            return Err(Error::TopicNotFound {
                topic: self.params.topic.clone(),
                available: self.channels,
            });
        }
        let Some(joint_names) = self.joints.filter(|_| self.messages > 0) else {
            return Err(Error::Empty {
                what: format!("topic {} has no messages", self.params.topic),
            });
        };
        let dof = joint_names.len();
        // Sort by stamp, ties by file order, so a repeated stamp names its two messages.
        let mut order: Vec<usize> = (0..self.stamps.len()).collect();
        if !self.stamps.windows(2).all(|w| w[0] < w[1]) {
            order.sort_by_key(|&i| (self.stamps[i], i));
        }
        for w in order.windows(2) {
            if self.stamps[w[0]] == self.stamps[w[1]] {
                return Err(Error::DuplicateStamp {
                    first: w[0],
                    second: w[1],
                    stamp_ns: self.stamps[w[0]],
                });
            }
        }
        let start = self.stamps[order[0]];
        let sorted = order.iter().enumerate().all(|(k, &i)| k == i);
        // Recordings are usually in order already: then the arrays move, not copy.
        let gather = |values: Vec<f64>| -> Vec<f64> {
            if sorted {
                return values;
            }
            order.iter().flat_map(|&i| &values[i * dof..(i + 1) * dof]).copied().collect()
        };
        let samples = Samples {
            // Differences of integer stamps first: f64 seconds since 1970 keep only ~0.2 us.
            t: order.iter().map(|&i| (self.stamps[i] - start) as f64 * 1e-9).collect(),
            positions: gather(self.positions),
            velocities: gather(self.velocities),
            joint_names,
            missing: self.missing,
            start_ns: Some(start),
            ignored_joints: self.ignored.into_iter().collect(),
        };
        finish(samples, self.params)
    }
}

/// The column of each wanted joint in the last message's `name` array, rebuilt only when a
/// message's names differ from the last one's (publishers repeat the same list), so the
/// common path compares bytes and allocates nothing.
#[derive(Debug, Default)]
struct NameCache {
    valid: bool,
    /// The last message's encoded name sequence ([`JointState::names_raw`]).
    raw: Vec<u8>,
    /// The names of the last message, concatenated, and where each ends.
    bytes: Vec<u8>,
    ends: Vec<usize>,
    /// `columns[j]` = position of wanted joint j in that message.
    columns: Vec<usize>,
}

impl NameCache {
    fn same_names(&mut self, m: &JointState<'_>) -> bool {
        if !self.valid || m.name_count() != self.ends.len() {
            return false;
        }
        if self.raw == m.names_raw() {
            return true;
        }
        let mut start = 0;
        for (name, &end) in m.names().zip(&self.ends) {
            if self.bytes.get(start..end) != Some(name) {
                return false;
            }
            start = end;
        }
        // The same names with other padding bytes: remember this encoding.
        self.raw.clear();
        self.raw.extend_from_slice(m.names_raw());
        true
    }

    fn columns(
        &mut self,
        m: &JointState<'_>,
        index: usize,
        joints: &[String],
        ignored: &mut BTreeSet<String>,
    ) -> Result<&[usize], Error> {
        if self.same_names(m) {
            return Ok(&self.columns);
        }
        self.valid = false;
        self.raw.clear();
        self.raw.extend_from_slice(m.names_raw());
        self.bytes.clear();
        self.ends.clear();
        let mut found = Vec::with_capacity(m.name_count());
        for name in m.names() {
            self.bytes.extend_from_slice(name);
            self.ends.push(self.bytes.len());
            found.push(String::from_utf8_lossy(name).into_owned());
        }
        self.columns = match_names(&found, joints, &format!("message {index}"), ignored)?;
        self.valid = true;
        Ok(&self.columns)
    }
}

/// The position of each of `joints` in `found`; names of `found` not wanted go to `ignored`.
pub(crate) fn match_names(
    found: &[String],
    joints: &[String],
    at: &str,
    ignored: &mut BTreeSet<String>,
) -> Result<Vec<usize>, Error> {
    for (i, name) in found.iter().enumerate() {
        if found[..i].contains(name) {
            return Err(Error::DuplicateJoint { at: at.to_string(), name: name.clone() });
        }
    }
    let mut missing = Vec::new();
    let mut columns = Vec::with_capacity(joints.len());
    for joint in joints {
        match found.iter().position(|f| f == joint) {
            Some(c) => columns.push(c),
            None => missing.push(joint.clone()),
        }
    }
    if !missing.is_empty() {
        return Err(Error::MissingJoints { at: at.to_string(), missing, found: found.to_vec() });
    }
    for name in found {
        if !joints.contains(name) && !ignored.contains(name) {
            ignored.insert(name.clone());
        }
    }
    Ok(columns)
}
