//! Running the `nullspace` binary: one place for how a run is started, how its ending is
//! checked and how its output is read, so every failure message names the arguments and
//! shows what the command said.

use std::path::Path;
use std::process::{Command, Output};

/// The `nullspace` binary under test, with no arguments yet.
pub(crate) fn nullspace() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nullspace"))
}

/// `nullspace ARGS...` as the test wrote it, for failure messages.
fn shown(cmd: &Command) -> String {
    let args: Vec<_> = cmd.get_args().map(|a| a.to_string_lossy()).collect();
    format!("`nullspace {}`", args.join(" "))
}

/// Runs `cmd`, asserts that it succeeded (the message shows the arguments and stderr)
/// and returns its output.
pub(crate) fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        shown(cmd),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// What the command wrote on stdout or stderr, as text.
pub(crate) fn text(bytes: &[u8]) -> String {
    String::from_utf8(bytes.to_vec()).unwrap()
}

/// [`run_ok`]'s stdout.
pub(crate) fn stdout_ok(cmd: &mut Command) -> String {
    text(&run_ok(cmd).stdout)
}

/// Runs `cmd`, asserts that it failed with `needle` in its stderr and returns its output.
pub(crate) fn run_failed(cmd: &mut Command, needle: &str) -> Output {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "{} succeeded; stdout: {}stderr: {stderr}",
        shown(cmd),
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(stderr.contains(needle), "{needle:?} not in the stderr of {}: {stderr}", shown(cmd));
    out
}

/// [`run_failed`]'s stderr.
pub(crate) fn run_err(cmd: &mut Command, needle: &str) -> String {
    text(&run_failed(cmd, needle).stderr)
}

/// [`run_err`] for a command's own errors (not clap's usage errors), which are one line.
pub(crate) fn run_err_line(cmd: &mut Command, needle: &str) -> String {
    let err = run_err(cmd, needle);
    assert_eq!(err.lines().count(), 1, "one line from {}: {err}", shown(cmd));
    err
}

/// A path as a command-line argument.
pub(crate) fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A JSON file the command wrote.
pub(crate) fn read_json(file: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap()
}
