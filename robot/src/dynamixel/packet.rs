//! Dynamixel protocol 1.0 packets, sans-IO: instruction packets encoded with their checksum,
//! status packets decoded from a byte stream that may hold noise, cut packets and corrupt bytes
//! (the decoder finds the next `FF FF` header and goes on; it never panics).
//!
//! Instruction: `FF FF id length instruction params… checksum`, status: `FF FF id length error
//! params… checksum`, with `length` = params + 2 and `checksum` = !(id + length + instruction or
//! error + params) on 8 bits.

/// The broadcast id: every servo executes, none answers.
pub const BROADCAST_ID: u8 = 0xFE;
/// The largest id a servo can have.
pub const MAX_ID: u8 = 0xFD;
/// Parameters a packet may carry (the length byte counts them plus 2).
pub const MAX_PARAMS: usize = 253;

/// Instructions of protocol 1.0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Instruction {
    /// Is a servo there (it answers an empty status).
    Ping = 0x01,
    /// Read `count` bytes from `address`: params [address, count].
    Read = 0x02,
    /// Write bytes from `address`: params [address, data…].
    Write = 0x03,
    /// Write, to take effect at the next Action.
    RegWrite = 0x04,
    /// Run the registered writes.
    Action = 0x05,
    /// Factory reset.
    Reset = 0x06,
    /// Write the same registers of several servos at once (broadcast id, no answer): params
    /// [address, length per servo, (id, data…)…].
    SyncWrite = 0x83,
}

/// The error bits of a status packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ErrorBits(pub u8);

impl ErrorBits {
    /// Supply voltage out of the configured range.
    pub const INPUT_VOLTAGE: u8 = 0x01;
    /// A goal position outside the angle limits.
    pub const ANGLE_LIMIT: u8 = 0x02;
    /// Temperature above the limit.
    pub const OVERHEATING: u8 = 0x04;
    /// A parameter out of range.
    pub const RANGE: u8 = 0x08;
    /// The instruction packet's checksum was wrong.
    pub const CHECKSUM: u8 = 0x10;
    /// The load exceeds the torque limit.
    pub const OVERLOAD: u8 = 0x20;
    /// An undefined instruction, or Action without RegWrite.
    pub const INSTRUCTION: u8 = 0x40;

    /// No error bit set.
    pub fn is_ok(self) -> bool {
        self.0 & 0x7f == 0
    }

    /// The names of the bits set, for logs.
    pub fn names(self) -> Vec<&'static str> {
        [
            (Self::INPUT_VOLTAGE, "input voltage"),
            (Self::ANGLE_LIMIT, "angle limit"),
            (Self::OVERHEATING, "overheating"),
            (Self::RANGE, "range"),
            (Self::CHECKSUM, "checksum"),
            (Self::OVERLOAD, "overload"),
            (Self::INSTRUCTION, "instruction"),
        ]
        .iter()
        .filter(|(bit, _)| self.0 & bit != 0)
        .map(|(_, name)| *name)
        .collect()
    }
}

/// Why a packet could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// An id above 0xFD that is not the broadcast id.
    #[error("servo id {0} is out of range (0-253, or 254 to broadcast)")]
    BadId(u8),
    /// More parameters than the length byte can count.
    #[error("{0} parameters do not fit in one packet (at most 253)")]
    TooLong(usize),
}

/// `!(sum of bytes)` on 8 bits.
pub fn checksum(bytes: &[u8]) -> u8 {
    !bytes.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// The instruction packet for servo `id`.
pub fn instruction(id: u8, instruction: Instruction, params: &[u8]) -> Result<Vec<u8>, EncodeError> {
    if id > MAX_ID && id != BROADCAST_ID {
        return Err(EncodeError::BadId(id));
    }
    if params.len() > MAX_PARAMS {
        return Err(EncodeError::TooLong(params.len()));
    }
    let mut packet = Vec::with_capacity(params.len() + 6);
    packet.extend_from_slice(&[0xFF, 0xFF, id, params.len() as u8 + 2, instruction as u8]);
    packet.extend_from_slice(params);
    packet.push(checksum(&packet[2..]));
    Ok(packet)
}

/// A status packet: the servo's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// The servo that answers.
    pub id: u8,
    /// Its error bits.
    pub error: ErrorBits,
    /// The data read (empty for other instructions).
    pub params: Vec<u8>,
}

