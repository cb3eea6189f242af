//! Dynamixel Protocol 1.0 packets: encoding, and a decoder that survives noise. No I/O.
//!
//! Both directions share one frame, `FF FF ID LEN X P1..PN CHK` with `LEN = N + 2` and
//! `CHK = ~(ID + LEN + X + ΣP) & 0xFF`; `X` is the instruction in an instruction packet
//! and the error byte in a status packet.

use std::fmt;

/// The broadcast ID: every servo obeys, none answers.
pub const BROADCAST_ID: u8 = 0xFE;
/// The highest ID a servo can have.
pub const MAX_ID: u8 = 253;

/// Protocol 1.0 instructions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Instruction {
    /// Ask for a status packet.
    Ping = 0x01,
    /// Read `len` bytes from `addr`.
    Read = 0x02,
    /// Write bytes from `addr`.
    Write = 0x03,
    /// Write, to take effect at ACTION.
    RegWrite = 0x04,
    /// Apply registered writes.
    Action = 0x05,
    /// Restore factory settings.
    Reset = 0x06,
    /// Write the same registers of several servos in one packet (broadcast).
    SyncWrite = 0x83,
}

impl Instruction {
    /// The instruction of a byte, if it is one.
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x01 => Self::Ping,
            0x02 => Self::Read,
            0x03 => Self::Write,
            0x04 => Self::RegWrite,
            0x05 => Self::Action,
            0x06 => Self::Reset,
            0x83 => Self::SyncWrite,
            _ => return None,
        })
    }
}

/// The error byte of a status packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct ErrorBits(pub u8);

impl ErrorBits {
    /// Bit 0: input voltage out of the operating range.
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    /// Bit 1: goal position outside the angle limits.
    pub const ANGLE_LIMIT: u8 = 1 << 1;
    /// Bit 2: internal temperature above the limit.
    pub const OVERHEATING: u8 = 1 << 2;
    /// Bit 3: a value out of range.
    pub const RANGE: u8 = 1 << 3;
    /// Bit 4: the instruction's checksum was wrong.
    pub const CHECKSUM: u8 = 1 << 4;
    /// Bit 5: the load exceeds the maximum torque.
    pub const OVERLOAD: u8 = 1 << 5;
    /// Bit 6: undefined instruction, or ACTION without REG_WRITE.
    pub const INSTRUCTION: u8 = 1 << 6;

    const NAMES: [(u8, &'static str); 7] = [
        (Self::INPUT_VOLTAGE, "input voltage"),
        (Self::ANGLE_LIMIT, "angle limit"),
        (Self::OVERHEATING, "overheating"),
        (Self::RANGE, "range"),
        (Self::CHECKSUM, "checksum"),
        (Self::OVERLOAD, "overload"),
        (Self::INSTRUCTION, "instruction"),
    ];

    /// Names of the bits set.
    pub fn names(self) -> Vec<&'static str> {
        Self::NAMES.iter().filter(|(b, _)| self.0 & b != 0).map(|(_, n)| *n).collect()
    }

    /// Whether any bit is set.
    pub fn any(self) -> bool {
        self.0 != 0
    }

    /// Whether the servo protects itself (overload or overheating): motion must stop.
    pub fn is_protective(self) -> bool {
        self.0 & (Self::OVERLOAD | Self::OVERHEATING) != 0
    }
}

impl fmt::Display for ErrorBits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 == 0 {
            write!(f, "no error")
        } else {
            write!(f, "{} (0x{:02X})", self.names().join(", "), self.0)
        }
    }
}

/// A packet of either direction: `code` is the instruction or the error byte.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// Servo ID (or broadcast).
    pub id: u8,
    /// Instruction (instruction packet) or error byte (status packet).
    pub code: u8,
    /// Parameters.
    pub params: Vec<u8>,
}

/// Why a packet cannot be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// More parameters than a LEN byte can count.
    #[error("{0} parameter bytes do not fit one packet (at most 253)")]
    TooLong(usize),
    /// An ID outside 0…253 (and not broadcast).
    #[error("servo ID {0} is out of range (0-253, or 254 broadcast)")]
    BadId(u8),
    /// SYNC_WRITE entries of the wrong length.
    #[error("sync write: servo {id} has {got} data bytes, the packet says {want}")]
    SyncLength {
        /// Servo.
        id: u8,
        /// Bytes given.
        got: usize,
        /// Bytes declared.
        want: usize,
    },
}

