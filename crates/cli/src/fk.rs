//! `nullspace fk`: forward kinematics and both Jacobians at one configuration.

use std::fmt::Write as _;
use std::io::Write as _;

use anyhow::{bail, Context};
use nullspace_kinematics::{models, Chain, Jacobians};

/// `--robot iiwa7|lwr4|PATH.urdf [--base LINK --tip LINK]`, for every command that takes
/// a chain between two links.
#[derive(Debug, clap::Args)]
pub(crate) struct ChainArgs {
    /// The robot: `iiwa7`, `lwr4` (shipped models) or the path of a URDF file.
    #[arg(long, value_name = "iiwa7|lwr4|PATH.urdf")]
    pub(crate) robot: String,
    /// Base link of the chain (default: the root link).
    #[arg(long, value_name = "LINK")]
    pub(crate) base: Option<String>,
    /// Tip link of the chain (default: the only leaf below the base).
    #[arg(long, value_name = "LINK")]
    pub(crate) tip: Option<String>,
}

impl ChainArgs {
    /// The chain these arguments name.
    pub(crate) fn load(&self) -> anyhow::Result<Chain> {
        load_robot(&self.robot, self.base.as_deref(), self.tip.as_deref())
    }
}

/// Arguments of `nullspace fk`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    chain: ChainArgs,
    /// Joint values, comma-separated, base to tip (rad for revolute, m for prismatic).
    #[arg(long, value_name = "q1,...,qn", allow_hyphen_values = true)]
    q: String,
    /// Print one JSON object (position, rotation, geometric_jacobian, frame_jacobian).
    #[arg(long)]
    json: bool,
}

/// The JSON document of `nullspace fk` (`docs/kinematics.md`).
#[derive(Debug, serde::Serialize)]
struct Output {
    position: [f64; 3],
    /// Row-major; column j is the tip frame's axis j in the base frame.
    rotation: [[f64; 3]; 3],
    /// 6 x n: linear velocity of the tip origin, then angular velocity (base frame).
    geometric_jacobian: Vec<Vec<f64>>,
    /// 9 x n: d/dq [p; x_axis; y_axis].
    frame_jacobian: Vec<Vec<f64>>,
}

/// Runs `nullspace fk`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let chain = args.chain.load()?;
    let q = parse_configuration(&args.q)?;
    let mut jacobians = Jacobians::new(chain.dof());
    chain
        .jacobians_into(&q, &mut jacobians)
        .with_context(|| format!("--q for {} ({} joints)", args.chain.robot, chain.dof()))?;
    let n = chain.dof();
    let rows = |buffer: &[f64], count: usize| -> Vec<Vec<f64>> {
        (0..count).map(|r| buffer[r * n..(r + 1) * n].to_vec()).collect()
    };
    let output = Output {
        position: jacobians.pose().position,
        rotation: jacobians.pose().rotation,
        geometric_jacobian: rows(jacobians.geometric(), 6),
        frame_jacobian: rows(jacobians.frame(), 9),
    };
    let text = if args.json {
        // serde_json writes the shortest text that reads back to the same f64.
        serde_json::to_string(&output)? + "\n"
    } else {
        text(&chain, &q, &output)
    };
    // Not `print!`, which panics when stdout is closed early (`| head`).
    std::io::stdout().write_all(text.as_bytes()).context("writing to stdout")
}

/// The chain of `--robot iiwa7|lwr4|PATH.urdf` between `base` and `tip` (default: the
/// root link and the only leaf below it), for every command taking `--robot`.
pub(crate) fn load_robot(
    robot: &str,
    base: Option<&str>,
    tip: Option<&str>,
) -> anyhow::Result<Chain> {
    let shipped = |xml: &str| {
        Chain::from_urdf_str_between(xml, base, tip).with_context(|| format!("robot {robot}"))
    };
    match (robot, base, tip) {
        // The default ends need no parse: the constructors are cached.
        ("iiwa7", None, None) => Ok(Chain::iiwa7()),
        ("lwr4", None, None) => Ok(Chain::lwr4()),
        ("iiwa7", ..) => shipped(models::IIWA7_URDF),
        ("lwr4", ..) => shipped(models::LWR4_URDF),
        (path, ..) => Chain::from_urdf_file_between(path, base, tip)
            .with_context(|| format!("loading robot from {path}")),
    }
}

/// Parses `q1,...,qn`, naming the entry that is not a number.
fn parse_configuration(text: &str) -> anyhow::Result<Vec<f64>> {
    if text.trim().is_empty() {
        bail!("--q is empty: give one value per joint, e.g. --q 0.1,0.2");
    }
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            item.trim().parse::<f64>().with_context(|| {
                format!("--q: entry {} ({:?}) is not a number", i + 1, item.trim())
            })
        })
        .collect()
}

/// The human-readable form: labelled, aligned columns.
fn text(chain: &Chain, q: &[f64], out: &Output) -> String {
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "robot {} ({} joints), base {}, tip {}",
        chain.robot_name(),
        chain.dof(),
        chain.base_link(),
        chain.tip_link()
    );
    let _ = writeln!(s, "q        {}", row(q));
    let _ = writeln!(s, "\nposition {}", row(&out.position));
    let _ = writeln!(s, "\nrotation (columns: tip x, y, z axes)");
    for r in &out.rotation {
        let _ = writeln!(s, "         {}", row(r));
    }
    let _ = writeln!(s, "\njoints");
    for (i, joint) in chain.joints().iter().enumerate() {
        let _ = writeln!(s, "  q{:<6} {} ({})", i + 1, joint.name, joint.kind);
    }
    let header = (1..=chain.dof()).map(|i| format!("{:>12}", format!("q{i}"))).collect::<String>();
    let _ = writeln!(s, "\ngeometric jacobian (6 x {})\n         {header}", chain.dof());
    for (label, r) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().zip(&out.geometric_jacobian) {
        let _ = writeln!(s, "{label:<9}{}", row(r));
    }
    let _ = writeln!(
        s,
        "\nframe jacobian d/dq [p; x_axis; y_axis] (9 x {})\n         {header}",
        chain.dof()
    );
    for (label, r) in
        ["px", "py", "pz", "x_x", "x_y", "x_z", "y_x", "y_y", "y_z"].iter().zip(&out.frame_jacobian)
    {
        let _ = writeln!(s, "{label:<9}{}", row(r));
    }
    s
}

fn row(values: &[f64]) -> String {
    values.iter().map(|v| format!("{v:>12.6}")).collect()
}
