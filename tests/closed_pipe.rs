//! A tool whose reader goes away (`asv sim --compare | head -1`) ends quietly by SIGPIPE, as Unix
//! tools do: no panic message, no partial error on stderr.

mod common;

use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};

#[test]
fn a_closed_stdout_ends_the_tool_by_sigpipe_not_a_panic() {
    let mut child = Command::new(common::asv())
        .args(["sim", "--compare", "--json"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("asv sim");
    // The read end closes before the tool writes: its first write gets EPIPE.
    drop(child.stdout.take());
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut stderr)
        .expect("read stderr");
    let status = child.wait().expect("wait");
    assert_eq!(status.signal(), Some(libc::SIGPIPE), "{status:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