/// What the decoder threw away, counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeStats {
    /// Status packets decoded.
    pub packets: u64,
    /// Bytes skipped while looking for a header.
    pub skipped_bytes: u64,
    /// Packets whose checksum did not match (dropped; the search resumes after their header).
    pub bad_checksums: u64,
    /// Length bytes below 2 (dropped likewise).
    pub bad_lengths: u64,
}

/// One frame off the wire: `FF FF id length code params… checksum`, where `code` is the
/// instruction (from the master) or the error byte (from a servo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// The id byte.
    pub id: u8,
    /// The instruction or error byte.
    pub code: u8,
    /// The parameters.
    pub params: Vec<u8>,
    /// Whether the checksum matched. A frame that fails is still reported (a servo answers it
    /// with its checksum error bit), and the search resumes inside it.
    pub checksum_ok: bool,
}

/// Finds frames in a byte stream, resynchronising on the next `FF FF` after noise or a corrupt
/// frame; counts what it skips.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buffer: Vec<u8>,
    stats: DecodeStats,
}

impl FrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds received bytes; returns every complete frame they finish, good or not.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Frame> {
        self.buffer.extend_from_slice(bytes);
        let mut out = Vec::new();
        let mut start = 0;
        loop {
            // The header: FF FF, then an id that is not FF (a third FF means the header starts
            // one byte later).
            let Some(at) = self.buffer[start..].windows(2).position(|w| w == [0xFF, 0xFF]) else {
                // Keep a trailing FF: it may start the next header.
                let keep = usize::from(self.buffer.last() == Some(&0xFF) && self.buffer.len() > start);
                self.stats.skipped_bytes += (self.buffer.len() - start - keep) as u64;
                start = self.buffer.len() - keep;
                break;
            };
            self.stats.skipped_bytes += at as u64;
            let head = start + at;
            if self.buffer.get(head + 2) == Some(&0xFF) {
                self.stats.skipped_bytes += 1;
                start = head + 1;
                continue;
            }
            let (Some(&id), Some(&length)) = (self.buffer.get(head + 2), self.buffer.get(head + 3)) else {
                start = head;
                break;
            };
            if length < 2 {
                self.stats.bad_lengths += 1;
                start = head + 2;
                continue;
            }
            let end = head + 4 + usize::from(length);
            if self.buffer.len() < end {
                start = head;
                break;
            }
            let checksum_ok = checksum(&self.buffer[head + 2..end - 1]) == self.buffer[end - 1];
            out.push(Frame {
                id,
                code: self.buffer[head + 4],
                params: self.buffer[head + 5..end - 1].to_vec(),
                checksum_ok,
            });
            if checksum_ok {
                self.stats.packets += 1;
                start = end;
            } else {
                self.stats.bad_checksums += 1;
                start = head + 2;
            }
        }
        self.buffer.drain(..start);
        out
    }

    /// What was decoded and thrown away so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Forgets buffered bytes (after a timeout: what is left belongs to no answer).
    pub fn clear(&mut self) {
        self.stats.skipped_bytes += self.buffer.len() as u64;
        self.buffer.clear();
    }
}

/// Decodes status packets from a byte stream: the frames whose checksum holds.
#[derive(Debug, Default)]
pub struct StatusDecoder {
    frames: FrameDecoder,
}

impl StatusDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds received bytes; returns every complete, valid status packet they finish.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Status> {
        self.frames
            .push(bytes)
            .into_iter()
            .filter(|f| f.checksum_ok)
            .map(|f| Status { id: f.id, error: ErrorBits(f.code), params: f.params })
            .collect()
    }

    /// What was decoded and thrown away so far.
    pub fn stats(&self) -> DecodeStats {
        self.frames.stats()
    }

    /// Forgets buffered bytes.
    pub fn clear(&mut self) {
        self.frames.clear();
    }
}

