//! Loopback endpoints for processes started together (the simulator's demo, the tests): a free
//! TCP or UDP port on 127.0.0.1, as a Zenoh endpoint.
//!
//! The ports lie below the kernel's ephemeral range, from which it picks the source port of
//! every outgoing connection: a port freed there a moment ago can be taken by any process's
//! connection before the process it was meant for binds it ("address already in use"). Below
//! the range only another caller picking the same port can take it, and each pick is checked
//! by binding it.

use std::net::{TcpListener, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// Where the ports are drawn from when the kernel's range cannot be read (Linux's default
/// ephemeral range starts at 32768).
const DEFAULT_EPHEMERAL_START: u16 = 32_768;
/// How many ports below the ephemeral range are drawn from.
const SPAN: u16 = 12_000;
/// Draws before giving up.
const ATTEMPTS: usize = 500;

/// A loopback TCP port that was free a moment ago.
pub fn free_loopback_tcp_port() -> std::io::Result<u16> {
    free_port(|port| TcpListener::bind(("127.0.0.1", port)).is_ok())
}

/// A `tcp/127.0.0.1:PORT` endpoint on a port that was free a moment ago.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    Ok(format!("tcp/127.0.0.1:{}", free_loopback_tcp_port()?))
}

/// A `quic/127.0.0.1:PORT` endpoint (a secure swarm's links) on a UDP port that was free a
/// moment ago.
pub fn free_loopback_quic_endpoint() -> std::io::Result<String> {
    let port = free_port(|port| UdpSocket::bind(("127.0.0.1", port)).is_ok())?;
    Ok(format!("quic/127.0.0.1:{port}"))
}

/// A port below the ephemeral range that `binds` could bind.
fn free_port(binds: impl Fn(u16) -> bool) -> std::io::Result<u16> {
    let start = ephemeral_start().saturating_sub(SPAN).max(1024);
    let span = u64::from(ephemeral_start().saturating_sub(start).max(1));
    for _ in 0..ATTEMPTS {
        let port = start + (draw() % span) as u16;
        if binds(port) {
            return Ok(port);
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AddrInUse,
        format!("no free loopback port in {start}..{} after {ATTEMPTS} tries", u64::from(start) + span),
    ))
}

/// The first port of the kernel's ephemeral range.
fn ephemeral_start() -> u16 {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(DEFAULT_EPHEMERAL_START)
}

/// A pseudo-random number that differs between processes and between calls.
fn draw() -> u64 {
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let seed = nanos ^ (u64::from(std::process::id()) << 32) ^ CALLS.fetch_add(1, Ordering::Relaxed);
    // SplitMix64's finaliser: neighbouring seeds give unrelated numbers.
    let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_come_from_below_the_ephemeral_range_and_bind() {
        let start = ephemeral_start();
        for _ in 0..50 {
            let endpoint = free_loopback_endpoint().expect("a port");
            let port: u16 = endpoint.rsplit(':').next().and_then(|p| p.parse().ok()).expect("a port number");
            assert!(port < start && port >= start.saturating_sub(SPAN), "{endpoint}");
            TcpListener::bind(("127.0.0.1", port)).expect("still free");
        }
    }
}
