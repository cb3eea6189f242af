//! The AX-12A control table, as named registers with their units, and the unit
//! conversions.

/// A register of the control table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    /// Address.
    pub addr: u8,
    /// Width in bytes (1 or 2, little endian).
    pub len: u8,
    /// Name, for messages.
    pub name: &'static str,
}

const fn reg(addr: u8, len: u8, name: &'static str) -> Register {
    Register { addr, len, name }
}

/// Model number (12 for the AX-12A). EEPROM.
pub const MODEL_NUMBER: Register = reg(0, 2, "model number");
/// Firmware version. EEPROM.
pub const FIRMWARE: Register = reg(2, 1, "firmware version");
/// Servo ID. EEPROM.
pub const ID: Register = reg(3, 1, "ID");
/// Baud code: baud = 2 000 000 / (code + 1); 1 = 1 Mbps. EEPROM.
pub const BAUD_RATE: Register = reg(4, 1, "baud rate");
/// Return delay, in 2 µs units (default 250 = 0.5 ms). EEPROM.
pub const RETURN_DELAY: Register = reg(5, 1, "return delay time");
/// Clockwise angle limit (ticks). EEPROM.
pub const CW_ANGLE_LIMIT: Register = reg(6, 2, "CW angle limit");
/// Counter-clockwise angle limit (ticks). EEPROM.
pub const CCW_ANGLE_LIMIT: Register = reg(8, 2, "CCW angle limit");
/// Maximum torque, 0…1023 of stall torque. EEPROM.
pub const MAX_TORQUE: Register = reg(14, 2, "max torque");
/// Status return level: 0 ping only, 1 reads only, 2 all (default). EEPROM.
pub const STATUS_RETURN_LEVEL: Register = reg(16, 1, "status return level");
/// Error bits that light the LED. EEPROM.
pub const ALARM_LED: Register = reg(17, 1, "alarm LED");
/// Error bits that switch the torque off. EEPROM.
pub const ALARM_SHUTDOWN: Register = reg(18, 1, "alarm shutdown");
/// Torque enable (0/1). RAM.
pub const TORQUE_ENABLE: Register = reg(24, 1, "torque enable");
/// LED (0/1). RAM.
pub const LED: Register = reg(25, 1, "LED");
/// CW compliance margin (ticks). RAM.
pub const CW_COMPLIANCE_MARGIN: Register = reg(26, 1, "CW compliance margin");
/// CCW compliance margin (ticks). RAM.
pub const CCW_COMPLIANCE_MARGIN: Register = reg(27, 1, "CCW compliance margin");
/// CW compliance slope. RAM.
pub const CW_COMPLIANCE_SLOPE: Register = reg(28, 1, "CW compliance slope");
/// CCW compliance slope. RAM.
pub const CCW_COMPLIANCE_SLOPE: Register = reg(29, 1, "CCW compliance slope");
/// Goal position (ticks, 0…1023 over 300°). RAM.
pub const GOAL_POSITION: Register = reg(30, 2, "goal position");
/// Moving speed (0.111 rpm units; 0 = no speed control). RAM.
pub const MOVING_SPEED: Register = reg(32, 2, "moving speed");
/// Torque limit, 0…1023 of stall torque. RAM.
pub const TORQUE_LIMIT: Register = reg(34, 2, "torque limit");
/// Present position (ticks). RAM, read only.
pub const PRESENT_POSITION: Register = reg(36, 2, "present position");
/// Present speed (0.111 rpm units, bit 10 = clockwise). RAM, read only.
pub const PRESENT_SPEED: Register = reg(38, 2, "present speed");
/// Present load (0.1 % of stall torque, bit 10 = clockwise). An estimate. RAM, read only.
pub const PRESENT_LOAD: Register = reg(40, 2, "present load");
/// Present voltage (0.1 V). RAM, read only.
pub const PRESENT_VOLTAGE: Register = reg(42, 1, "present voltage");
/// Present temperature (°C). RAM, read only.
pub const PRESENT_TEMPERATURE: Register = reg(43, 1, "present temperature");
/// Registered instruction pending (0/1). RAM.
pub const REGISTERED: Register = reg(44, 1, "registered");
/// Moving (0/1). RAM, read only.
pub const MOVING: Register = reg(46, 1, "moving");
/// Lock EEPROM (0/1). RAM.
pub const LOCK: Register = reg(47, 1, "lock");
/// Punch: minimum drive current (default 32). RAM.
pub const PUNCH: Register = reg(48, 2, "punch");
/// Size of the control table.
pub const TABLE_SIZE: usize = 50;
/// First RAM address; EEPROM lies below.
pub const RAM_START: u8 = 24;

/// AX-12A model number.
pub const AX12A_MODEL: u16 = 12;
/// Radians per position tick (0.29°).
pub const RAD_PER_TICK: f64 = 0.005117;
/// Centre tick: the servo's middle position.
pub const CENTER_TICK: i32 = 512;
/// Highest position tick.
pub const MAX_TICK: i32 = 1023;
/// rpm per speed unit.
pub const RPM_PER_SPEED_UNIT: f64 = 0.111;
/// rad/s per speed unit.
pub const RAD_S_PER_SPEED_UNIT: f64 = RPM_PER_SPEED_UNIT * std::f64::consts::TAU / 60.0;
/// Stall torque at 12 V (N·m).
pub const STALL_TORQUE: f64 = 1.5;

/// A signed speed (rad/s) from a present-speed value (bit 10 set = clockwise,
/// taken as negative).
pub fn speed_to_rad_s(raw: u16) -> f64 {
    let mag = (raw & 0x3FF) as f64 * RAD_S_PER_SPEED_UNIT;
    if raw & 0x400 != 0 {
        -mag
    } else {
        mag
    }
}

/// A signed load as a fraction of stall torque (bit 10 set = clockwise, negative).
pub fn load_to_fraction(raw: u16) -> f64 {
    let mag = (raw & 0x3FF) as f64 / 1023.0;
    if raw & 0x400 != 0 {
        -mag
    } else {
        mag
    }
}

/// A moving-speed register value for a speed in rad/s (clamped to 1…1023).
pub fn rad_s_to_speed(w: f64) -> u16 {
    (w / RAD_S_PER_SPEED_UNIT).round().clamp(1.0, 1023.0) as u16
}

/// A little-endian 16-bit register value from its bytes.
pub fn u16_le(b: &[u8]) -> u16 {
    u16::from_le_bytes([b.first().copied().unwrap_or(0), b.get(1).copied().unwrap_or(0)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units() {
        // 59 rpm no-load ≈ 531 units ≈ 6.2 rad/s.
        assert!((speed_to_rad_s(531) - 6.17).abs() < 0.01);
        assert!((speed_to_rad_s(531 | 0x400) + 6.17).abs() < 0.01);
        assert_eq!(rad_s_to_speed(6.17), 531);
        assert!((load_to_fraction(1023) - 1.0).abs() < 1e-12);
        assert!((300f64.to_radians() / 1023.0 - RAD_PER_TICK).abs() < 2e-6);
        assert_eq!(u16_le(&[0x00, 0x02]), 512);
    }
}
