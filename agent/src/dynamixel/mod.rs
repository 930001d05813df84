//! Dynamixel protocol 1.0 for the AX-12W servos, sans-IO: the packet codec (`packet`) and the
//! AX-12W's control table, commands and answers (`ax12`). The serial transport, timeouts and
//! retries, and the watchdog come with issue 8.

pub mod ax12;
pub mod packet;
