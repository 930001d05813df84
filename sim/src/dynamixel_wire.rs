//! Dynamixel protocol 1.0 as the fake servos speak it, written from the AX-12W e-manual's packet
//! tables and not from the agent's driver, so that an error in either shows in the golden byte
//! strings both sides are tested against: instruction packets split out of the host's bytes,
//! status packets built.
//!
//! Instruction packet: `FF FF id length instruction parameters… checksum`; status packet: `FF FF
//! id length error parameters… checksum`; `length` counts the parameters plus two, and the
//! checksum is the inverted low byte of the sum of every byte after `FF FF`.

/// The instructions of protocol 1.0 (e-manual, "Instruction Packet").
pub mod instruction {
    /// PING: answer with a status packet.
    pub const PING: u8 = 0x01;
    /// READ_DATA: address, count.
    pub const READ: u8 = 0x02;
    /// WRITE_DATA: address, data….
    pub const WRITE: u8 = 0x03;
    /// REG_WRITE: a write held until ACTION.
    pub const REG_WRITE: u8 = 0x04;
    /// ACTION: carry out the held write.
    pub const ACTION: u8 = 0x05;
    /// RESET: back to the factory table.
    pub const RESET: u8 = 0x06;
    /// SYNC_WRITE: address, length, then per servo its id and data (broadcast only).
    pub const SYNC_WRITE: u8 = 0x83;
}

/// The id every servo obeys and none answers.
pub const BROADCAST_ID: u8 = 0xFE;

/// The status packet's error bits (e-manual, "Status Packet").
pub mod error_bit {
    /// The supply voltage is out of the operating range.
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    /// A goal position outside the angle limits.
    pub const ANGLE_LIMIT: u8 = 1 << 1;
    /// The internal temperature is above its limit.
    pub const OVERHEATING: u8 = 1 << 2;
    /// An instruction out of the usable range.
    pub const RANGE: u8 = 1 << 3;
    /// The instruction packet's checksum is wrong.
    pub const CHECKSUM: u8 = 1 << 4;
    /// The load cannot be held with the set torque.
    pub const OVERLOAD: u8 = 1 << 5;
    /// An undefined instruction, or ACTION without REG_WRITE.
    pub const INSTRUCTION: u8 = 1 << 6;
}

/// The checksum of the bytes after `FF FF` (the checksum byte itself excluded).
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// A status packet from servo `id`.
pub fn status_packet(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let length = u8::try_from(params.len() + 2).unwrap_or(u8::MAX);
    let mut packet = vec![0xFF, 0xFF, id, length, error];
    packet.extend_from_slice(params);
    packet.push(checksum(&packet[2..]));
    packet
}

/// One instruction packet off the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstructionPacket {
    /// The servo it is for (or [`BROADCAST_ID`]).
    pub id: u8,
    /// The instruction byte.
    pub instruction: u8,
    /// The parameters.
    pub params: Vec<u8>,
    /// Whether its checksum is right (a servo answers a wrong one with the checksum bit).
    pub checksum_ok: bool,
}

/// Splits the host's bytes into instruction packets: a packet starts at `FF FF` followed by an
/// id that is not `FF`; anything else before it is skipped.
#[derive(Debug, Default)]
pub struct PacketSplitter {
    pending: Vec<u8>,
    /// Bytes skipped while looking for a packet's start.
    pub skipped: u64,
}

impl PacketSplitter {
    /// Nothing received yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes received bytes; returns the packets they complete.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<InstructionPacket> {
        self.pending.extend_from_slice(bytes);
        let mut packets = Vec::new();
        loop {
            let start = self.pending.windows(3).position(|w| w[0] == 0xFF && w[1] == 0xFF && w[2] != 0xFF);
            let Some(start) = start else {
                // Keep a trailing FF or FF FF: the start of a packet still to come.
                let keep = self.pending.iter().rev().take(2).take_while(|&&b| b == 0xFF).count();
                let drop = self.pending.len() - keep;
                self.skipped += drop as u64;
                self.pending.drain(..drop);
                break;
            };
            self.skipped += start as u64;
            self.pending.drain(..start);
            let Some(&length) = self.pending.get(3) else { break };
            if length < 2 {
                // No room for the instruction and the checksum: not a packet; look further on.
                self.skipped += 2;
                self.pending.drain(..2);
                continue;
            }
            let total = 4 + usize::from(length);
            if self.pending.len() < total {
                break;
            }
            let packet: Vec<u8> = self.pending.drain(..total).collect();
            packets.push(InstructionPacket {
                id: packet[2],
                instruction: packet[4],
                params: packet[5..total - 1].to_vec(),
                checksum_ok: checksum(&packet[2..total - 1]) == packet[total - 1],
            });
        }
        packets
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    include!("../../robot/golden/dynamixel.rs");

    #[test]
    fn packets_match_the_manual() {
        assert_eq!(status_packet(1, 0, &[]), PING_1_ANSWER);
        assert_eq!(status_packet(1, 0, &[0x00, 0x02]), POSITION_0X200_ANSWER);
        let mut splitter = PacketSplitter::new();
        let bytes = [&PING_1[..], &READ_POSITION_1, &WRITE_SPEED_1].concat();
        let packets = splitter.push(&bytes);
        assert_eq!(packets.len(), 3);
        assert_eq!((packets[0].id, packets[0].instruction, packets[0].checksum_ok), (1, instruction::PING, true));
        assert_eq!((packets[1].instruction, &packets[1].params[..]), (instruction::READ, &[0x24, 0x02][..]));
        assert_eq!((packets[2].instruction, &packets[2].params[..]), (instruction::WRITE, &[0x20, 0x2C, 0x05][..]));
        assert!(packets.iter().all(|p| p.checksum_ok));
    }

    #[test]
    fn noise_and_split_reads_are_survived_and_a_bad_checksum_is_reported() {
        let mut splitter = PacketSplitter::new();
        let mut corrupt = READ_POSITION_1;
        corrupt[7] ^= 0x01;
        let bytes = [&[0x00, 0x13, 0xFF][..], &PING_1, &corrupt].concat();
        let mut packets = Vec::new();
        for chunk in bytes.chunks(3) {
            packets.extend(splitter.push(chunk));
        }
        assert_eq!(packets.len(), 2);
        assert!(packets[0].checksum_ok && !packets[1].checksum_ok);
        assert_eq!(splitter.skipped, 3);
    }
}
