//! `cpggym-server dxl scan` and `cpggym-server dxl-sim`: the first tools a user with a
//! robot (or without one) runs.

use anyhow::{Context, Result};
use cpggym_env::dynamixel::{self, Bus, BusConfig, Faults, PtyChain, VirtualChain};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Arguments of `dxl scan`.
#[derive(clap::Args)]
pub struct ScanArgs {
    /// Serial port (e.g. /dev/ttyUSB0).
    #[arg(long)]
    port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// Scan every ID 0–253 instead of the Bioloid's 1–18.
    #[arg(long)]
    all: bool,
    /// Reply timeout (ms).
    #[arg(long, default_value_t = 20)]
    timeout_ms: u64,
}

/// `dxl` subcommands.
#[derive(clap::Subcommand)]
pub enum DxlCommand {
    /// List the servos on a bus: IDs, models, positions, voltage, temperature.
    Scan(ScanArgs),
}

/// Runs a `dxl` subcommand.
pub fn run(cmd: DxlCommand) -> Result<()> {
    match cmd {
        DxlCommand::Scan(a) => {
            let mut bus = Bus::open(&a.port, BusConfig { baud: a.baud, timeout_ms: a.timeout_ms, retries: 0 })?;
            if let Some(w) = dynamixel::bus::latency_warning(&a.port, dynamixel::bus::ftdi_latency_ms(&a.port)) {
                eprintln!("warning: {w}");
            }
            let ids: Vec<u8> = if a.all { (0..=253).collect() } else { (1..=18).collect() };
            let found = dynamixel::scan(&mut bus, ids.iter().copied())?;
            println!("{:>3}  {:>6}  {:>3}  {:>5}  {:>6}  {:>5}  {:>6}  error", "id", "model", "fw", "tick", "volts", "°C", "torque");
            for s in &found {
                let model = if s.model == dynamixel::control_table::AX12A_MODEL { "AX-12A".to_string() } else { s.model.to_string() };
                println!("{:>3}  {:>6}  {:>3}  {:>5}  {:>6.1}  {:>5}  {:>6}  {}", s.id, model, s.firmware, s.position, s.voltage, s.temperature, if s.torque { "on" } else { "off" }, s.error);
            }
            let missing: Vec<String> = ids.iter().filter(|i| !found.iter().any(|s| s.id == **i)).map(|i| i.to_string()).collect();
            if !a.all && !missing.is_empty() {
                println!("missing of 1-18: {}", missing.join(", "));
            }
            println!("found {} servo(s) on {} at {} baud", found.len(), a.port, a.baud);
            Ok(())
        }
    }
}

fn ids(list: &[String]) -> Result<Vec<u8>> {
    list.iter().map(|s| s.parse::<u8>().with_context(|| format!("'{s}' is not a servo ID"))).collect()
}

/// Arguments of `dxl-sim`.
#[derive(clap::Args)]
pub struct SimArgs {
    /// Serve on a new pseudo-terminal and print its path (the only transport).
    #[arg(long)]
    pty: bool,
    /// Servo IDs on the virtual bus.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18")]
    ids: Vec<String>,
    /// Start position of every servo (ticks).
    #[arg(long, default_value_t = 512)]
    position: u16,
    /// IDs that never answer.
    #[arg(long, value_delimiter = ',')]
    missing: Vec<String>,
    /// IDs whose replies have a bad checksum.
    #[arg(long, value_delimiter = ',')]
    corrupt: Vec<String>,
    /// IDs that reply late, as ID:MS (e.g. 5:50).
    #[arg(long, value_delimiter = ',')]
    late: Vec<String>,
    /// IDs that report overload.
    #[arg(long, value_delimiter = ',')]
    overload: Vec<String>,
    /// Answer after each servo's return delay, as the real servos do.
    #[arg(long)]
    return_delay: bool,
    /// Write the pty path to this file once ready.
    #[arg(long)]
    ready_file: Option<std::path::PathBuf>,
}

/// Runs the virtual chain until Ctrl-C.
pub fn sim(a: SimArgs) -> Result<()> {
    anyhow::ensure!(a.pty, "give --pty: the virtual chain serves on a pseudo-terminal");
    let mut late = Vec::new();
    for l in &a.late {
        let (id, ms) = l.split_once(':').with_context(|| format!("--late {l}: expected ID:MS"))?;
        late.push((id.parse::<u8>().with_context(|| format!("--late {l}"))?, Duration::from_millis(ms.parse().with_context(|| format!("--late {l}"))?)));
    }
    let faults = Faults { missing: ids(&a.missing)?, corrupt: ids(&a.corrupt)?, late, overload: ids(&a.overload)? };
    let mut chain = VirtualChain::new(&ids(&a.ids)?, a.position);
    chain.faults = faults;
    chain.honour_return_delay = a.return_delay;
    let pty = PtyChain::start(chain).context("starting the virtual chain")?;
    println!("virtual AX-12A chain ({} servos) on {}", a.ids.len(), pty.path());
    println!("try: cpggym-server dxl scan --port {}", pty.path());
    if let Some(f) = &a.ready_file {
        std::fs::write(f, pty.path()).with_context(|| format!("writing {}", f.display()))?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
