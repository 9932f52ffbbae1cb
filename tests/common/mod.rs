//! Shared by the CLI tests that need a virtual robot: `facetwin emulate` on a pseudo-terminal.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// The emulator process, killed when dropped.
pub struct Killed(
    Child,
    #[allow(dead_code)] BufReader<std::process::ChildStdout>,
);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `facetwin emulate ARGS` and returns it with the pty path it prints.
pub fn start_emulator(args: &[&str]) -> (Killed, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .arg("emulate")
        .args(args)
        .args(["--for-secs", "120"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn emulator");
    let stdout = child.stdout.take().expect("piped stdout");
    let mut line = String::new();
    let mut reader = BufReader::new(stdout);
    reader
        .read_line(&mut line)
        .expect("emulator prints its path");
    let path = line
        .split_whitespace()
        .last()
        .expect("path on the first line")
        .to_string();
    assert!(path.starts_with("/dev/"), "first line: {line}");
    (Killed(child, reader), path)
}
