//! Shared by the CLI tests that need a virtual robot: `facetwin emulate` on a pseudo-terminal.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

/// The emulator process, killed when dropped. Its stdout lines after the first arrive on a
/// channel (a thread reads them), so a test can wait for what the device reports.
pub struct Killed(Child, #[allow(dead_code)] Receiver<String>);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[allow(dead_code)]
impl Killed {
    /// Waits up to `within` for a stdout line containing `needle`; returns it and when it came.
    pub fn wait_for_line(&self, needle: &str, within: Duration) -> Option<(String, Instant)> {
        let deadline = Instant::now() + within;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.1.recv_timeout(left) {
                Ok(line) if line.contains(needle) => return Some((line, Instant::now())),
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => return None,
            }
        }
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
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for l in reader.lines() {
            let Ok(l) = l else { break };
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    (Killed(child, rx), path)
}