/// The instruction of a code byte, if it is one.
pub fn instruction_of(code: u8) -> Option<Instruction> {
    use Instruction::*;
    [Ping, Read, Write, RegWrite, Action, Reset, SyncWrite].into_iter().find(|i| *i as u8 == code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manuals_write_example_encodes_byte_for_byte() {
        // The Dynamixel protocol 1.0 manual's example: write 0x64 0xAA at address 0x0C of
        // servo 1.
        let packet = instruction(1, Instruction::Write, &[0x0C, 0x64, 0xAA]).expect("valid");
        assert_eq!(packet, [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC]);
    }

    #[test]
    fn the_manuals_ping_and_its_answer() {
        // Ping servo 1, and its status without error: FF FF 01 02 00 FC.
        assert_eq!(instruction(1, Instruction::Ping, &[]).expect("valid"), [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
        let mut decoder = StatusDecoder::new();
        let status = decoder.push(&[0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]);
        assert_eq!(status, vec![Status { id: 1, error: ErrorBits(0), params: vec![] }]);
    }

    #[test]
    fn a_read_answer_split_across_pushes_and_noise_decodes() {
        // Read present position (2 bytes at 0x24) of servo 1 answered with 0x0200.
        let mut answer = vec![0xFF, 0xFF, 0x01, 0x04, 0x00, 0x00, 0x02];
        answer.push(checksum(&answer[2..]));
        let mut decoder = StatusDecoder::new();
        assert!(decoder.push(&[0x13, 0x37, 0xFF]).is_empty());
        assert!(decoder.push(&answer[..4]).is_empty());
        let status = decoder.push(&answer[4..]);
        assert_eq!(status, vec![Status { id: 1, error: ErrorBits(0), params: vec![0x00, 0x02] }]);
        assert_eq!(decoder.stats().skipped_bytes, 3, "the noise and the lone FF before the header");
    }

    #[test]
    fn a_corrupt_packet_is_dropped_and_the_next_one_found() {
        let mut good = vec![0xFF, 0xFF, 0x02, 0x03, 0x20, 0x07];
        good.push(checksum(&good[2..]));
        let mut bad = good.clone();
        bad[5] ^= 0x40;
        let mut stream = bad;
        stream.extend_from_slice(&good);
        let mut decoder = StatusDecoder::new();
        let status = decoder.push(&stream);
        assert_eq!(status.len(), 1);
        assert_eq!(status[0].error, ErrorBits(ErrorBits::OVERLOAD));
        assert_eq!(status[0].error.names(), vec!["overload"]);
        assert_eq!(decoder.stats().bad_checksums, 1);
    }

    #[test]
    fn bad_ids_and_overlong_packets_are_refused() {
        assert_eq!(instruction(0xFF, Instruction::Ping, &[]), Err(EncodeError::BadId(0xFF)));
        assert!(instruction(BROADCAST_ID, Instruction::Action, &[]).is_ok());
        assert_eq!(instruction(1, Instruction::Write, &[0; 254]), Err(EncodeError::TooLong(254)));
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_every_output_is_valid() {
        // A cheap stand-in for the fuzz target: a seeded byte soup with headers sprinkled in.
        let mut state = 0x1234_5678_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut decoder = StatusDecoder::new();
        for _ in 0..2_000 {
            let chunk: Vec<u8> =
                (0..(next() % 40) as usize).map(|_| if next() % 5 == 0 { 0xFF } else { next() as u8 }).collect();
            for status in decoder.push(&chunk) {
                assert!(status.params.len() <= MAX_PARAMS);
            }
        }
    }

    #[test]
    fn the_fuzz_seeds_hold_valid_status_packets() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/seeds/dynamixel_status/present_and_errors");
        let bytes = std::fs::read(path).expect("the seed");
        let statuses = StatusDecoder::new().push(&bytes[1..]);
        assert_eq!(statuses.len(), 3);
        assert_eq!((statuses[0].id, statuses[0].params.len()), (1, 6));
        assert_eq!(statuses[1].error, ErrorBits(ErrorBits::OVERLOAD));
    }
}
