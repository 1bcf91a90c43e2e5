//! `nullspace import`: ROS 2 bags (MCAP, `sensor_msgs/msg/JointState`) and CSV files to a
//! data file of `t`, `x` (joint positions) and `u` (joint velocities), SPEC section 12.

use std::fmt::Write as _;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{ArgMatches, FromArgMatches};
use nullspace_data::{Dataset, Matrix, Metadata};
use nullspace_import::{
    read_csv, read_mcap, ImportParams, JointOrder, Recording, Smoothing, VelocityOrigin,
    VelocitySource,
};

/// The flags as clap parses them; [`Args`] adds the order of the input files.
#[derive(Debug, clap::Args)]
struct Flags {
    /// A ROS 2 bag in MCAP storage; repeat for several recordings (one group each, in the
    /// order given, together with --csv).
    #[arg(long, value_name = "FILE.mcap")]
    mcap: Vec<PathBuf>,
    /// A CSV file `t,q1,...,qn` under a header line (joint names or q1..qn); repeatable.
    #[arg(long, value_name = "FILE.csv")]
    csv: Vec<PathBuf>,
    /// The topic of sensor_msgs/msg/JointState messages in the bags.
    #[arg(long, default_value = "/joint_states")]
    topic: String,
    /// The joint order: the robot's movable joints base to tip, matched by name
    /// (iiwa7, lwr4 or a URDF file).
    #[arg(long, value_name = "iiwa7|lwr4|PATH.urdf", conflicts_with = "joints")]
    robot: Option<String>,
    /// The joint order as comma-separated joint names.
    #[arg(long, value_name = "NAMES")]
    joints: Option<String>,
    /// Velocities: the recorded ones when every message has them (auto), always the
    /// recorded ones, or always differentiated positions.
    #[arg(long, value_enum, default_value = "auto")]
    velocity: Velocity,
    /// Differentiate with a local quadratic fit over +-K samples instead of three points.
    #[arg(long, value_name = "K")]
    smooth: Option<usize>,
    /// Keep recordings with gaps (steps over 10x the median period) instead of refusing them.
    #[arg(long)]
    allow_gaps: bool,
    /// Output data set (.npz).
    #[arg(long, value_name = "FILE.npz")]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Velocity {
    Auto,
    Recorded,
    Differentiate,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Mcap,
    Csv,
}

/// Arguments of `nullspace import`: the flags and the input files in command-line order
/// (clap keeps `--mcap` and `--csv` values apart; their indices give the order).
#[derive(Debug)]
pub struct Args {
    flags: Flags,
    inputs: Vec<(Kind, PathBuf)>,
}

impl FromArgMatches for Args {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        let mut inputs = Vec::new();
        for (kind, id) in [(Kind::Mcap, "mcap"), (Kind::Csv, "csv")] {
            if let (Some(indices), Some(paths)) =
                (matches.indices_of(id), matches.get_many::<PathBuf>(id))
            {
                inputs.extend(indices.zip(paths).map(|(i, p)| (i, kind, p.clone())));
            }
        }
        inputs.sort_by_key(|(i, ..)| *i);
        let inputs = inputs.into_iter().map(|(_, kind, path)| (kind, path)).collect();
        Ok(Args { flags: Flags::from_arg_matches(matches)?, inputs })
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        *self = Args::from_arg_matches(matches)?;
        Ok(())
    }
}

impl clap::Args for Args {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        Flags::augment_args(cmd)
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Flags::augment_args_for_update(cmd)
    }
}

/// Runs `nullspace import`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let Args { flags, inputs } = args;
    if inputs.is_empty() {
        bail!("give at least one recording: --mcap FILE.mcap or --csv FILE.csv");
    }
    for (_, path) in &inputs {
        crate::check_output(&flags.out, path, "npz")?;
    }
    let joints = joint_order(&flags)?;
    if matches!(joints, JointOrder::AsRecorded) && inputs.iter().any(|(k, _)| *k == Kind::Mcap) {
        bail!("--mcap needs the joint order: give --robot iiwa7|lwr4|PATH.urdf or --joints NAMES");
    }
    let params = ImportParams {
        topic: flags.topic.clone(),
        joints,
        velocity: match flags.velocity {
            Velocity::Auto => VelocitySource::Auto,
            Velocity::Recorded => VelocitySource::Recorded,
            Velocity::Differentiate => VelocitySource::Differentiate,
        },
        smoothing: match flags.smooth {
            None => Smoothing::None,
            Some(half_width) => Smoothing::LocalQuadratic { half_width },
        },
        allow_gaps: flags.allow_gaps,
        ..ImportParams::default()
    };
    params.check().context("--topic/--joints/--smooth")?;

    let mut recordings = Vec::with_capacity(inputs.len());
    for (kind, path) in &inputs {
        let rec =
            read(*kind, path, &params).with_context(|| format!("reading {}", path.display()))?;
        if let Some((first_path, first)) =
            recordings.first().map(|(p, r): &(&Path, Recording)| (p, r))
        {
            if first.joint_names != rec.joint_names {
                bail!(
                    "{} has joints {:?}, {} has {:?}: one data file needs one joint order",
                    path.display(),
                    rec.joint_names,
                    first_path.display(),
                    first.joint_names
                );
            }
        }
        say!("{}", describe(path, *kind, &rec));
        recordings.push((path.as_path(), rec));
    }
    let data = dataset(&recordings)?;
    nullspace_data::write(&flags.out, &data).context("--out")?;
    say!(
        "wrote {}: t ({}), x and u ({} x {}){}",
        flags.out.display(),
        data.len(),
        data.len(),
        data.state_dim(),
        if recordings.len() > 1 {
            format!(", group ({} recordings)", recordings.len())
        } else {
            String::new()
        }
    );
    Ok(())
}

