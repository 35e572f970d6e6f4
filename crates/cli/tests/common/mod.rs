//! Helpers shared by the shell tests: run the built `aha`, read what it printed, pass paths as arguments.

use std::path::Path;
use std::process::{Command, Output};

/// Run the `aha` binary of this build with `args`.
pub fn aha(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aha")).args(args).output().expect("run aha")
}

/// Everything the command printed, stdout then stderr.
pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A path as a command-line argument.
pub fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}
