//! A fake AX-12W on the protocol-1.0 bus, sans-IO: its control table, and its answer to each
//! instruction frame as the manual describes it (status with the checksum, range or
//! instruction error bit when the frame deserves one; no answer to a broadcast, to another id,
//! or while told to stay silent). It knows ping, read, write and sync write (its own slice of a
//! broadcast SYNC WRITE); the registered writes and reset answer the instruction error bit
//! (Action without a RegWrite is one by the manual). The serial tests put it behind a pseudo-terminal; the simulator's motor model
//! writes its present position, speed and load.

use swarm_robot::ax12w::address;

use crate::dynamixel_wire::{error_bit, instruction, status_packet, InstructionPacket, BROADCAST_ID};

/// The AX-12W's model number.
pub const MODEL_NUMBER: u16 = 0x012C;

/// One fake servo.
#[derive(Debug, Clone)]
pub struct FakeAx12 {
    id: u8,
    table: [u8; address::TABLE_LEN],
    /// Answer nothing (a servo unplugged, or with a broken cable).
    pub silent: bool,
    /// Error bits added to every answer (overheating, overload…).
    pub forced_error: u8,
    /// Instruction frames answered so far.
    pub answered: u64,
    /// Extra time before each answer, beyond the return delay (a servo that answers late).
    pub late_by: std::time::Duration,
}

impl FakeAx12 {
    /// A servo with id `id` and the factory control table (joint mode: angle limits 0..1023,
    /// return delay 250 × 2 µs).
    pub fn new(id: u8) -> Self {
        let mut table = [0u8; address::TABLE_LEN];
        table[0..2].copy_from_slice(&MODEL_NUMBER.to_le_bytes());
        table[3] = id;
        table[usize::from(address::RETURN_DELAY_TIME)] = 250;
        table[usize::from(address::CCW_ANGLE_LIMIT)..usize::from(address::CCW_ANGLE_LIMIT) + 2]
            .copy_from_slice(&1023u16.to_le_bytes());
        FakeAx12 { id, table, silent: false, forced_error: 0, answered: 0, late_by: std::time::Duration::ZERO }
    }

    /// Its id.
    pub fn id(&self) -> u8 {
        self.id
    }

    /// A 2-byte register.
    pub fn word(&self, at: u8) -> u16 {
        let at = usize::from(at);
        u16::from_le_bytes([self.table[at], self.table[at + 1]])
    }

    /// Whether it is in wheel mode (both angle limits 0).
    pub fn wheel_mode(&self) -> bool {
        self.word(address::CW_ANGLE_LIMIT) == 0 && self.word(address::CCW_ANGLE_LIMIT) == 0
    }

    /// Sets what it measures (the motor model's output).
    pub fn set_present(&mut self, position_raw: u16, speed_word: u16, load_word: u16) {
        for (at, value) in [
            (address::PRESENT_POSITION, position_raw),
            (address::PRESENT_SPEED, speed_word),
            (address::PRESENT_LOAD, load_word),
        ] {
            let at = usize::from(at);
            self.table[at..at + 2].copy_from_slice(&value.to_le_bytes());
        }
    }

    /// The time the servo waits before it answers: the return delay register, 2 µs per unit.
    pub fn return_delay(&self) -> std::time::Duration {
        std::time::Duration::from_micros(2 * u64::from(self.table[usize::from(address::RETURN_DELAY_TIME)]))
    }

    /// Its slice of a SYNC WRITE: `address, length, (id, data…)…`; a malformed one is ignored,
    /// as a servo cannot answer a broadcast.
    fn sync_write(&mut self, params: &[u8]) {
        let [at, len, rest @ ..] = params else { return };
        let (at, len) = (usize::from(*at), usize::from(*len));
        if len == 0 || rest.len() % (len + 1) != 0 || at < 4 || at + len > 0x24 {
            return;
        }
        if let Some(chunk) = rest.chunks_exact(len + 1).find(|c| c[0] == self.id) {
            self.table[at..at + len].copy_from_slice(&chunk[1..]);
        }
    }

    fn status(&mut self, error: u8, params: &[u8]) -> Vec<u8> {
        self.answered += 1;
        status_packet(self.id, error | self.forced_error, params)
    }

