//! A virtual chain of AX-12A servos that answers Protocol 1.0, for tests and for trying
//! the tools without a robot. Each servo has its ID and control table; its position
//! moves towards the goal at the moving speed while torque is on. Faults can be
//! injected: a missing ID, a corrupt checksum, a late reply, an overload bit.

use super::control_table as ct;
use super::protocol::{Decoder, ErrorBits, Instruction, Packet, BROADCAST_ID};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Faults to inject, by servo ID.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// IDs that never answer (not on the bus).
    pub missing: Vec<u8>,
    /// IDs whose replies carry a wrong checksum.
    pub corrupt: Vec<u8>,
    /// IDs that answer this late.
    pub late: Vec<(u8, Duration)>,
    /// IDs that report overload in every status packet.
    pub overload: Vec<u8>,
}

/// One simulated servo.
#[derive(Debug, Clone)]
pub struct VirtualServo {
    table: [u8; ct::TABLE_SIZE],
    /// Position in ticks, fractional.
    position: f64,
    registered: Option<(u8, Vec<u8>)>,
}

fn defaults(id: u8, position: u16) -> [u8; ct::TABLE_SIZE] {
    let mut t = [0u8; ct::TABLE_SIZE];
    t[0..2].copy_from_slice(&ct::AX12A_MODEL.to_le_bytes());
    t[2] = 24;
    t[3] = id;
    t[4] = 1;
    t[5] = 250;
    t[6..8].copy_from_slice(&0u16.to_le_bytes());
    t[8..10].copy_from_slice(&1023u16.to_le_bytes());
    t[11] = 70;
    t[12] = 60;
    t[13] = 140;
    t[14..16].copy_from_slice(&1023u16.to_le_bytes());
    t[16] = 2;
    t[17] = 0x24;
    t[18] = 0x24;
    t[26] = 1;
    t[27] = 1;
    t[28] = 32;
    t[29] = 32;
    t[30..32].copy_from_slice(&position.to_le_bytes());
    t[34..36].copy_from_slice(&1023u16.to_le_bytes());
    t[36..38].copy_from_slice(&position.to_le_bytes());
    t[42] = 120;
    t[43] = 32;
    t[48..50].copy_from_slice(&32u16.to_le_bytes());
    t
}

impl VirtualServo {
    /// A servo at factory settings, resting at `position` ticks with torque off.
    pub fn new(id: u8, position: u16) -> Self {
        Self { table: defaults(id, position), position: position as f64, registered: None }
    }

    /// The servo's ID.
    pub fn id(&self) -> u8 {
        self.table[3]
    }

    /// A register's value.
    pub fn reg(&self, r: ct::Register) -> u16 {
        let a = r.addr as usize;
        if r.len == 2 {
            ct::u16_le(&self.table[a..a + 2])
        } else {
            self.table[a] as u16
        }
    }

    fn set(&mut self, r: ct::Register, v: u16) {
        let a = r.addr as usize;
        let b = v.to_le_bytes();
        self.table[a..a + r.len as usize].copy_from_slice(&b[..r.len as usize]);
    }

    /// Moves the position towards the goal for `dt` seconds.
    fn advance(&mut self, dt: f64) {
        let goal = self.reg(ct::GOAL_POSITION).min(1023) as f64;
        let mut speed = 0.0;
        if self.reg(ct::TORQUE_ENABLE) != 0 {
            let units = match self.reg(ct::MOVING_SPEED) & 0x3FF {
                // 0: no speed control, the servo's top speed (59 rpm at 12 V).
                0 => 531.0,
                u => u as f64,
            };
            let ticks_per_s = units * ct::RAD_S_PER_SPEED_UNIT / ct::RAD_PER_TICK;
            let step = (goal - self.position).clamp(-ticks_per_s * dt, ticks_per_s * dt);
            self.position += step;
            speed = if dt > 0.0 { step / dt * ct::RAD_PER_TICK / ct::RAD_S_PER_SPEED_UNIT } else { 0.0 };
        }
        let raw_speed = (speed.abs().round() as u16).min(1023) | if speed < 0.0 { 0x400 } else { 0 };
        self.set(ct::PRESENT_SPEED, raw_speed);
        self.set(ct::PRESENT_POSITION, self.position.round().clamp(0.0, 1023.0) as u16);
        self.set(ct::MOVING, ((goal - self.position).abs() > 0.5) as u16);
    }

