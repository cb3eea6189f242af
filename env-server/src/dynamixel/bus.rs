//! A half-duplex Dynamixel bus on a serial port: one request, then its reply, with
//! timeouts and retries. Every failure names the servo.

use super::control_table::{self as ct, Register};
use super::protocol::{DecodeError, EncodeError, ErrorBits, Packet, BROADCAST_ID};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// Bus settings. Every field has a documented default.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Baud rate. Default 1 000 000 (the AX-12A's factory setting).
    pub baud: u32,
    /// How long to wait for a reply (ms). Default 20: at 1 Mbps a reply takes well
    /// under a millisecond plus the servo's return delay (0.5 ms by default), but a USB
    /// adapter's latency timer adds up to 16 ms unless set to 1.
    pub timeout_ms: u64,
    /// Retries after a timeout or a corrupt reply. Default 2.
    pub retries: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self { baud: 1_000_000, timeout_ms: 20, retries: 2 }
    }
}

/// What can go wrong on the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The port could not be opened or used.
    #[error("serial port {port}: {msg}")]
    Port {
        /// Port path.
        port: String,
        /// Cause.
        msg: String,
    },
    /// No reply in time.
    #[error("servo {id}: no reply within {timeout_ms} ms ({tries} tries): missing, unpowered, or at another baud rate")]
    Timeout {
        /// Servo.
        id: u8,
        /// Timeout per try.
        timeout_ms: u64,
        /// Tries made.
        tries: u32,
    },
    /// Replies came back corrupt.
    #[error("servo {id}: corrupt reply ({detail}) after {tries} tries")]
    Corrupt {
        /// Servo.
        id: u8,
        /// The last problem seen.
        detail: String,
        /// Tries made.
        tries: u32,
    },
    /// The servo answered with error bits.
    #[error("servo {id} reports {bits}")]
    Servo {
        /// Servo.
        id: u8,
        /// Its error bits.
        bits: ErrorBits,
    },
    /// A request could not be encoded.
    #[error("{0}")]
    Encode(#[from] EncodeError),
}

/// A status reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// Error bits.
    pub error: ErrorBits,
    /// Data bytes (for READ).
    pub data: Vec<u8>,
}

/// Anything a bus can talk through: a serial port, or a test double.
pub trait Link: Read + Write + Send {
    /// Discards unread input.
    fn clear_input(&mut self) -> std::io::Result<()>;
}

impl Link for Box<dyn serialport::SerialPort> {
    fn clear_input(&mut self) -> std::io::Result<()> {
        self.clear(serialport::ClearBuffer::Input).map_err(std::io::Error::other)
    }
}

/// The bus.
pub struct Bus {
    link: Box<dyn Link>,
    cfg: BusConfig,
    port: String,
    decoder: super::protocol::Decoder,
}

impl Bus {
    /// Opens a serial port (8N1) at the configured baud rate.
    pub fn open(port: &str, cfg: BusConfig) -> Result<Self, BusError> {
        let p = serialport::new(port, cfg.baud)
            .timeout(Duration::from_millis(1))
            .open()
            .map_err(|e| BusError::Port { port: port.to_string(), msg: e.to_string() })?;
        Ok(Self::with_link(Box::new(p), port, cfg))
    }

    /// A bus over any link.
    pub fn with_link(link: Box<dyn Link>, name: &str, cfg: BusConfig) -> Self {
        Self { link, cfg, port: name.to_string(), decoder: super::protocol::Decoder::new() }
    }

    /// The port's name.
    pub fn port(&self) -> &str {
        &self.port
    }

    /// The settings.
    pub fn config(&self) -> &BusConfig {
        &self.cfg
    }

    fn io(&self, e: std::io::Error) -> BusError {
        BusError::Port { port: self.port.clone(), msg: e.to_string() }
    }

    fn send(&mut self, p: &Packet) -> Result<(), BusError> {
        // Stale bytes (a late reply to an earlier request) must not answer this one.
        self.link.clear_input().map_err(|e| self.io(e))?;
        self.decoder.clear();
        let bytes = p.encode();
        self.link.write_all(&bytes).map_err(|e| self.io(e))?;
        self.link.flush().map_err(|e| self.io(e))
    }