/// The checksum of a frame's body.
pub fn checksum(id: u8, len: u8, code: u8, params: &[u8]) -> u8 {
    let sum = params.iter().fold(id as u32 + len as u32 + code as u32, |s, &p| s + p as u32);
    !(sum as u8)
}

impl Packet {
    /// An instruction packet.
    pub fn instruction(id: u8, inst: Instruction, params: Vec<u8>) -> Result<Self, EncodeError> {
        if id > MAX_ID && id != BROADCAST_ID {
            return Err(EncodeError::BadId(id));
        }
        if params.len() > 253 {
            return Err(EncodeError::TooLong(params.len()));
        }
        Ok(Self { id, code: inst as u8, params })
    }

    /// A status packet (what a servo sends back).
    pub fn status(id: u8, error: ErrorBits, params: Vec<u8>) -> Self {
        Self { id, code: error.0, params }
    }

    /// PING.
    pub fn ping(id: u8) -> Result<Self, EncodeError> {
        Self::instruction(id, Instruction::Ping, vec![])
    }

    /// READ `len` bytes from `addr`.
    pub fn read(id: u8, addr: u8, len: u8) -> Result<Self, EncodeError> {
        Self::instruction(id, Instruction::Read, vec![addr, len])
    }

    /// WRITE `data` from `addr`.
    pub fn write(id: u8, addr: u8, data: &[u8]) -> Result<Self, EncodeError> {
        let mut p = vec![addr];
        p.extend_from_slice(data);
        Self::instruction(id, Instruction::Write, p)
    }

    /// REG_WRITE `data` from `addr`.
    pub fn reg_write(id: u8, addr: u8, data: &[u8]) -> Result<Self, EncodeError> {
        let mut p = vec![addr];
        p.extend_from_slice(data);
        Self::instruction(id, Instruction::RegWrite, p)
    }

    /// ACTION.
    pub fn action(id: u8) -> Result<Self, EncodeError> {
        Self::instruction(id, Instruction::Action, vec![])
    }

    /// RESET.
    pub fn reset(id: u8) -> Result<Self, EncodeError> {
        Self::instruction(id, Instruction::Reset, vec![])
    }

    /// SYNC_WRITE: `len` bytes from `addr` for each `(id, data)`, broadcast.
    pub fn sync_write(addr: u8, len: u8, entries: &[(u8, Vec<u8>)]) -> Result<Self, EncodeError> {
        let mut p = vec![addr, len];
        for (id, data) in entries {
            if *id > MAX_ID {
                return Err(EncodeError::BadId(*id));
            }
            if data.len() != len as usize {
                return Err(EncodeError::SyncLength { id: *id, got: data.len(), want: len as usize });
            }
            p.push(*id);
            p.extend_from_slice(data);
        }
        Self::instruction(BROADCAST_ID, Instruction::SyncWrite, p)
    }

    /// The frame's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let len = (self.params.len() + 2) as u8;
        let mut out = Vec::with_capacity(self.params.len() + 6);
        out.extend_from_slice(&[0xFF, 0xFF, self.id, len, self.code]);
        out.extend_from_slice(&self.params);
        out.push(checksum(self.id, len, self.code, &self.params));
        out
    }

    /// The error byte of a status packet.
    pub fn error(&self) -> ErrorBits {
        ErrorBits(self.code)
    }
}

/// A frame the decoder had to reject.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The checksum did not match.
    #[error("servo {id}: bad checksum (computed 0x{computed:02X}, received 0x{received:02X})")]
    Checksum {
        /// ID in the frame.
        id: u8,
        /// What the bytes sum to.
        computed: u8,
        /// What the frame said.
        received: u8,
    },
    /// LEN below the minimum of 2.
    #[error("servo {id}: impossible length byte {len}")]
    Length {
        /// ID in the frame.
        id: u8,
        /// The LEN byte.
        len: u8,
    },
}

