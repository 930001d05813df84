//! Dynamixel protocol 1.0 for the AX-12W servos, sans-IO: the packet codec (`packet`) and the
//! AX-12W's instructions and answers (`ax12`).

pub mod ax12;
pub mod packet;
