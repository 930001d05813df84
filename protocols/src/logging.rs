//! Logging set-up shared by the project's binaries: human-readable lines on stderr (stdout is
//! kept for the JSON lines tools read), filtered by `RUST_LOG` or the binary's default.

/// Zenoh warns "Scouting delay elapsed before start conditions are met" whenever a peer it is
/// told to connect to is not up yet when the session opens, which is how processes started in
/// any order meet; the bus logs that case itself at info level.
const QUIET_ZENOH: &str = "zenoh::net::runtime::orchestrator=error";

/// Installs the stderr subscriber; `default_filter` applies when `RUST_LOG` is unset.
pub fn init(default_filter: &str) {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("{default_filter},{QUIET_ZENOH}"))),
        )
        .init();
}