/// Turns a byte stream into packets. Bytes before a `FF FF` header are skipped; a frame
/// that fails its checks is reported and decoding resumes one byte after its start, so
/// a corrupt or truncated frame never hides the next good one.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    skipped: u64,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes skipped as noise so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Bytes waiting (an incomplete frame, or nothing).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Drops everything buffered.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    fn drop_front(&mut self, n: usize) {
        let n = n.min(self.buf.len());
        self.buf.drain(..n);
    }

    /// The next complete frame, a rejected frame, or `None` until more bytes arrive.
    pub fn next_packet(&mut self) -> Option<Result<Packet, DecodeError>> {
        // Find a header whose ID byte is not another 0xFF.
        let start = (0..self.buf.len().saturating_sub(1)).find(|&i| self.buf[i] == 0xFF && self.buf[i + 1] == 0xFF && self.buf.get(i + 2) != Some(&0xFF));
        match start {
            None => {
                // Keep a trailing FF (or FF FF) that may begin a header.
                let keep = self.buf.iter().rev().take_while(|&&b| b == 0xFF).count().min(2);
                let drop = self.buf.len() - keep;
                self.skipped += drop as u64;
                self.drop_front(drop);
                return None;
            }
            Some(s) => {
                self.skipped += s as u64;
                self.drop_front(s);
            }
        }
        if self.buf.len() < 4 {
            return None;
        }
        let (id, len) = (self.buf[2], self.buf[3]);
        if len < 2 {
            self.drop_front(1);
            self.skipped += 1;
            return Some(Err(DecodeError::Length { id, len }));
        }
        let total = 4 + len as usize;
        if self.buf.len() < total {
            return None;
        }
        let code = self.buf[4];
        let params = self.buf[5..total - 1].to_vec();
        let received = self.buf[total - 1];
        let computed = checksum(id, len, code, &params);
        if computed != received {
            self.drop_front(1);
            self.skipped += 1;
            return Some(Err(DecodeError::Checksum { id, computed, received }));
        }
        self.drop_front(total);
        Some(Ok(Packet { id, code, params }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_facts_sheet_example() {
        // WRITE to ID 1, address 0x0C, data 0x64 0xAA.
        let p = Packet::write(1, 0x0C, &[0x64, 0xAA]).unwrap();
        assert_eq!(p.encode(), [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC]);
        let mut d = Decoder::new();
        d.push(&p.encode());
        assert_eq!(d.next_packet(), Some(Ok(p)));
        assert_eq!(d.next_packet(), None);
    }

    #[test]
    fn sync_write_layout() {
        let p = Packet::sync_write(30, 2, &[(1, vec![0x10, 0x02]), (2, vec![0x20, 0x01])]).unwrap();
        let b = p.encode();
        // LEN = (L + 1)·N + 4 = 3·2 + 4.
        assert_eq!(&b[..5], &[0xFF, 0xFF, 0xFE, 10, 0x83]);
        assert_eq!(&b[5..11], &[30, 2, 1, 0x10, 0x02, 2]);
        assert!(matches!(Packet::sync_write(30, 2, &[(1, vec![1])]), Err(EncodeError::SyncLength { id: 1, got: 1, want: 2 })));
    }

    #[test]
    fn error_bits_are_named() {
        let e = ErrorBits(ErrorBits::OVERLOAD | ErrorBits::OVERHEATING);
        assert_eq!(e.names(), ["overheating", "overload"]);
        assert!(e.is_protective());
        assert_eq!(ErrorBits(ErrorBits::CHECKSUM).to_string(), "checksum (0x10)");
    }

    #[test]
    fn resyncs_after_garbage_and_bad_frames() {
        let good = Packet::status(3, ErrorBits(0), vec![0x00, 0x02]).encode();
        let mut bad = good.clone();
        bad[5] ^= 0x40;
        let mut d = Decoder::new();
        d.push(&[0x00, 0x13, 0xFF, 0x42]);
        d.push(&bad);
        d.push(&[0xFF, 0xFF, 0xFF]);
        d.push(&good);
        let mut got = Vec::new();
        while let Some(r) = d.next_packet() {
            got.push(r);
        }
        assert!(matches!(got[0], Err(DecodeError::Checksum { id: 3, .. })));
        assert_eq!(got.last(), Some(&Ok(Packet::status(3, ErrorBits(0), vec![0x00, 0x02]))));
        assert!(d.skipped() > 0);
    }
}
