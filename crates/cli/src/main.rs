//! `nullspace`: learn constraints and null-space policies from your own recorded data.
//!
//! Each subcommand lives in its own module; errors are reported as one line on stderr
//! with a non-zero exit status.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `println!` that never panics: a closed stdout (`| head`, a full disk) must not abort a
/// command whose results are already on disk, so write errors on the report are ignored.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// A `warning: ...` line on stderr that never panics (see `say!`).
macro_rules! warning {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), "warning: {}", format_args!($($arg)*));
    }};
}

/// Refuses an output path without the extension the command writes (`wanted`), or equal
/// to the input, so a slip of `--out` cannot overwrite the recording it learns from.
fn check_output(out: &std::path::Path, data: &std::path::Path, wanted: &str) -> anyhow::Result<()> {
    let ext = out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    anyhow::ensure!(
        ext.as_deref() == Some(wanted),
        "--out {}: this command writes a .{wanted} file",
        out.display()
    );
    anyhow::ensure!(
        out != data,
        "--out {} is the input data file; choose another name",
        out.display()
    );
    Ok(())
}

mod fk;
mod import;
mod jacobians;
mod learn_constraint;
mod policy;
mod rollout;
mod scale;
mod separate;
mod simulate;

/// Learn robot constraints and null-space policies from demonstrations.
#[derive(Debug, Parser)]
#[command(name = "nullspace", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Forward kinematics and Jacobians of a robot at one configuration.
    Fk(fk::Args),
    /// Add the Jacobian at the joint positions of a recording (the first n columns of x).
    Jacobians(jacobians::Args),
    /// Generate demonstration data with a simulator.
    #[command(subcommand)]
    Simulate(simulate::Simulate),
    /// Learn the constraint matrix Lambda of each constraint set in a data file.
    LearnConstraint(learn_constraint::Args),
    /// Learn an unconstrained policy (CPL or CCL) from null-space observations.
    ///
    /// The fit is judged by how much data each local model got: no training sample in any
    /// receptive field (a --width far too small) is an error and writes nothing; a warning
    /// line on stderr says when most local models got no samples or fewer effective samples
    /// than their coefficients (--width too small, or too many --models), or when every
    /// field covers all samples so the models coincide (--width too large).
    LearnPolicy(policy::LearnArgs),
    /// Predict the unconstrained policy on the states of a data file.
    Predict(policy::PredictArgs),
    /// Read joint recordings (ROS 2 bags, CSV) into a data file of t, x, u.
    Import(import::Args),
    /// Run a learned policy in closed loop under the true surface from a file's starts.
    Rollout(rollout::Args),
    /// Estimate the null-space component of u (task part removed); u_obs keeps the input's u.
    Separate(separate::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fk(args) => fk::run(args),
        Command::Jacobians(args) => jacobians::run(args),
        Command::Simulate(cmd) => simulate::run(cmd),
        Command::LearnConstraint(args) => learn_constraint::run(args),
        Command::LearnPolicy(args) => policy::learn(args),
        Command::Predict(args) => policy::predict(args),
        Command::Import(args) => import::run(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Separate(args) => separate::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // One clear line: the chain of contexts, outermost first.
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