    fn write(&mut self, addr: u8, data: &[u8]) -> ErrorBits {
        let a = addr as usize;
        if a + data.len() > ct::TABLE_SIZE || data.is_empty() {
            return ErrorBits(ErrorBits::RANGE);
        }
        // Read-only: model, firmware and the present-state registers.
        let read_only = |k: usize| k < 3 || (36..=46).contains(&k);
        for (k, &b) in data.iter().enumerate() {
            if !read_only(a + k) {
                self.table[a + k] = b;
            }
        }
        ErrorBits(0)
    }
}

/// The chain: servos sharing one bus.
#[derive(Debug, Clone)]
pub struct VirtualChain {
    servos: Vec<VirtualServo>,
    /// Injected faults.
    pub faults: Faults,
    /// Sleep the servo's return delay before answering (as the real servo does).
    pub honour_return_delay: bool,
}

impl VirtualChain {
    /// Servos with these IDs, each resting at `position` ticks.
    pub fn new(ids: &[u8], position: u16) -> Self {
        Self { servos: ids.iter().map(|&i| VirtualServo::new(i, position)).collect(), faults: Faults::default(), honour_return_delay: false }
    }

    /// The servos.
    pub fn servos(&self) -> &[VirtualServo] {
        &self.servos
    }

    /// Moves every servo on by `dt` seconds.
    pub fn advance(&mut self, dt: f64) {
        for s in &mut self.servos {
            s.advance(dt);
        }
    }

    fn present(&self, id: u8) -> bool {
        !self.faults.missing.contains(&id) && self.servos.iter().any(|s| s.id() == id)
    }

    /// Handles one instruction packet; returns the reply bytes (empty: no reply) and
    /// how long to wait before sending them.
    pub fn handle(&mut self, p: &Packet) -> (Vec<u8>, Duration) {
        let Some(inst) = Instruction::from_byte(p.code) else {
            return self.reply(p.id, ErrorBits(ErrorBits::INSTRUCTION), vec![], false);
        };
        if inst == Instruction::SyncWrite {
            if p.id != BROADCAST_ID || p.params.len() < 2 {
                return (vec![], Duration::ZERO);
            }
            let (addr, len) = (p.params[0], p.params[1] as usize);
            for chunk in p.params[2..].chunks(len + 1) {
                if chunk.len() == len + 1 && self.present(chunk[0]) {
                    if let Some(s) = self.servos.iter_mut().find(|s| s.id() == chunk[0]) {
                        s.write(addr, &chunk[1..]);
                    }
                }
            }
            return (vec![], Duration::ZERO);
        }
        let ids: Vec<u8> = if p.id == BROADCAST_ID { self.servos.iter().map(|s| s.id()).collect() } else { vec![p.id] };
        let mut out = (vec![], Duration::ZERO);
        for id in ids {
            if !self.present(id) {
                continue;
            }
            let Some(s) = self.servos.iter_mut().find(|s| s.id() == id) else { continue };
            let (err, data) = match inst {
                Instruction::Ping => (ErrorBits(0), vec![]),
                Instruction::Read => match p.params.as_slice() {
                    [addr, len] if (*addr as usize + *len as usize) <= ct::TABLE_SIZE => (ErrorBits(0), s.table[*addr as usize..*addr as usize + *len as usize].to_vec()),
                    _ => (ErrorBits(ErrorBits::RANGE), vec![]),
                },
                Instruction::Write => match p.params.split_first() {
                    Some((addr, data)) => (s.write(*addr, data), vec![]),
                    None => (ErrorBits(ErrorBits::RANGE), vec![]),
                },
                Instruction::RegWrite => match p.params.split_first() {
                    Some((addr, data)) => {
                        s.registered = Some((*addr, data.to_vec()));
                        s.table[ct::REGISTERED.addr as usize] = 1;
                        (ErrorBits(0), vec![])
                    }
                    None => (ErrorBits(ErrorBits::RANGE), vec![]),
                },
                Instruction::Action => match s.registered.take() {
                    Some((addr, data)) => {
                        s.table[ct::REGISTERED.addr as usize] = 0;
                        (s.write(addr, &data), vec![])
                    }
                    None => (ErrorBits(ErrorBits::INSTRUCTION), vec![]),
                },
                Instruction::Reset => {
                    let pos = s.position.round() as u16;
                    *s = VirtualServo::new(1, pos);
                    (ErrorBits(0), vec![])
                }
                // Answered (by no reply) before this loop.
                Instruction::SyncWrite => continue,
            };
            if p.id == BROADCAST_ID {
                continue;
            }
            let level = s.reg(ct::STATUS_RETURN_LEVEL);
            let answers = match inst {
                Instruction::Ping => true,
                Instruction::Read => level >= 1,
                _ => level >= 2,
            };
            if answers {
                let delay = Duration::from_micros(2 * s.reg(ct::RETURN_DELAY) as u64);
                out = self.reply(id, err, data, true);
                if self.honour_return_delay {
                    out.1 += delay;
                }
            }
        }
        out
    }

