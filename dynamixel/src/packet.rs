//! Protocol 2.0 packets for the device side (the emulated servo): framing, byte stuffing
//! and CRC-16 (the checksum is `dynamixel2`'s). The client side is `dynamixel2` itself.
//!
//! A packet: `FF FF FD 00`, id, length (u16 LE: the bytes after it, CRC included), the
//! instruction, the parameters, the CRC (u16 LE, over everything before it). Inside the
//! instruction and parameters, every `FF FF FD` is followed by an extra `FD` (stuffing),
//! so a header never appears inside a packet.

use dynamixel2::checksum::calculate_checksum;

use crate::table::instruction;

const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];

/// Stuffs `body` (instruction and parameters).
fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 4);
    for &b in body {
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            out.push(0xFD);
        }
    }
    out
}

/// Removes the stuffing from `body`.
pub(crate) fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out: Vec<u8> = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        out.push(body[i]);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] && body.get(i + 1) == Some(&0xFD) {
            i += 1;
        }
        i += 1;
    }
    out
}

fn frame(id: u8, body: &[u8]) -> Vec<u8> {
    let stuffed = stuff(body);
    let mut p = Vec::with_capacity(stuffed.len() + 9);
    p.extend_from_slice(&HEADER);
    p.push(id);
    p.extend_from_slice(&((stuffed.len() + 2) as u16).to_le_bytes());
    p.extend_from_slice(&stuffed);
    let crc = calculate_checksum(0, &p);
    p.extend_from_slice(&crc.to_le_bytes());
    p
}

/// An instruction packet's bytes.
pub fn instruction_packet(id: u8, instruction: u8, params: &[u8]) -> Vec<u8> {
    let mut body = vec![instruction];
    body.extend_from_slice(params);
    frame(id, &body)
}

/// A status packet's bytes: `error` is the status error byte (alert bit and error number).
pub fn status_packet(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut body = vec![instruction::STATUS, error];
    body.extend_from_slice(params);
    frame(id, &body)
}

/// A packet taken off the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

/// What the parser found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Parsed {
    Packet(Packet),
    /// A whole packet whose CRC did not match (for this id).
    BadCrc {
        id: u8,
    },
}

/// Takes packets out of a byte stream; bytes before a header are skipped.
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
}

impl Parser {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole packet, if the buffer holds one.
    pub fn next_packet(&mut self) -> Option<Parsed> {
        loop {
            let start = self.buf.windows(4).position(|w| w == HEADER);
            match start {
                None => {
                    // Keep a possible partial header.
                    let keep = self.buf.len().min(3);
                    self.buf.drain(..self.buf.len() - keep);
                    return None;
                }
                Some(s) => {
                    self.buf.drain(..s);
                }
            }
            if self.buf.len() < 7 {
                return None;
            }
            let len = u16::from_le_bytes([self.buf[5], self.buf[6]]) as usize;
            if len < 3 {
                self.buf.drain(..4);
                continue;
            }
            let total = 7 + len;
            if self.buf.len() < total {
                return None;
            }
            let packet: Vec<u8> = self.buf.drain(..total).collect();
            let id = packet[4];
            let crc = u16::from_le_bytes([packet[total - 2], packet[total - 1]]);
            if calculate_checksum(0, &packet[..total - 2]) != crc {
                return Some(Parsed::BadCrc { id });
            }
            let body = unstuff(&packet[7..total - 2]);
            let (instruction, params) = body.split_first().map(|(i, p)| (*i, p.to_vec())).unwrap_or((0, Vec::new()));
            return Some(Parsed::Packet(Packet { id, instruction, params }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_e_manual_read_example_frames_as_documented() {
        // Protocol 2.0, "Read": read 4 bytes at 132 from id 1.
        let p = instruction_packet(1, instruction::READ, &[0x84, 0x00, 0x04, 0x00]);
        assert_eq!(p, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15]);
    }

    #[test]
    fn stuffing_round_trips_and_hides_headers() {
        let params = [0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x01];
        let p = status_packet(7, 0, &params);
        assert_eq!(p.windows(4).filter(|w| *w == HEADER).count(), 1, "only the real header: {p:02X?}");
        let mut parser = Parser::default();
        parser.push(&[0x00, 0x13]); // noise before it
        parser.push(&p);
        let Some(Parsed::Packet(got)) = parser.next_packet() else { panic!("no packet") };
        assert_eq!((got.id, got.instruction), (7, instruction::STATUS));
        assert_eq!(&got.params[1..], &params, "after the error byte");
        assert_eq!(parser.next_packet(), None);
    }

    #[test]
    fn a_run_of_ff_before_the_pattern_is_unstuffed() {
        // Velocity −1 (FF FF FF FF) then a position whose low byte is FD: the servo stuffs
        // an FD after the last FF FF FD. dynamixel2 0.9.1 misses this one (its matcher
        // restarts after a third FF), so the client unstuffs what it hands back.
        let data = [0x00, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0xFD, 0x05, 0x00, 0x00];
        let stuffed = stuff(&data);
        assert_eq!(stuffed.len(), 11);
        assert_eq!(unstuff(&stuffed), data);
    }

    #[test]
    fn a_corrupted_packet_is_a_crc_error_and_the_next_one_still_parses() {
        let mut bad = instruction_packet(3, instruction::PING, &[]);
        let n = bad.len();
        bad[n - 1] ^= 0x40;
        let good = instruction_packet(3, instruction::PING, &[]);
        let mut parser = Parser::default();
        parser.push(&bad);
        parser.push(&good[..5]);
        assert_eq!(parser.next_packet(), Some(Parsed::BadCrc { id: 3 }));
        assert_eq!(parser.next_packet(), None, "half a packet waits");
        parser.push(&good[5..]);
        assert!(matches!(parser.next_packet(), Some(Parsed::Packet(p)) if p.instruction == instruction::PING));
    }
}
