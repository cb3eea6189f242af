//! `cpggym-server`: the cpggym environment server and its tools.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cpggym-server", version, about = "Bioloid CPG environment: server, CPG traces and simulation benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write a CSV trace (t,o0,o1,…) of a Matsuoka CPG network, one row per step.
    CpgTrace(cli::trace::TraceArgs),
    /// Measure simulated seconds per wall second, and compare with MuJoCo/PyBullet.
    SimBench(cli::bench::BenchArgs),
    /// Serve environments over ZeroMQ + MessagePack (see docs/protocol.md).
    Serve(ServeArgs),
    /// Create a CURVE key pair for `serve --curve-keys DIR`: DIR/server.key (public, for
    /// clients) and DIR/server.key_secret (mode 0600). Existing keys are never replaced.
    Keygen(KeygenArgs),
    /// Run one seeded episode with seeded random actions and print a digest of it.
    Rollout(cli::rollout::RolloutArgs),
    /// Dynamixel bus tools (`dxl scan --port …`).
    Dxl {
        #[command(subcommand)]
        command: cli::dxl::DxlCommand,
    },
    /// A virtual AX-12A chain on a pseudo-terminal, to try the tools without a robot.
    DxlSim(cli::dxl::SimArgs),
    /// The contact-fidelity suite: closed-form contact cases in each engine and MuJoCo.
    Fidelity(cli::fidelity::FidelityArgs),
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Endpoint to bind: tcp://HOST:PORT (port * picks a free one) or ipc://PATH.
    #[arg(long, default_value = "tcp://127.0.0.1:5555")]
    bind: String,
    /// Shared access token that clients must send in hello. Required for a non-loopback
    /// bind. Also read from $CPGGYM_TOKEN.
    #[arg(long, env = "CPGGYM_TOKEN")]
    token: Option<String>,
    /// Encrypt every link with CURVE, with the key pair in this directory (made by
    /// `cpggym-server keygen DIR`): clients need DIR/server.key. A credential for a
    /// non-loopback bind on its own; --token is checked as well if given.
    // No environment variable: the Python client's private servers inherit its
    // environment, and one would turn CURVE on for servers whose client holds no key.
    #[arg(long, value_name = "DIR")]
    curve_keys: Option<std::path::PathBuf>,
    /// With --curve-keys: admit only these clients, a directory of their public
    /// certificates (`*.key`, from `cpggym-server keygen DIR --name NAME`) or one such
    /// file. Clients then connect with their own key pair (`client_key=` in Python,
    /// `cpggym-ga --client-key`).
    #[arg(long, value_name = "PATH", requires = "curve_keys")]
    curve_clients: Option<std::path::PathBuf>,
    /// Reclaim sessions silent for this many seconds.
    #[arg(long, default_value_t = 300.0)]
    idle_timeout: f64,
    /// Largest accepted message, in bytes.
    #[arg(long, default_value_t = 16 << 20)]
    max_message_bytes: i64,
    /// Worker threads (default: one per core).
    #[arg(long)]
    workers: Option<usize>,
    /// Exit when the process with this PID exits (used by the embedding Python client).
    #[arg(long)]
    exit_with_parent: Option<u32>,
    /// Write the bound endpoint to this file once ready (for `tcp://…:*`).
    #[arg(long)]
    ready_file: Option<std::path::PathBuf>,
    /// Log session starts and reclaims to stderr.
    #[arg(long)]
    verbose: bool,
    /// Microseconds to keep polling without sleeping after a reply while workers are
    /// idle (0: always sleep). Trades a little CPU for round-trip latency.
    #[arg(long, default_value_t = 0)]
    spin_us: u64,
    /// Run the I/O thread (and libzmq's) on this CPU, workers on all: for a client that
    /// pins its own thread to the same CPU (the embedded Python client does).
    #[arg(long)]
    pin_io: Option<usize>,
    /// Also serve the starting client's session over two inherited pipe descriptors,
    /// READ,WRITE (requests in, replies out; length-prefixed MessagePack, see
    /// docs/protocol.md). Unix only; the embedded Python client uses it.
    #[arg(long, value_name = "READ,WRITE", value_parser = parse_fd_pair)]
    owner_pipe: Option<(i32, i32)>,
    /// Serve at most this many simulated seconds, all sessions together: steps asked
    /// for afterwards get `budget_exhausted` (an algorithm's budget, counted here).
    #[arg(long)]
    budget_sim_seconds: Option<f64>,
    /// Also serve a live view of every env in a browser, over HTTP on HOST:PORT (port 0
    /// picks a free one): read-only; off loopback it needs --token (the page takes
    /// ?token=…).
    #[arg(long, value_name = "HOST:PORT")]
    viewer: Option<String>,
    /// Write the live view's URL to this file once it listens (for `--viewer …:0`).
    #[arg(long, requires = "viewer")]
    viewer_ready_file: Option<std::path::PathBuf>,
    /// The robot: the simulation, or the real one on a Dynamixel bus (one client at a
    /// time).
    #[command(flatten)]
    robot: cpggym_env::dynamixel::RobotFlags,
}