    /// Its answer to a packet off the bus, if it gives one.
    pub fn answer(&mut self, frame: &InstructionPacket) -> Option<Vec<u8>> {
        let broadcast = frame.id == BROADCAST_ID;
        if broadcast && frame.checksum_ok && frame.instruction == instruction::SYNC_WRITE {
            self.sync_write(&frame.params);
            return None;
        }
        if self.silent || (frame.id != self.id && !broadcast) {
            return None;
        }
        if !frame.checksum_ok {
            return (!broadcast).then(|| self.status(error_bit::CHECKSUM, &[]));
        }
        let len = self.table.len();
        let (error, data): (u8, Vec<u8>) = match frame.instruction {
            instruction::PING => (0, Vec::new()),
            instruction::READ => match frame.params[..] {
                [at, count] if usize::from(at) + usize::from(count) <= len => {
                    (0, self.table[usize::from(at)..usize::from(at) + usize::from(count)].to_vec())
                }
                _ => (error_bit::RANGE, Vec::new()),
            },
            instruction::WRITE => match frame.params.split_first() {
                // The id, model and firmware bytes and the present values are read-only here.
                Some((&at, data)) if usize::from(at) >= 4 && usize::from(at) + data.len() <= 0x24 => {
                    self.table[usize::from(at)..usize::from(at) + data.len()].copy_from_slice(data);
                    (0, Vec::new())
                }
                _ => (error_bit::RANGE, Vec::new()),
            },
            _ => (error_bit::INSTRUCTION, Vec::new()),
        };
        // A broadcast is obeyed but never answered.
        (!broadcast).then(|| self.status(error, &data))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_robot::dynamixel::ax12::{decode_present, moving_speed, ping, read_present, wheel_mode};
    use swarm_robot::dynamixel::packet::{instruction, ErrorBits, Instruction, StatusDecoder};

    use crate::dynamixel_wire::PacketSplitter;

    /// The servo's answer to `request` (the driver's encoding of it), decoded by the driver.
    fn exchange(servo: &mut FakeAx12, request: &[u8]) -> Vec<swarm_robot::dynamixel::packet::Status> {
        let frames = PacketSplitter::new().push(request);
        let answers: Vec<u8> = frames.iter().filter_map(|f| servo.answer(f)).flatten().collect();
        StatusDecoder::new().push(&answers)
    }

    #[test]
    fn it_answers_as_the_manual_says() {
        let mut servo = FakeAx12::new(1);
        // The manual's ping answer: FF FF 01 02 00 FC.
        let frames = PacketSplitter::new().push(&ping(1).expect("valid"));
        assert_eq!(servo.answer(&frames[0]), Some(vec![0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]));
        assert!(exchange(&mut servo, &ping(2).expect("valid")).is_empty(), "another id: silence");
        assert!(!servo.wheel_mode());
        exchange(&mut servo, &wheel_mode(1).expect("valid"));
        assert!(servo.wheel_mode());
        exchange(&mut servo, &moving_speed(1, 0x0400 | 300).expect("valid"));
        assert_eq!(servo.word(address::MOVING_SPEED), 0x0400 | 300);
        servo.set_present(700, 0x0400 | 42, 17);
        let status = exchange(&mut servo, &read_present(1).expect("valid"));
        let present = decode_present(&status[0], 1).expect("valid");
        assert_eq!((present.position_raw, present.speed(), present.load()), (700, -42, 17));
    }

    #[test]
    fn bad_frames_get_their_error_bits_and_broadcasts_and_silence_no_answer() {
        let mut servo = FakeAx12::new(3);
        let mut corrupt = ping(3).expect("valid");
        *corrupt.last_mut().expect("a checksum") ^= 1;
        assert_eq!(exchange(&mut servo, &corrupt)[0].error, ErrorBits(ErrorBits::CHECKSUM));
        // Action with no registered write is an instruction error.
        let unknown = instruction(3, Instruction::Action, &[]).expect("valid");
        assert_eq!(exchange(&mut servo, &unknown)[0].error, ErrorBits(ErrorBits::INSTRUCTION));
        let beyond = instruction(3, Instruction::Read, &[0x30, 8]).expect("valid");
        assert_eq!(exchange(&mut servo, &beyond)[0].error, ErrorBits(ErrorBits::RANGE));
        let read_only = instruction(3, Instruction::Write, &[0x24, 0, 0]).expect("valid");
        assert_eq!(exchange(&mut servo, &read_only)[0].error, ErrorBits(ErrorBits::RANGE));
        assert!(exchange(&mut servo, &wheel_mode(BROADCAST_ID).expect("valid")).is_empty());
        assert!(servo.wheel_mode(), "a broadcast is obeyed");
        servo.forced_error = ErrorBits::OVERHEATING;
        assert_eq!(exchange(&mut servo, &ping(3).expect("valid"))[0].error, ErrorBits(ErrorBits::OVERHEATING));
        servo.silent = true;
        assert!(exchange(&mut servo, &ping(3).expect("valid")).is_empty());
    }
}
