//! Writes `sensor_msgs/msg/JointState` messages (little-endian CDR, as ROS 2 does) and MCAP
//! files of them with the mcap crate's writer, for the tests and the benchmark.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::Cursor;

/// The standard message definition (ros2msg), with its dependencies.
pub const JOINT_STATE_DEF: &str = "std_msgs/Header header\nstring[] name\nfloat64[] position\n\
float64[] velocity\nfloat64[] effort\n\
================================================================================\n\
MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// One JointState message in CDR.
pub fn joint_state(
    stamp_ns: i64,
    names: &[&str],
    position: &[f64],
    velocity: &[f64],
    effort: &[f64],
) -> Vec<u8> {
    // Four-byte encapsulation header (CDR little endian); alignment counts from its end.
    let mut out = vec![0u8, 1, 0, 0];
    fn pad(out: &mut Vec<u8>, size: usize) {
        while !(out.len() - 4).is_multiple_of(size) {
            out.push(0);
        }
    }
    fn u32_(out: &mut Vec<u8>, v: u32) {
        pad(out, 4);
        out.extend_from_slice(&v.to_le_bytes());
    }
    fn string(out: &mut Vec<u8>, s: &str) {
        u32_(out, s.len() as u32 + 1);
        out.extend_from_slice(s.as_bytes());
        out.push(0);
    }
    fn f64s(out: &mut Vec<u8>, v: &[f64]) {
        u32_(out, v.len() as u32);
        if !v.is_empty() {
            pad(out, 8);
        }
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    }
    u32_(&mut out, stamp_ns.div_euclid(1_000_000_000) as i32 as u32);
    u32_(&mut out, stamp_ns.rem_euclid(1_000_000_000) as u32);
    string(&mut out, "base");
    u32_(&mut out, names.len() as u32);
    for n in names {
        string(&mut out, n);
    }
    f64s(&mut out, position);
    f64s(&mut out, velocity);
    f64s(&mut out, effort);
    out
}

/// How to write a bag.
#[derive(Clone, Copy, Debug)]
pub struct BagOptions<'a> {
    pub topic: &'a str,
    pub schema: &'a str,
    pub encoding: &'a str,
    /// zstd chunks or uncompressed chunks.
    pub zstd: bool,
    /// lz4 chunks (over `zstd`).
    pub lz4: bool,
    /// Messages inside chunks (as rosbag2 writes) or as top-level records.
    pub chunked: bool,
    pub chunk_size: u64,
}

impl Default for BagOptions<'_> {
    fn default() -> Self {
        BagOptions {
            topic: "/joint_states",
            schema: "sensor_msgs/msg/JointState",
            encoding: "cdr",
            zstd: false,
            lz4: false,
            chunked: true,
            chunk_size: 64 * 1024,
        }
    }
}

/// An MCAP file of `messages` (CDR payloads with their log time) on one channel.
pub fn bag(options: BagOptions<'_>, messages: &[(u64, Vec<u8>)]) -> Vec<u8> {
    let mut buffer = Vec::new();
    let compression = match (options.lz4, options.zstd) {
        (true, _) => Some(mcap::Compression::Lz4),
        (false, true) => Some(mcap::Compression::Zstd),
        (false, false) => None,
    };
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(options.chunk_size))
        .use_chunks(options.chunked)
        .compression_threads(0)
        .create(Cursor::new(&mut buffer))
        .expect("writer");
    let schema =
        writer.add_schema(options.schema, "ros2msg", JOINT_STATE_DEF.as_bytes()).expect("schema");
    let channel = writer
        .add_channel(schema, options.topic, options.encoding, &BTreeMap::new())
        .expect("channel");
    for (sequence, (log_time, data)) in messages.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: sequence as u32,
            log_time: *log_time,
            publish_time: *log_time,
        };
        writer.write_to_known_channel(&header, data).expect("message");
    }
    writer.finish().expect("finish");
    drop(writer);
    buffer
}

/// The seven LWR 4 joint names.
pub const LWR4: [&str; 7] = [
    "lwr4_joint_1",
    "lwr4_joint_2",
    "lwr4_joint_3",
    "lwr4_joint_4",
    "lwr4_joint_5",
    "lwr4_joint_6",
    "lwr4_joint_7",
];

/// `count` messages of the seven LWR 4 joints at `rate` Hz from stamp 1.7e18 ns, positions
/// `sin(t + j)` and velocities `cos(t + j)`; each with its log time.
pub fn lwr4_messages(count: usize, rate: f64) -> Vec<(u64, Vec<u8>)> {
    let start = 1_700_000_000_000_000_000i64;
    (0..count)
        .map(|i| {
            let t = i as f64 / rate;
            let stamp = start + (t * 1e9).round() as i64;
            let q: Vec<f64> = (0..7).map(|j| (t + j as f64).sin()).collect();
            let v: Vec<f64> = (0..7).map(|j| (t + j as f64).cos()).collect();
            (stamp as u64, joint_state(stamp, &LWR4, &q, &v, &[0.0; 7]))
        })
        .collect()
}
