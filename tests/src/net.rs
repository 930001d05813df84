//! Loopback endpoints for tests: a free TCP port on 127.0.0.1, as a Zenoh endpoint.

use std::net::TcpListener;

/// A `tcp/127.0.0.1:PORT` endpoint on a port that was free a moment ago. The OS hands out
/// ephemeral ports round-robin, so reuse by another test before we bind it is unlikely.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    let listener = TcpListener::bind("127.0.0.1:0")?;
    let port = listener.local_addr()?.port();
    drop(listener);
    Ok(format!("tcp/127.0.0.1:{port}"))
}
