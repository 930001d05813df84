//! The AX-12W servos over a serial port: the Dynamixel 1.0 bus with timeouts and retries
//! (`bus`) and a robot's wheel servos with their watchdog (`wheels`). The packet codec and the
//! servo's instructions are `swarm_robot::dynamixel`.

pub mod bus;
pub mod wheels;
