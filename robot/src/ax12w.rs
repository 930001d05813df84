//! The AX-12W in wheel mode, in one place: its control table's addresses, the present position
//! in ticks over 0–300°, and the sign-magnitude words of moving speed, present speed and load
//! (magnitude in bits 0–9, bit 10 set for clockwise). The drivers, the encoder unwrapper, the
//! speed controller and the simulator's servo models all read and write through these.

pub use swarm_protocols::messages::sim::{AX12_POSITION_MAX, AX12_SPEED_WORD_MAX};

/// Degrees covered by the position values: 0 ↔ 0°, 1023 ↔ 300°; 300–360° is the blind zone.
pub const RANGE_DEG: f64 = 300.0;
/// The direction bit of speed and load words: set for clockwise.
pub const DIRECTION_BIT: u16 = 0x400;
/// The magnitude bits of speed and load words.
pub const MAGNITUDE_MASK: u16 = 0x3ff;
/// The largest magnitude of a speed or load word.
pub const MAGNITUDE_MAX: u16 = 1023;
/// Present-speed register unit, rad/s (0.111 rpm, from the manual).
pub const SPEED_UNIT_RAD_S: f64 = 0.111 * std::f64::consts::TAU / 60.0;
/// Wheel speed at full output, no load, 12 V: about 470 rpm (AX-12W datasheet), in rad/s.
pub const NO_LOAD_SPEED_RAD_S: f64 = 470.0 * std::f64::consts::TAU / 60.0;

/// The angle a position value stands for, radians in [0, 300°].
pub fn position_angle_rad(raw: u16) -> f64 {
    f64::from(raw) * (RANGE_DEG / f64::from(AX12_POSITION_MAX)).to_radians()
}

/// The (unrounded) position value of an angle in [0, 300°].
pub fn position_ticks(angle_rad: f64) -> f64 {
    angle_rad.to_degrees() / RANGE_DEG * f64::from(AX12_POSITION_MAX)
}

/// A sign-magnitude word: `magnitude` (clamped to 1023) counter-clockwise for positive
/// `signed`, clockwise for negative; zero carries no direction bit.
pub fn signed_word(signed: i32) -> u16 {
    let magnitude = u16::try_from(signed.unsigned_abs().min(u32::from(MAGNITUDE_MAX))).unwrap_or(MAGNITUDE_MAX);
    if signed < 0 && magnitude > 0 {
        magnitude | DIRECTION_BIT
    } else {
        magnitude
    }
}

/// The signed value of a sign-magnitude word: positive counter-clockwise, negative clockwise.
pub fn word_value(word: u16) -> i32 {
    let magnitude = i32::from(word & MAGNITUDE_MASK);
    if word & DIRECTION_BIT != 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// Addresses of the AX-12W's control table used here.
pub mod address {
    /// Model number, 2 bytes (the AX-12W answers 0x012C).
    pub const MODEL_NUMBER: u8 = 0x00;
    /// Return delay time, 2 µs per unit (0: answer at once).
    pub const RETURN_DELAY_TIME: u8 = 0x05;
    /// Clockwise angle limit, 2 bytes (0 with the CCW limit 0: wheel mode).
    pub const CW_ANGLE_LIMIT: u8 = 0x06;
    /// Counter-clockwise angle limit, 2 bytes.
    pub const CCW_ANGLE_LIMIT: u8 = 0x08;
    /// Torque enable, 1 byte.
    pub const TORQUE_ENABLE: u8 = 0x18;
    /// Moving speed, 2 bytes (in wheel mode: output ratio, bit 10 for clockwise).
    pub const MOVING_SPEED: u8 = 0x20;
    /// Present position, 2 bytes (0..1023 over 0..300°).
    pub const PRESENT_POSITION: u8 = 0x24;
    /// Present speed, 2 bytes (bit 10 for clockwise).
    pub const PRESENT_SPEED: u8 = 0x26;
    /// Present load, 2 bytes (bit 10 for clockwise).
    pub const PRESENT_LOAD: u8 = 0x28;
    /// Bytes of the control table.
    pub const TABLE_LEN: usize = 0x32;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_sign_magnitude_with_bit_10_clockwise() {
        assert_eq!(signed_word(1023), 1023);
        assert_eq!(signed_word(-1023), 1023 | 1024);
        assert_eq!(signed_word(-5000), 2047, "clamped");
        assert_eq!(signed_word(0), 0);
        assert_eq!(word_value(1024 + 300), -300);
        assert_eq!(word_value(300), 300);
    }

    #[test]
    fn position_ticks_invert_position_angle() {
        assert_eq!(position_angle_rad(1023), 300f64.to_radians());
        assert!((position_ticks(position_angle_rad(512)) - 512.0).abs() < 1e-9);
    }
}
