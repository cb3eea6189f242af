//! The command-line flags that choose the robot and its bus, shared by every command that
//! can drive the real robot (`cpggym-server serve`, `cpggym-ga replay`), so that both
//! take the same words and check them the same way.

use super::DxlConfig;
use crate::error::ConfigError;
use crate::robot::RobotKind;
use std::path::PathBuf;

/// `--robot`, `--port`, `--baud` and `--dxl-config`.
#[derive(Debug, Clone, clap::Args)]
pub struct RobotFlags {
    /// `sim` (the simulation, the default) or `dynamixel` (the real robot).
    #[arg(long, value_enum, default_value_t = RobotKind::Sim, hide_possible_values = true)]
    pub robot: RobotKind,
    /// Serial port of the Dynamixel bus (with --robot dynamixel).
    #[arg(long)]
    pub port: Option<String>,
    /// Baud rate of the bus.
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
    /// Hardware settings (TOML: control_hz, max_speed, torque_limit, soft_start_s,
    /// [bus] timeout_ms/retries).
    #[arg(long)]
    pub dxl_config: Option<PathBuf>,
}

impl RobotFlags {
    /// The bus settings for `--robot dynamixel`, from the settings file with the port
    /// and baud rate of the flags, checked; `None` for the simulation. Bus flags without
    /// `--robot dynamixel`, or the robot without a port, are errors naming the flag.
    pub fn dxl(&self) -> Result<Option<DxlConfig>, ConfigError> {
        match self.robot {
            RobotKind::Sim => {
                if self.port.is_some() || self.dxl_config.is_some() {
                    return Err(ConfigError::document("--port and --dxl-config need --robot dynamixel"));
                }
                Ok(None)
            }
            RobotKind::Dynamixel => {
                let mut dxl = match &self.dxl_config {
                    Some(p) => DxlConfig::from_file(p)?,
                    None => DxlConfig::default(),
                };
                dxl.port = self.port.clone().ok_or_else(|| ConfigError::document("--robot dynamixel needs --port (e.g. /dev/ttyUSB0)"))?;
                dxl.bus.baud = self.baud;
                dxl.validate()?;
                Ok(Some(dxl))
            }
        }
    }
}
