//! The AX-12W over protocol 1.0, sans-IO: its control table, the instruction packets the agent
//! sends it (ping, read, write, wheel mode, moving speed, return delay, the sampling read of
//! present position, speed and load) and the decoding of their answers.

use super::packet::{instruction, EncodeError, Instruction, Status};
use crate::ax12w::{address, word_value};

/// Ping servo `id`.
pub fn ping(id: u8) -> Result<Vec<u8>, EncodeError> {
    instruction(id, Instruction::Ping, &[])
}

/// Read `count` bytes from `address` of servo `id`.
pub fn read(id: u8, address: u8, count: u8) -> Result<Vec<u8>, EncodeError> {
    instruction(id, Instruction::Read, &[address, count])
}

/// Write `data` at `address` of servo `id`.
pub fn write(id: u8, address: u8, data: &[u8]) -> Result<Vec<u8>, EncodeError> {
    let mut params = Vec::with_capacity(data.len() + 1);
    params.push(address);
    params.extend_from_slice(data);
    instruction(id, Instruction::Write, &params)
}

/// Wheel mode: both angle limits 0 (one write of the four bytes).
pub fn wheel_mode(id: u8) -> Result<Vec<u8>, EncodeError> {
    write(id, address::CW_ANGLE_LIMIT, &[0, 0, 0, 0])
}

/// The return delay time 0: the servo answers at once (the default, 250 × 2 µs, costs half a
/// millisecond per round trip).
pub fn no_return_delay(id: u8) -> Result<Vec<u8>, EncodeError> {
    write(id, address::RETURN_DELAY_TIME, &[0])
}

/// The moving-speed word (`ax12w::signed_word` makes one from a signed ratio).
pub fn moving_speed(id: u8, word: u16) -> Result<Vec<u8>, EncodeError> {
    write(id, address::MOVING_SPEED, &word.to_le_bytes())
}

/// The sampling read: present position, speed and load in one read of 6 bytes.
pub fn read_present(id: u8) -> Result<Vec<u8>, EncodeError> {
    read(id, address::PRESENT_POSITION, 6)
}

/// One sample of a servo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Present {
    /// Present position, raw (0..1023; meaningless in the blind zone).
    pub position_raw: u16,
    /// Present speed word (sign-magnitude, bit 10 clockwise).
    pub speed_word: u16,
    /// Present load word (sign-magnitude, bit 10 clockwise).
    pub load_word: u16,
}

impl Present {
    /// The speed as a signed value (counter-clockwise positive), in register units.
    pub fn speed(&self) -> i32 {
        word_value(self.speed_word)
    }

    /// The load as a signed value, in register units (1023 is the full torque).
    pub fn load(&self) -> i32 {
        word_value(self.load_word)
    }
}

/// Why an answer was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AnswerError {
    /// Another servo answered.
    #[error("servo {got} answered where servo {expected} was asked")]
    WrongId {
        /// The servo asked.
        expected: u8,
        /// The one that answered.
        got: u8,
    },
    /// The answer has the wrong number of bytes.
    #[error("servo {id} answered {got} bytes where {expected} were read")]
    WrongLength {
        /// The servo.
        id: u8,
        /// Bytes asked for.
        expected: usize,
        /// Bytes answered.
        got: usize,
    },
    /// The servo reports errors.
    #[error("servo {id} reports: {}", names.join(", "))]
    Servo {
        /// The servo.
        id: u8,
        /// The error bits set.
        names: Vec<&'static str>,
    },
}

/// Checks that `status` answers servo `id` with `count` bytes and no error bit.
pub fn check_answer(status: &Status, id: u8, count: usize) -> Result<(), AnswerError> {
    if status.id != id {
        return Err(AnswerError::WrongId { expected: id, got: status.id });
    }
    if !status.error.is_ok() {
        return Err(AnswerError::Servo { id, names: status.error.names() });
    }
    if status.params.len() != count {
        return Err(AnswerError::WrongLength { id, expected: count, got: status.params.len() });
    }
    Ok(())
}

/// The answer to [`read_present`].
pub fn decode_present(status: &Status, id: u8) -> Result<Present, AnswerError> {
    check_answer(status, id, 6)?;
    let p = &status.params;
    Ok(Present {
        position_raw: u16::from_le_bytes([p[0], p[1]]),
        speed_word: u16::from_le_bytes([p[2], p[3]]),
        load_word: u16::from_le_bytes([p[4], p[5]]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamixel::packet::{checksum, ErrorBits, StatusDecoder};

    include!("../../golden/dynamixel.rs");

    #[test]
    fn the_golden_packets_are_what_the_driver_sends_and_reads() {
        assert_eq!(ping(1).expect("valid"), PING_1);
        assert_eq!(read(1, address::PRESENT_POSITION, 2).expect("valid"), READ_POSITION_1);
        assert_eq!(moving_speed(1, 0x052C).expect("valid"), WRITE_SPEED_1);
        let answers = StatusDecoder::new().push(&[&PING_1_ANSWER[..], &POSITION_0X200_ANSWER].concat());
        assert_eq!(answers.len(), 2);
        assert_eq!((answers[0].id, answers[0].error, answers[0].params.len()), (1, ErrorBits(0), 0));
        assert_eq!(answers[1].params, [0x00, 0x02]);
    }

    #[test]
    fn commands_are_the_manuals_packets() {
        // Wheel mode: write 00 00 00 00 at 0x06 of servo 1.
        let packet = wheel_mode(1).expect("valid");
        assert_eq!(&packet[..9], &[0xFF, 0xFF, 0x01, 0x07, 0x03, 0x06, 0x00, 0x00, 0x00]);
        assert_eq!(packet[10], checksum(&packet[2..10]));
        // Moving speed 0x0400 | 512 (clockwise, half): write 00 06 at 0x20.
        assert_eq!(&moving_speed(2, 0x0600).expect("valid")[4..8], &[0x03, 0x20, 0x00, 0x06]);
        // The sampling read: read 6 bytes at 0x24.
        assert_eq!(&read_present(3).expect("valid")[2..7], &[0x03, 0x04, 0x02, 0x24, 0x06]);
    }

    #[test]
    fn a_present_sample_decodes_and_bad_answers_are_refused() {
        let mut answer = vec![0xFF, 0xFF, 0x01, 0x08, 0x00, 0x00, 0x02, 0x10, 0x04, 0x20, 0x00];
        answer.push(checksum(&answer[2..]));
        let status = StatusDecoder::new().push(&answer).pop().expect("a status");
        let present = decode_present(&status, 1).expect("valid");
        assert_eq!(present.position_raw, 512);
        assert_eq!(present.speed(), -16, "bit 10: clockwise");
        assert_eq!(present.load(), 32);
        assert_eq!(decode_present(&status, 2), Err(AnswerError::WrongId { expected: 2, got: 1 }));
        let overloaded = Status { error: ErrorBits(ErrorBits::OVERLOAD), ..status.clone() };
        assert!(matches!(decode_present(&overloaded, 1), Err(AnswerError::Servo { .. })));
        let short = Status { params: vec![0; 4], ..status };
        assert!(matches!(decode_present(&short, 1), Err(AnswerError::WrongLength { got: 4, .. })));
    }
}