#[derive(clap::Args)]
struct KeygenArgs {
    /// Directory for the key files (created, mode 0700, if missing).
    dir: std::path::PathBuf,
    /// The files' name: NAME.key and NAME.key_secret. `server` for a server; another
    /// name for a client of an allow-list (`serve --curve-clients`).
    #[arg(long, default_value = "server")]
    name: String,
}

fn keygen(a: KeygenArgs) -> anyhow::Result<()> {
    let pair = cpggym_env::server::curve::generate_into(&a.dir, &a.name)?;
    let (public, secret) = (a.dir.join(format!("{}.key", a.name)), a.dir.join(format!("{}.key_secret", a.name)));
    if a.name == "server" {
        eprintln!("cpggym-server: wrote {} (give it to clients) and {} (keep it private)", public.display(), secret.display());
        eprintln!("cpggym-server: serve with `cpggym-server serve --curve-keys {}`", a.dir.display());
    } else {
        eprintln!("cpggym-server: wrote {} (put it in the server's --curve-clients directory) and {} (the client's own: client_key=, --client-key)", public.display(), secret.display());
    }
    // The public key alone on stdout, for scripts.
    println!("{}", pair.public_z85());
    Ok(())
}

/// Writes `text` to `f` whole: through a temporary file, so a reader polling for it
/// never sees half of it.
fn write_ready(f: &std::path::Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    let tmp = f.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, f).with_context(|| format!("writing {}", f.display()))
}

fn parse_fd_pair(s: &str) -> Result<(i32, i32), String> {
    let (r, w) = s.split_once(',').ok_or_else(|| format!("expected READ,WRITE descriptor numbers, got {s:?}"))?;
    let num = |x: &str| x.trim().parse::<i32>().ok().filter(|n| *n >= 0).ok_or_else(|| format!("{x:?} is not a descriptor number"));
    Ok((num(r)?, num(w)?))
}

fn serve(a: ServeArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    if !(a.idle_timeout.is_finite() && a.idle_timeout > 0.0) {
        anyhow::bail!("--idle-timeout must be positive");
    }
    let mut cfg = cpggym_env::server::ServerConfig {
        bind: a.bind,
        token: a.token,
        curve: a.curve_keys.as_deref().map(cpggym_env::server::curve::load_dir).transpose()?,
        curve_clients: a.curve_clients.as_deref().map(cpggym_env::server::curve::read_client_keys).transpose()?,
        idle_timeout: std::time::Duration::from_secs_f64(a.idle_timeout),
        max_message_bytes: a.max_message_bytes,
        exit_with_parent: a.exit_with_parent,
        verbose: a.verbose,
        spin: std::time::Duration::from_micros(a.spin_us),
        pin_io: a.pin_io,
        owner_pipe: a.owner_pipe,
        viewer: a.viewer.map(|bind| cpggym_env::viewer::live::ViewerConfig { bind, ..Default::default() }),
        ..Default::default()
    };
    if let Some(w) = a.workers {
        cfg.workers = w.max(1);
    }
    if let Some(b) = a.budget_sim_seconds {
        if !(b.is_finite() && b > 0.0) {
            anyhow::bail!("--budget-sim-seconds must be a positive number of simulated seconds, got {b}");
        }
        cfg.budget_sim_seconds = Some(b);
    }
    if let Some(dxl) = a.robot.dxl()? {
        // Check the bus now, so a wrong port fails at start, not at the first make.
        let mut bus = cpggym_env::dynamixel::Bus::open(&dxl.port, dxl.bus.clone())?;
        let found = cpggym_env::dynamixel::scan(&mut bus, 1..=18)?;
        eprintln!("cpggym-server: {} of 18 servos answer on {}", found.len(), dxl.port);
        cfg.robot = Some(dxl);
    }
    // Ctrl-C stops serving and drops every env: a real robot's torque goes off.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, std::sync::atomic::Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    cfg.stop = Some(stop);
    let server_key = cfg.curve.as_ref().map(|k| k.public_z85());
    let mut server = cpggym_env::server::Server::bind(cfg)?;
    let ep = server.endpoint();
    match &server_key {
        Some(k) => eprintln!("cpggym-server: serving on {ep} (CURVE, server key {k})"),
        None => eprintln!("cpggym-server: serving on {ep}"),
    }
    if let Some(url) = server.viewer_url() {
        eprintln!("cpggym-server: live view at {url}");
        if let Some(f) = &a.viewer_ready_file {
            write_ready(f, &url)?;
        }
    }
    if let Some(f) = &a.ready_file {
        write_ready(f, &ep)?;
    }
    server.run()
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::CpgTrace(a) => cli::trace::run(a),
        Command::SimBench(a) => cli::bench::run(a),
        Command::Rollout(a) => cli::rollout::run(a),
        Command::Serve(a) => serve(a),
        Command::Keygen(a) => keygen(a),
        Command::Dxl { command } => cli::dxl::run(command),
        Command::DxlSim(a) => cli::dxl::sim(a),
        Command::Fidelity(a) => cli::fidelity::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
