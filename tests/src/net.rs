//! Loopback ports for tests that bind real UDP sockets.

use std::net::{SocketAddr, UdpSocket};

/// A `127.0.0.1` address whose UDP port was free a moment ago: bound to port 0, read back and
/// released, for a socket (or a child process) that binds it next. Another process may take
/// it in between; the tests accept that race.
pub fn free_port() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .expect("bind 127.0.0.1:0")
        .local_addr()
        .expect("local address of a bound socket")
}
