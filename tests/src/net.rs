//! Loopback ports for tests that bind real UDP sockets, and the shell step of the tests that
//! build their own network (namespaces, veth, netem).

use std::net::{SocketAddr, UdpSocket};
use std::process::Command;

/// A `127.0.0.1` address whose UDP port was free a moment ago: bound to port 0, read back and
/// released, for a socket (or a child process) that binds it next. Another process may take
/// it in between; the tests accept that race.
pub fn free_port() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .expect("bind 127.0.0.1:0")
        .local_addr()
        .expect("local address of a bound socket")
}

/// Runs `args` (`["ip", "netns", "add", "x"]`); `Err` with the command line and its stderr
/// when it cannot start or exits non-zero, so a test can print why it skips.
pub fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0])
        .args(&args[1..])
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}
