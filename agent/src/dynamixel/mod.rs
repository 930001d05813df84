//! Dynamixel protocol 1.0 for the AX-12W servos: the packet codec (`packet`) and the AX-12W's
//! control table, commands and answers (`ax12`), both sans-IO; the bus over a serial port with
//! timeouts and retries (`bus`); a robot's wheel servos with their watchdog (`wheels`).

pub mod ax12;
pub mod bus;
pub mod packet;
pub mod wheels;
