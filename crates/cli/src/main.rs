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

/// Writes `bytes` to `path` atomically: readers see the old file or the complete new one.
///
/// The temporary file is uniquely named in the target's folder (so the final rename never
/// crosses file systems and two runs writing outputs with the same stem cannot collide)
/// and removed if anything fails, like `nullspace_data::write` and `Policy::save`.
fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".nullspace-").suffix(".tmp");
    // Temporary files are private (0600); the output should get the permissions
    // `File::create` would give (0666 less the umask), or keep those of the file it replaces.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(folder)?;
    if let Ok(old) = std::fs::metadata(path) {
        tmp.as_file().set_permissions(old.permissions())?;
    }
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

mod fk;
mod learn_constraint;
mod policy;
mod scale;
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fk(args) => fk::run(args),
        Command::Simulate(cmd) => simulate::run(cmd),
        Command::LearnConstraint(args) => learn_constraint::run(args),
        Command::LearnPolicy(args) => policy::learn(args),
        Command::Predict(args) => policy::predict(args),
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