fn joint_order(flags: &Flags) -> anyhow::Result<JointOrder> {
    if let Some(robot) = &flags.robot {
        let chain = crate::fk::load_robot(robot, None, None)?;
        return Ok(JointOrder::Names(chain.joints().iter().map(|j| j.name.clone()).collect()));
    }
    match &flags.joints {
        None => Ok(JointOrder::AsRecorded),
        Some(list) => {
            let names: Vec<String> = list.split(',').map(|n| n.trim().to_string()).collect();
            if let Some(i) = names.iter().position(String::is_empty) {
                bail!("--joints {list:?}: entry {} is empty", i + 1);
            }
            Ok(JointOrder::Names(names))
        }
    }
}

fn read(kind: Kind, path: &Path, params: &ImportParams) -> anyhow::Result<Recording> {
    let file = std::fs::File::open(path)?;
    // Large buffers: the MCAP reader asks for whole chunks.
    let input = BufReader::with_capacity(1 << 16, file);
    Ok(match kind {
        Kind::Mcap => read_mcap(input, params)?,
        Kind::Csv => read_csv(input, params)?,
    })
}

/// One line a recording: what was read, matched and computed.
fn describe(path: &Path, kind: Kind, rec: &Recording) -> String {
    let mut s = format!(
        "{}: {} {}, {} joints matched",
        path.display(),
        rec.len(),
        if kind == Kind::Mcap { "messages" } else { "rows" },
        rec.dof()
    );
    if !rec.ignored_joints.is_empty() {
        let _ =
            write!(s, " ({} ignored: {})", rec.ignored_joints.len(), rec.ignored_joints.join(", "));
    }
    let _ = match rec.velocity_source {
        VelocityOrigin::Recorded => write!(s, ", velocity recorded"),
        VelocityOrigin::Differentiated(Smoothing::LocalQuadratic { half_width }) => {
            write!(s, ", velocity differentiated (local quadratic, +-{half_width} samples)")
        }
        VelocityOrigin::Differentiated(_) => write!(s, ", velocity differentiated (3-point)"),
        _ => write!(s, ", velocity {:?}", rec.velocity_source),
    };
    if let Some(rate) = rec.rate_hz() {
        let _ = write!(s, ", {rate:.1} Hz over {:.3} s", rec.t[rec.len() - 1] - rec.t[0]);
    }
    let _ = match rec
        .gaps
        .iter()
        .map(|g| g.step)
        .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
    {
        None => write!(s, ", no gaps"),
        Some(largest) => write!(s, ", {} gap(s), largest {largest:.3} s", rec.gaps.len()),
    };
    s
}

/// The data set of all recordings, one group each when there are several.
fn dataset(recordings: &[(&Path, Recording)]) -> anyhow::Result<Dataset> {
    let n: usize = recordings.iter().map(|(_, r)| r.len()).sum();
    let dof = recordings.first().map_or(0, |(_, r)| r.dof());
    let concat = |f: fn(&Recording) -> &[f64]| -> Vec<f64> {
        recordings.iter().flat_map(|(_, r)| f(r).iter().copied()).collect()
    };
    let x = Matrix::new(n, dof, concat(|r| &r.positions))?;
    let u = Matrix::new(n, dof, concat(|r| &r.velocities))?;
    let mut data = Dataset::from_states(x, u)?;
    data.t = Some(concat(|r| &r.t));
    if recordings.len() > 1 {
        data.group = Some(
            recordings
                .iter()
                .zip(0i64..)
                .flat_map(|((_, r), g)| std::iter::repeat_n(g, r.len()))
                .collect(),
        );
    }
    let sources: Vec<serde_json::Value> = recordings
        .iter()
        .map(|(path, r)| {
            serde_json::json!({
                "file": path.display().to_string(),
                "samples": r.len(),
                "joints": r.joint_names,
                "velocity": format!("{:?}", r.velocity_source),
                "start_ns": r.start_ns,
            })
        })
        .collect();
    data.meta = Metadata::new(concat!("nullspace-cli ", env!("CARGO_PKG_VERSION"), " import"));
    data.meta.config = Some(serde_json::json!({ "recordings": sources }).to_string());
    data.validate()?;
    Ok(data)
}
