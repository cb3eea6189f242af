//! The real robot: Dynamixel Protocol 1.0 ([`protocol`], no I/O), the AX-12A control
//! table ([`control_table`]), a half-duplex serial [`bus`], the hardware [`robot`]
//! backend, a virtual servo [`chain`] on a pseudo-terminal for tests and trials, and the
//! command-line [`flags`] that choose it.

pub mod bus;
pub mod chain;
pub mod control_table;
pub mod flags;
pub mod protocol;
pub mod robot;

pub use bus::{Bus, BusConfig, BusError};
pub use chain::{Faults, PtyChain, VirtualChain};
pub use flags::RobotFlags;
pub use robot::{DxlConfig, DxlRobot};

/// One servo found by [`scan`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ScanEntry {
    /// ID.
    pub id: u8,
    /// Model number (12 = AX-12A).
    pub model: u16,
    /// Firmware version.
    pub firmware: u8,
    /// Present position (ticks).
    pub position: u16,
    /// Present voltage (V).
    pub voltage: f64,
    /// Present temperature (°C).
    pub temperature: u8,
    /// Torque enabled.
    pub torque: bool,
    /// Error bits of its last reply.
    pub error: protocol::ErrorBits,
}

/// Pings every ID in `ids` and reads what answers.
pub fn scan(bus: &mut Bus, ids: impl IntoIterator<Item = u8>) -> Result<Vec<ScanEntry>, BusError> {
    let mut out = Vec::new();
    for id in ids {
        match bus.ping(id) {
            Ok(_) => {}
            Err(BusError::Timeout { .. }) => continue,
            Err(e) => return Err(e),
        }
        let r = bus.read(id, 0, 44)?;
        let d = &r.data;
        if d.len() < 44 {
            return Err(BusError::Corrupt { id, detail: format!("asked for 44 bytes, got {} ({})", d.len(), r.error), tries: 1 });
        }
        out.push(ScanEntry {
            id,
            model: control_table::u16_le(&d[0..2]),
            firmware: d[2],
            position: control_table::u16_le(&d[36..38]),
            voltage: d[42] as f64 / 10.0,
            temperature: d[43],
            torque: d[24] != 0,
            error: r.error,
        });
    }
    Ok(out)
}