    /// The reply bytes for a checksum error on an instruction to `id`.
    pub fn checksum_error(&mut self, id: u8) -> (Vec<u8>, Duration) {
        if !self.present(id) {
            return (vec![], Duration::ZERO);
        }
        self.reply(id, ErrorBits(ErrorBits::CHECKSUM), vec![], true)
    }

    fn reply(&self, id: u8, mut err: ErrorBits, data: Vec<u8>, known: bool) -> (Vec<u8>, Duration) {
        if !known && !self.present(id) {
            return (vec![], Duration::ZERO);
        }
        if self.faults.overload.contains(&id) {
            err.0 |= ErrorBits::OVERLOAD;
        }
        let mut bytes = Packet::status(id, err, data).encode();
        if self.faults.corrupt.contains(&id) {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x5A;
        }
        let late = self.faults.late.iter().find(|(i, _)| *i == id).map_or(Duration::ZERO, |(_, d)| *d);
        (bytes, late)
    }
}

/// A running virtual chain on a pseudo-terminal: open [`PtyChain::path`] like a
/// serial port. Stops when dropped.
pub struct PtyChain {
    path: String,
    stop: Arc<AtomicBool>,
    chain: Arc<Mutex<VirtualChain>>,
    thread: Option<std::thread::JoinHandle<()>>,
    // The slave end stays open here so the master never sees a hang-up between
    // clients.
    _slave: serialport::TTYPort,
}

impl PtyChain {
    /// Starts `chain` on a new pseudo-terminal pair.
    pub fn start(chain: VirtualChain) -> std::io::Result<Self> {
        let (mut master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::other)?;
        let path = slave.name().ok_or_else(|| std::io::Error::other("pty has no name"))?;
        use serialport::SerialPort;
        master.set_timeout(Duration::from_millis(2)).map_err(std::io::Error::other)?;
        let stop = Arc::new(AtomicBool::new(false));
        let chain = Arc::new(Mutex::new(chain));
        let (st, ch) = (stop.clone(), chain.clone());
        let thread = std::thread::Builder::new().name("dxl-sim".into()).spawn(move || serve(&mut master, &ch, &st))?;
        Ok(Self { path, stop, chain, thread: Some(thread), _slave: slave })
    }

    /// The pseudo-terminal to open.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The chain's state (to inspect or to change faults while running).
    pub fn chain(&self) -> &Arc<Mutex<VirtualChain>> {
        &self.chain
    }
}

impl Drop for PtyChain {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(port: &mut serialport::TTYPort, chain: &Mutex<VirtualChain>, stop: &AtomicBool) {
    let mut dec = Decoder::new();
    let mut buf = [0u8; 512];
    let mut last = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut buf) {
            Ok(n) if n > 0 => dec.push(&buf[..n]),
            Ok(_) => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
        let now = Instant::now();
        let Ok(mut c) = chain.lock() else { return };
        c.advance((now - last).as_secs_f64());
        last = now;
        while let Some(r) = dec.next_packet() {
            let (bytes, delay) = match r {
                Ok(p) => c.handle(&p),
                Err(super::protocol::DecodeError::Checksum { id, .. }) => c.checksum_error(id),
                Err(_) => (vec![], Duration::ZERO),
            };
            if !bytes.is_empty() {
                if !delay.is_zero() {
                    std::thread::sleep(delay);
                }
                let _ = port.write_all(&bytes);
                let _ = port.flush();
            }
        }
    }
}
