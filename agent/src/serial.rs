//! The byte port the device drivers run over: a trait a serial port (or a test's pipe) gives,
//! and opening a serial device with the settings the drivers need.

use std::io::{self, Read, Write};
use std::time::Duration;

/// A byte stream with a read timeout: what the Dynamixel and RPLidar drivers need of a port.
pub trait Port: Read + Write + Send {
    /// Reads return `io::ErrorKind::TimedOut` after this long without a byte.
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
    /// Throws away bytes received and not yet read.
    fn discard_input(&mut self) -> io::Result<()>;
}

impl Port for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        serialport::SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }

    fn discard_input(&mut self) -> io::Result<()> {
        serialport::SerialPort::clear(self, serialport::ClearBuffer::Input).map_err(io::Error::from)
    }
}

/// Why a port did not open.
#[derive(Debug, thiserror::Error)]
#[error("cannot open the serial port {path} at {baud} baud: {source}")]
pub struct OpenError {
    /// The device path.
    pub path: String,
    /// The baud rate asked for.
    pub baud: u32,
    /// What the system said.
    pub source: serialport::Error,
}

/// Opens `path` at `baud`, 8N1, no flow control, raw, in exclusive mode (a second process
/// opening the device fails instead of stealing bytes).
pub fn open(path: &str, baud: u32) -> Result<serialport::TTYPort, OpenError> {
    serialport::new(path, baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(Duration::from_millis(100))
        .open_native()
        .map_err(|source| OpenError { path: path.to_string(), baud, source })
}

/// [`open`], waiting up to `wait` while another process still holds the device (an agent or
/// its wheel guard that is exiting): a busy device is retried every 20 ms, other errors are
/// returned at once.
pub fn open_waiting(path: &str, baud: u32, wait: Duration) -> Result<serialport::TTYPort, OpenError> {
    let deadline = std::time::Instant::now() + wait;
    loop {
        match open(path, baud) {
            Err(e) if e.source.kind() == serialport::ErrorKind::NoDevice && std::time::Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(20))
            }
            result => return result,
        }
    }
}

/// Reads into `buffer`: `Ok(0)` when the timeout passed without a byte.
pub fn read_some<P: Port + ?Sized>(port: &mut P, buffer: &mut [u8]) -> io::Result<usize> {
    match port.read(buffer) {
        Ok(n) => Ok(n),
        Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => Ok(0),
        Err(e) => Err(e),
    }
}