    /// Sends `p` and waits for the addressed servo's status packet, with retries.
    pub fn transact(&mut self, p: &Packet) -> Result<Reply, BusError> {
        let timeout = Duration::from_millis(self.cfg.timeout_ms);
        let tries = self.cfg.retries + 1;
        let mut last_corrupt: Option<String> = None;
        for _ in 0..tries {
            self.send(p)?;
            let deadline = Instant::now() + timeout;
            let mut buf = [0u8; 256];
            'wait: loop {
                while let Some(r) = self.decoder.next_packet() {
                    match r {
                        // Adapters that echo what they send: skip our own request.
                        Ok(q) if q == *p => continue,
                        Ok(q) if q.id == p.id => return Ok(Reply { error: q.error(), data: q.params }),
                        Ok(q) => last_corrupt = Some(format!("reply from servo {} instead", q.id)),
                        Err(e @ DecodeError::Checksum { .. }) | Err(e @ DecodeError::Length { .. }) => last_corrupt = Some(e.to_string()),
                    }
                }
                if Instant::now() >= deadline {
                    break 'wait;
                }
                match self.link.read(&mut buf) {
                    Ok(0) => std::thread::sleep(Duration::from_micros(100)),
                    Ok(n) => self.decoder.push(&buf[..n]),
                    Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted) => {}
                    Err(e) => return Err(self.io(e)),
                }
            }
        }
        Err(match last_corrupt {
            Some(detail) => BusError::Corrupt { id: p.id, detail, tries },
            None => BusError::Timeout { id: p.id, timeout_ms: self.cfg.timeout_ms, tries },
        })
    }

    /// PING: the servo's error bits, or why it did not answer.
    pub fn ping(&mut self, id: u8) -> Result<ErrorBits, BusError> {
        Ok(self.transact(&Packet::ping(id)?)?.error)
    }

    /// READ `len` bytes from `addr`.
    pub fn read(&mut self, id: u8, addr: u8, len: u8) -> Result<Reply, BusError> {
        let r = self.transact(&Packet::read(id, addr, len)?)?;
        if r.data.len() != len as usize && !r.error.any() {
            return Err(BusError::Corrupt { id, detail: format!("asked for {len} bytes, got {}", r.data.len()), tries: 1 });
        }
        Ok(r)
    }

    /// Reads a register's value.
    pub fn read_reg(&mut self, id: u8, reg: Register) -> Result<(u16, ErrorBits), BusError> {
        let r = self.read(id, reg.addr, reg.len)?;
        let v = if reg.len == 2 { ct::u16_le(&r.data) } else { r.data.first().copied().unwrap_or(0) as u16 };
        Ok((v, r.error))
    }

    /// WRITE and wait for the acknowledgement.
    pub fn write(&mut self, id: u8, addr: u8, data: &[u8]) -> Result<Reply, BusError> {
        let p = Packet::write(id, addr, data)?;
        if id == BROADCAST_ID {
            self.send(&p)?;
            return Ok(Reply { error: ErrorBits(0), data: vec![] });
        }
        self.transact(&p)
    }

    /// Writes a register's value.
    pub fn write_reg(&mut self, id: u8, reg: Register, value: u16) -> Result<Reply, BusError> {
        let b = value.to_le_bytes();
        self.write(id, reg.addr, &b[..reg.len as usize])
    }

    /// SYNC_WRITE one register of several servos in one packet (no reply).
    pub fn sync_write(&mut self, reg: Register, values: &[(u8, u16)]) -> Result<(), BusError> {
        let entries: Vec<(u8, Vec<u8>)> = values.iter().map(|&(id, v)| (id, v.to_le_bytes()[..reg.len as usize].to_vec())).collect();
        let p = Packet::sync_write(reg.addr, reg.len, &entries)?;
        self.send(&p)
    }
}

/// The FTDI latency timer (ms) of a `/dev/ttyUSBn` port, where sysfs has it.
pub fn ftdi_latency_ms(port: &str) -> Option<u32> {
    ftdi_latency_ms_under(std::path::Path::new("/sys"), port)
}

/// [`ftdi_latency_ms`] with sysfs mounted at `sys`.
pub fn ftdi_latency_ms_under(sys: &std::path::Path, port: &str) -> Option<u32> {
    let name = std::path::Path::new(port).file_name()?.to_str()?;
    let path = sys.join("bus/usb-serial/devices").join(name).join("latency_timer");
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The start-up warning for a latency timer left at the FTDI default of 16 ms.
pub fn latency_warning(port: &str, latency_ms: Option<u32>) -> Option<String> {
    let name = std::path::Path::new(port).file_name().and_then(|n| n.to_str()).unwrap_or("ttyUSB0");
    (latency_ms == Some(16)).then(|| {
        format!("{port}: the FTDI latency timer is 16 ms, which caps the loop near 30 Hz: `echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer`")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_timer_is_read_and_16_ms_warned_about() {
        let sys = std::env::temp_dir().join(format!("cpggym-sys-{}", std::process::id()));
        let dir = sys.join("bus/usb-serial/devices/ttyUSB3");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("latency_timer"), "16\n").unwrap();
        let ms = ftdi_latency_ms_under(&sys, "/dev/ttyUSB3");
        assert_eq!(ms, Some(16));
        let w = latency_warning("/dev/ttyUSB3", ms).unwrap();
        assert!(w.contains("16 ms") && w.contains("devices/ttyUSB3/latency_timer"), "{w}");
        std::fs::write(dir.join("latency_timer"), "1\n").unwrap();
        assert_eq!(latency_warning("/dev/ttyUSB3", ftdi_latency_ms_under(&sys, "/dev/ttyUSB3")), None);
        // A pty has no such file: nothing to warn about.
        assert_eq!(ftdi_latency_ms_under(&sys, "/dev/pts/4"), None);
        std::fs::remove_dir_all(&sys).unwrap();
    }
}
