//! Logging set-up shared by the project's binaries: human-readable lines on stderr (stdout is
//! kept for the JSON lines tools read), filtered by `RUST_LOG` or the binary's default; the
//! progress bar of long commands.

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

/// A progress bar of `total` steps for a long command, labelled `what`: drawn on stderr when it
/// is a terminal, hidden in a pipe or a log file (indicatif's default).
pub fn progress(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    let style = indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({per_sec}, {eta} left)")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_owned());
    bar
}
