//! Dynamixel protocol 1.0 for the AX-12W servos, sans-IO: the packet codec (`packet`).
//! The serial transport, the control-table commands and the watchdog come with issue 8.

pub mod packet;
