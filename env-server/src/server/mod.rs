//! The ZeroMQ environment server: sessions, validation and limits over [`crate::Env`].
//!
//! One I/O thread owns a ROUTER socket and every session. Each client (ZeroMQ identity)
//! is a session that owns its envs; its requests run strictly in order, one at a time,
//! so a client that floods can occupy at most one worker, and its queue is capped.
//! Env work (reset, step, step_many) runs on a pool of worker threads, which send their
//! replies back over an inproc socket; `step_many` spreads its envs over all cores.
//! The binding is libzmq (`zmq` crate) for its message-size limit, high-water marks
//! and robustness against malformed frames: see docs/protocol.md.

pub mod affinity;
pub mod pipe;
pub mod protocol;
pub mod stats;

use crate::env::{Env, EnvConfig, EnvError, Mode, StepResult};
use crossbeam_channel::{Receiver, Sender};
use protocol::{decode_f32, f32_bin, get, get_u64, map, ok, Code, Failure, ENV_IDS, PROTOCOL_VERSION};
use rayon::prelude::*;
use rmpv::Value;
use stats::Stats;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Server settings. Defaults are documented per field.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// ZeroMQ endpoint to bind. Default `tcp://127.0.0.1:5555`.
    pub bind: String,
    /// Shared access token checked in `hello`. Required to bind a non-loopback address.
    pub token: Option<String>,
    /// Sessions silent for longer are reclaimed with their envs. Default 300 s.
    pub idle_timeout: Duration,
    /// Largest accepted message (bytes); libzmq drops the connection of a peer that
    /// announces a larger one. Default 16 MiB.
    pub max_message_bytes: i64,
    /// Envs one client may hold open. Default 256.
    pub max_envs_per_client: usize,
    /// Requests one client may have waiting. Default 64.
    pub max_queue: usize,
    /// Worker threads. Default: the number of cores.
    pub workers: usize,
    /// Exit when this process is gone (the embedding Python client's PID).
    pub exit_with_parent: Option<u32>,
    /// Print one line per session start and reclaim.
    pub verbose: bool,
    /// After a reply, keep polling without sleeping for this long while no worker is
    /// busy: a client stepping one env sends its next request within microseconds, and
    /// on a VM a sleeping thread takes far longer than that to wake. 0 disables it.
    /// Default 0: measured on this 2-vCPU VM, the client's spin pays and the server's
    /// does not (docs/benchmarks.md).
    pub spin: Duration,
    /// Serve the real robot on this Dynamixel bus instead of simulations: one client
    /// at a time owns it. Default none.
    pub robot: Option<crate::dynamixel::DxlConfig>,
    /// Stop serving when this becomes true (a Ctrl-C handler sets it), dropping every
    /// env: a real robot's torque goes off. Default none.
    pub stop: Option<Arc<std::sync::atomic::AtomicBool>>,
    /// Run the I/O thread (which steps cpg-mode envs inline) and libzmq's I/O thread on
    /// this CPU; workers keep every CPU the process may use. The embedding Python
    /// client pins its own thread to the same CPU (see [`affinity`]). Default none.
    pub pin_io: Option<usize>,
    /// Also serve one session, the embedding client's, over these inherited pipe
    /// descriptors (requests in, replies out), framed as in [`pipe`]: fewer thread
    /// hand-offs than ZeroMQ. The session ends when the client closes its end. Unix
    /// only. Default none.
    pub owner_pipe: Option<(i32, i32)>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: "tcp://127.0.0.1:5555".into(),
            token: None,
            idle_timeout: Duration::from_secs(300),
            max_message_bytes: 16 << 20,
            max_envs_per_client: 256,
            max_queue: 64,
            workers: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            exit_with_parent: None,
            verbose: false,
            spin: Duration::ZERO,
            robot: None,
            stop: None,
            pin_io: None,
            owner_pipe: None,
        }
    }
}

/// Whether an endpoint is reachable only from this machine.
pub fn is_local_endpoint(ep: &str) -> bool {
    if ep.starts_with("ipc://") || ep.starts_with("inproc://") {
        return true;
    }
    let Some(rest) = ep.strip_prefix("tcp://") else { return false };
    let host = match rest.rsplit_once(':') {
        Some((h, _)) => h,
        None => rest,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host == "::1" || host.starts_with("127.")
}

type SharedEnv = Arc<Mutex<Env>>;

struct Pending {
    envelope: Vec<Vec<u8>>,
    request: Value,
    received: Instant,
}

struct Session {
    envs: HashMap<u64, SharedEnv>,
    queue: VecDeque<Pending>,
    busy: Option<Instant>,
    last_seen: Instant,
    greeted: bool,
}

/// Work handed to a worker: computes a reply.
struct Job {
    identity: Vec<u8>,
    envelope: Vec<Vec<u8>>,
    work: Box<dyn FnOnce() -> (Value, u64, f64) + Send>,
}

/// The server.
pub struct Server {
    cfg: ServerConfig,
    /// Held so the context outlives every socket made from it.
    _ctx: zmq::Context,
    router: zmq::Socket,
    done: zmq::Socket,
    jobs: Option<Sender<Job>>,
    workers: Vec<std::thread::JoinHandle<()>>,
    sessions: HashMap<Vec<u8>, Session>,
    owners: HashMap<u64, Vec<u8>>,
    next_env: u64,
    stats: Stats,
    curve: bool,
    in_flight: usize,
    /// Set while an env owns the real robot.
    robot_busy: Arc<std::sync::atomic::AtomicBool>,
    /// The embedding client's pipe, while it is open.
    pipe: Option<pipe::OwnerPipe>,
}

const DONE_ENDPOINT: &str = "inproc://cpggym-done";

fn sock_err(what: &str, e: zmq::Error) -> anyhow::Error {
    anyhow::anyhow!("{what}: {e}")
}

impl Server {
    /// Binds the sockets and starts the workers.
    pub fn bind(cfg: ServerConfig) -> anyhow::Result<Self> {
        if !is_local_endpoint(&cfg.bind) && cfg.token.is_none() {
            anyhow::bail!("refusing to bind {} without an access credential: pass --token (clients then send it in hello)", cfg.bind);
        }
        // Pinned before the first socket: libzmq starts its I/O thread then, and a new
        // thread inherits its creator's affinity. Workers get the original set back.
        let all_cpus = match cfg.pin_io {
            Some(cpu) => Some(affinity::pin_current_thread(cpu).map_err(|e| anyhow::anyhow!("--pin-io {cpu}: {e}"))?),
            None => None,
        };
        let owner_pipe = match cfg.owner_pipe {
            Some((r, w)) => {
                let max = cfg.max_message_bytes.max(0) as usize;
                // Replies the owner leaves unread are capped at four largest messages'
                // worth; past that they are dropped, as past a ROUTER's high-water mark.
                Some(pipe::OwnerPipe::from_fds(r, w, max, max.saturating_mul(4)).map_err(|e| anyhow::anyhow!("--owner-pipe {r},{w}: {e}"))?)
            }
            None => None,
        };
        let ctx = zmq::Context::new();
        let router = ctx.socket(zmq::ROUTER).map_err(|e| sock_err("ROUTER socket", e))?;
        router.set_maxmsgsize(cfg.max_message_bytes).map_err(|e| sock_err("ZMQ_MAXMSGSIZE", e))?;
        router.set_rcvhwm(1000).map_err(|e| sock_err("ZMQ_RCVHWM", e))?;
        router.set_sndhwm(1000).map_err(|e| sock_err("ZMQ_SNDHWM", e))?;
        router.set_linger(0).map_err(|e| sock_err("ZMQ_LINGER", e))?;
        router.bind(&cfg.bind).map_err(|e| sock_err(&format!("binding {}", cfg.bind), e))?;
        let done = ctx.socket(zmq::PULL).map_err(|e| sock_err("PULL socket", e))?;
        done.bind(DONE_ENDPOINT).map_err(|e| sock_err("inproc bind", e))?;
        let (tx, rx) = crossbeam_channel::unbounded::<Job>();
        let mut workers = Vec::new();
        for i in 0..cfg.workers.max(1) {
            let push = ctx.socket(zmq::PUSH).map_err(|e| sock_err("PUSH socket", e))?;
            push.connect(DONE_ENDPOINT).map_err(|e| sock_err("inproc connect", e))?;
            let rx: Receiver<Job> = rx.clone();
            let cpus = all_cpus.clone();
            workers.push(
                std::thread::Builder::new()
                    .name(format!("cpggym-worker-{i}"))
                    .spawn(move || {
                        if let Some(cpus) = cpus {
                            // Best effort: a worker left on the I/O thread's CPU is slower, not wrong.
                            let _ = cpus.apply_to_current_thread();
                        }
                        worker(rx, push)
                    })
                    .map_err(anyhow::Error::from)?,
            );
        }
        Ok(Self {
            curve: zmq::has("curve").unwrap_or(false),
            cfg,
            _ctx: ctx,
            router,
            done,
            jobs: Some(tx),
            workers,
            sessions: HashMap::new(),
            owners: HashMap::new(),
            next_env: 1,
            stats: Stats::new(),
            in_flight: 0,
            robot_busy: Arc::new(std::sync::atomic::AtomicBool::new(false)),
            pipe: owner_pipe,
        })
    }

    /// The endpoint actually bound (resolves `tcp://127.0.0.1:*`).
    pub fn endpoint(&self) -> String {
        self.router.get_last_endpoint().ok().and_then(|r| r.ok()).unwrap_or_else(|| self.cfg.bind.clone())
    }

    /// Serves until the parent process (if any) exits. Never returns on a request.
    pub fn run(&mut self) -> anyhow::Result<()> {
        let mut last_sweep = Instant::now();
        let mut last_activity = Instant::now();
        loop {
            // Spin briefly after activity while the workers are idle (they would lose
            // the core to the spin), then sleep in poll.
            let spinning = self.in_flight == 0 && last_activity.elapsed() < self.cfg.spin;
            let (router_ready, done_ready, pipe_ready, pipe_writable) = {
                let mut items = vec![self.router.as_poll_item(zmq::POLLIN), self.done.as_poll_item(zmq::POLLIN)];
                #[cfg(unix)]
                if let Some(p) = &self.pipe {
                    items.push(zmq::PollItem::from_fd(p.read_fd(), zmq::POLLIN));
                    if p.wants_write() {
                        items.push(zmq::PollItem::from_fd(p.write_fd(), zmq::POLLOUT));
                    }
                }
                match zmq::poll(&mut items, if spinning { 0 } else { 250 }) {
                    Ok(_) => (
                        items[0].is_readable(),
                        items[1].is_readable(),
                        // A hang-up (the owner closed) reports as an error event: read to see it.
                        items.get(2).is_some_and(|i| i.is_readable() || i.is_error()),
                        items.get(3).is_some_and(|i| i.is_writable() || i.is_error()),
                    ),
                    Err(zmq::Error::EINTR) => (false, false, false, false),
                    Err(e) => return Err(sock_err("poll", e)),
                }
            };
            if self.cfg.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst)) {
                eprintln!("cpggym-server: stopping");
                self.sessions.clear();
                return Ok(());
            }
            let active = router_ready || done_ready || pipe_ready;
            if active {
                last_activity = Instant::now();
            }
            if pipe_writable {
                if let Some(p) = &mut self.pipe {
                    p.flush();
                }
            }
            if done_ready {
                self.drain_done();
            }
            if router_ready {
                self.drain_requests();
            }
            if pipe_ready {
                self.drain_pipe();
            }
            if active {
                // From the end of the work: the next request follows the reply.
                last_activity = Instant::now();
            }
            if last_sweep.elapsed() > Duration::from_secs(1) {
                last_sweep = Instant::now();
                self.reclaim_idle();
                if let Some(pid) = self.cfg.exit_with_parent {
                    if !std::path::Path::new(&format!("/proc/{pid}")).exists() {
                        eprintln!("cpggym-server: parent {pid} is gone, exiting");
                        return Ok(());
                    }
                }
            }
        }
    }

    fn drain_requests(&mut self) {
        // Bounded per wake-up so that replies keep flowing under a flood.
        for _ in 0..256 {
            let frames = match self.router.recv_multipart(zmq::DONTWAIT) {
                Ok(f) => f,
                Err(zmq::Error::EAGAIN) => return,
                Err(_) => return,
            };
            self.on_frames(frames);
        }
    }

    /// Requests from the owner's pipe, as if they had come over the ROUTER socket from
    /// [`pipe::PIPE_IDENTITY`]; when the owner has closed its end, its session goes.
    fn drain_pipe(&mut self) {
        let Some(p) = &mut self.pipe else { return };
        let incoming = p.read(1 << 20);
        let closed = p.is_closed();
        for msg in incoming {
            match msg {
                pipe::Incoming::Frame(payload) => self.on_frames(vec![pipe::PIPE_IDENTITY.to_vec(), payload]),
                pipe::Incoming::Oversized(n) => {
                    let limit = self.cfg.max_message_bytes;
                    let f = Failure::new(Code::BadMessage, format!("message of {n} bytes is over the limit of {limit}"));
                    self.reply_now(&[pipe::PIPE_IDENTITY.to_vec()], Err(f), Instant::now());
                }
            }
        }
        if closed {
            self.pipe = None;
            self.end_session(pipe::PIPE_IDENTITY, "the owner closed its pipe, ending its session");
        }
    }

    fn on_frames(&mut self, mut frames: Vec<Vec<u8>>) {
        if frames.len() < 2 {
            return;
        }
        let payload = frames.pop().unwrap_or_default();
        // DEALER clients send [identity, payload]; REQ clients [identity, "", payload].
        let envelope = frames;
        let identity = envelope[0].clone();
        let now = Instant::now();
        let request = match rmpv::decode::read_value(&mut payload.as_slice()) {
            Ok(v) if v.is_map() => v,
            Ok(_) => return self.reply_now(&envelope, Err(Failure::new(Code::BadMessage, "request must be a MessagePack map")), now),
            Err(e) => return self.reply_now(&envelope, Err(Failure::new(Code::BadMessage, format!("not MessagePack: {e}"))), now),
        };
        let max_queue = self.cfg.max_queue;
        let verbose = self.cfg.verbose;
        let session = self.sessions.entry(identity.clone()).or_insert_with(|| {
            if verbose {
                eprintln!("cpggym-server: new session");
            }
            Session { envs: HashMap::new(), queue: VecDeque::new(), busy: None, last_seen: now, greeted: false }
        });
        session.last_seen = now;
        if session.queue.len() >= max_queue {
            let f = Failure::new(Code::TooManyRequests, format!("more than {max_queue} requests waiting: read the replies before sending more"));
            return self.reply_now(&envelope, Err(f), now);
        }
        session.queue.push_back(Pending { envelope, request, received: now });
        self.pump(&identity);
    }

    /// Runs a session's queued requests until one goes to a worker or the queue is empty.
    fn pump(&mut self, identity: &[u8]) {
        loop {
            let Some(session) = self.sessions.get_mut(identity) else { return };
            if session.busy.is_some() {
                return;
            }
            let Some(p) = session.queue.pop_front() else { return };
            match self.handle(identity, &p.request) {
                Handled::Now(reply) => self.reply_now(&p.envelope, reply, p.received),
                Handled::Inline(work) => {
                    let t0 = Instant::now();
                    let (reply, steps, sim) = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)) {
                        Ok(r) => r,
                        Err(_) => (protocol::error(&Failure::new(Code::Internal, "the env panicked; it may need a reset")), 0, 0.0),
                    };
                    self.stats.steps += steps;
                    self.stats.sim_seconds += sim;
                    self.stats.compute_seconds += t0.elapsed().as_secs_f64();
                    if get(&reply, "ok").and_then(|v| v.as_bool()) == Some(false) {
                        self.stats.errors += 1;
                    }
                    self.send(&p.envelope, &protocol::encode(&reply));
                    self.stats.requests += 1;
                    self.stats.record_latency(p.received.elapsed().as_micros() as u64);
                }
                Handled::Later(work) => {
                    if let Some(s) = self.sessions.get_mut(identity) {
                        s.busy = Some(p.received);
                    }
                    let job = Job { identity: identity.to_vec(), envelope: p.envelope, work };
                    if let Some(tx) = &self.jobs {
                        if tx.send(job).is_ok() {
                            self.in_flight += 1;
                        }
                    }
                    return;
                }
            }
        }
    }

    fn reply_now(&mut self, envelope: &[Vec<u8>], reply: Result<Value, Failure>, received: Instant) {
        let v = match reply {
            Ok(v) => v,
            Err(f) => {
                self.stats.errors += 1;
                protocol::error(&f)
            }
        };
        self.send(envelope, &protocol::encode(&v));
        self.stats.requests += 1;
        self.stats.record_latency(received.elapsed().as_micros() as u64);
    }

    fn send(&mut self, envelope: &[Vec<u8>], payload: &[u8]) {
        if envelope.first().is_some_and(|id| id == pipe::PIPE_IDENTITY) {
            if let Some(p) = &mut self.pipe {
                p.send(payload);
            }
            return;
        }
        let mut parts: Vec<&[u8]> = envelope.iter().map(|e| e.as_slice()).collect();
        parts.push(payload);
        // A peer that is gone or not reading loses its reply; nobody else waits for it.
        let _ = self.router.send_multipart(parts, zmq::DONTWAIT);
    }

    fn drain_done(&mut self) {
        loop {
            let frames = match self.done.recv_multipart(zmq::DONTWAIT) {
                Ok(f) => f,
                Err(_) => return,
            };
            // [stats (steps u64, sim f64, compute f64, error u8), identity, envelope…, payload]
            if frames.len() < 3 {
                continue;
            }
            let st = &frames[0];
            if st.len() == 25 {
                let steps = u64::from_le_bytes(st[0..8].try_into().unwrap_or([0; 8]));
                let sim = f64::from_le_bytes(st[8..16].try_into().unwrap_or([0; 8]));
                let compute = f64::from_le_bytes(st[16..24].try_into().unwrap_or([0; 8]));
                self.stats.steps += steps;
                self.stats.sim_seconds += sim;
                self.stats.compute_seconds += compute;
                self.stats.errors += st[24] as u64;
            }
            self.in_flight = self.in_flight.saturating_sub(1);
            let identity = frames[1].clone();
            let envelope = &frames[2..frames.len() - 1];
            let payload = &frames[frames.len() - 1];
            self.send(envelope, payload);
            self.stats.requests += 1;
            if let Some(s) = self.sessions.get_mut(&identity) {
                if let Some(t) = s.busy.take() {
                    self.stats.record_latency(t.elapsed().as_micros() as u64);
                }
            }
            self.pump(&identity);
        }
    }

    fn reclaim_idle(&mut self) {
        let timeout = self.cfg.idle_timeout;
        let stale: Vec<Vec<u8>> = self
            .sessions
            .iter()
            // The owner's pipe says itself when the owner is gone (end of file): an owner
            // that is only idle, say a notebook left open, keeps its envs.
            .filter(|(k, s)| s.busy.is_none() && s.queue.is_empty() && s.last_seen.elapsed() > timeout && k.as_slice() != pipe::PIPE_IDENTITY)
            .map(|(k, _)| k.clone())
            .collect();
        for k in stale {
            self.end_session(&k, "reclaimed an idle session");
        }
    }

    /// Drops a session with its envs.
    fn end_session(&mut self, identity: &[u8], why: &str) {
        if let Some(s) = self.sessions.remove(identity) {
            for h in s.envs.keys() {
                self.owners.remove(h);
            }
            if self.cfg.verbose {
                eprintln!("cpggym-server: {why} with {} envs", s.envs.len());
            }
        }
    }

    fn env_of(&self, identity: &[u8], req: &Value) -> Result<(u64, SharedEnv), Failure> {
        let h = get_u64(req, "env")?;
        let session = self.sessions.get(identity).ok_or_else(|| Failure::new(Code::Internal, "no session"))?;
        match session.envs.get(&h) {
            Some(e) => Ok((h, e.clone())),
            None if self.owners.contains_key(&h) => Err(Failure::new(Code::UnknownEnv, format!("env {h} belongs to another client"))),
            None => Err(Failure::new(Code::UnknownEnv, format!("no env {h} (closed, never made, or reclaimed after the idle timeout)"))),
        }
    }

    fn handle(&mut self, identity: &[u8], req: &Value) -> Handled {
        let cmd = match get(req, "cmd").and_then(|c| c.as_str()) {
            Some(c) => c.to_string(),
            None => return Handled::Now(Err(Failure::new(Code::BadMessage, "request has no string field `cmd`"))),
        };
        let greeted = self.sessions.get(identity).is_some_and(|s| s.greeted);
        if cmd != "hello" && !greeted {
            return Handled::Now(Err(Failure::new(Code::HandshakeRequired, format!("send hello (protocol {PROTOCOL_VERSION}) before `{cmd}`"))));
        }
        match cmd.as_str() {
            "hello" => Handled::Now(self.hello(identity, req)),
            "make" => Handled::Now(self.make(identity, req)),
            "close" => Handled::Now(self.close(identity, req)),
            "info" => Handled::Now(Ok(self.info(identity))),
            "stats" => Handled::Now(Ok(self.stats_reply())),
            "reset" => self.later(identity, req, Op::Reset),
            "step" => self.later(identity, req, Op::Step),
            "step_many" => self.step_many(identity, req),
            other => Handled::Now(Err(Failure::new(
                Code::UnknownCommand,
                format!("unknown command `{other}` (known: hello, make, reset, step, step_many, close, info, stats)"),
            ))),
        }
    }

    fn hello(&mut self, identity: &[u8], req: &Value) -> Result<Value, Failure> {
        let v = get(req, "protocol").and_then(|v| v.as_u64());
        if v != Some(PROTOCOL_VERSION) {
            return Err(Failure::new(
                Code::ProtocolMismatch,
                format!("client speaks protocol {}, this server speaks {PROTOCOL_VERSION}: upgrade the older side", v.map_or("(none)".into(), |v| v.to_string())),
            ));
        }
        if let Some(token) = &self.cfg.token {
            if get(req, "token").and_then(|t| t.as_str()) != Some(token.as_str()) {
                return Err(Failure::new(Code::Unauthorized, "missing or wrong access token"));
            }
        }
        if let Some(s) = self.sessions.get_mut(identity) {
            s.greeted = true;
        }
        let ids: Vec<Value> = ENV_IDS.iter().map(|(id, _)| Value::from(*id)).collect();
        let caps: Vec<Value> = ["gait", "cpg", "step_many", "autoreset", "f32_bin"].iter().map(|c| Value::from(*c)).collect();
        Ok(ok(vec![
            ("protocol", Value::from(PROTOCOL_VERSION)),
            ("server", Value::from(concat!("cpggym-server ", env!("CARGO_PKG_VERSION")))),
            ("capabilities", Value::Array(caps)),
            ("env_ids", Value::Array(ids)),
            ("max_message_bytes", Value::from(self.cfg.max_message_bytes)),
            ("auth", Value::from(if self.cfg.token.is_some() { "token" } else { "none" })),
            ("curve_available", Value::Boolean(self.curve)),
        ]))
    }

    fn make(&mut self, identity: &[u8], req: &Value) -> Result<Value, Failure> {
        let id = get(req, "env_id").and_then(|v| v.as_str()).ok_or_else(|| Failure::new(Code::BadMessage, "make needs a string `env_id`"))?;
        let mode = ENV_IDS.iter().find(|(i, _)| *i == id).map(|(_, m)| *m).ok_or_else(|| {
            let known: Vec<&str> = ENV_IDS.iter().map(|p| p.0).collect();
            Failure::new(Code::UnknownEnvId, format!("unknown env id `{id}` (known: {})", known.join(", ")))
        })?;
        let session = self.sessions.get(identity).ok_or_else(|| Failure::new(Code::Internal, "no session"))?;
        if session.envs.len() >= self.cfg.max_envs_per_client {
            return Err(Failure::new(Code::TooManyRequests, format!("at most {} envs per client: close some first", self.cfg.max_envs_per_client)));
        }
        let mut overrides = toml::Table::new();
        overrides.insert("mode".into(), toml::Value::String(mode.into()));
        match get(req, "kwargs") {
            None | Some(Value::Nil) => {}
            Some(Value::Map(m)) => {
                for (k, v) in m {
                    let k = k.as_str().ok_or_else(|| Failure::new(Code::BadKwargs, "kwarg names must be strings"))?;
                    if k == "mode" {
                        return Err(Failure::new(Code::BadKwargs, "kwarg `mode` is set by the env id"));
                    }
                    if v.is_nil() {
                        continue;
                    }
                    overrides.insert(k.to_string(), protocol::to_toml(v, k)?);
                }
            }
            Some(_) => return Err(Failure::new(Code::BadMessage, "`kwargs` must be a map")),
        }
        let cfg = EnvConfig::default().with_overrides(&overrides).map_err(|e| Failure::new(Code::BadKwargs, e.to_string()))?;
        let env = match &self.cfg.robot {
            None => Env::new(cfg).map_err(|e| Failure::new(Code::BadKwargs, e.to_string()))?,
            Some(dxl) => self.make_hardware(cfg, dxl.clone())?,
        };
        let handle = self.next_env;
        self.next_env += 1;
        let reply = describe(handle, id, &env);
        self.owners.insert(handle, identity.to_vec());
        if let Some(s) = self.sessions.get_mut(identity) {
            s.envs.insert(handle, Arc::new(Mutex::new(env)));
        }
        Ok(reply)
    }

    /// An env over the real robot, if no other env owns it.
    fn make_hardware(&self, cfg: EnvConfig, dxl: crate::dynamixel::DxlConfig) -> Result<Env, Failure> {
        use std::sync::atomic::Ordering;
        if self.robot_busy.swap(true, Ordering::SeqCst) {
            return Err(Failure::new(Code::RobotBusy, "robot busy: another env owns the real robot; close it (or wait for its session to be reclaimed)"));
        }
        let release = |e: Failure| {
            self.robot_busy.store(false, Ordering::SeqCst);
            e
        };
        let probe = Env::new(cfg.clone()).map_err(|e| release(Failure::new(Code::BadKwargs, e.to_string())))?;
        let model = Arc::new(probe.model().clone());
        let bus = crate::dynamixel::Bus::open(&dxl.port, dxl.bus.clone()).map_err(|e| release(Failure::new(Code::RobotError, e.to_string())))?;
        let mut robot = crate::dynamixel::DxlRobot::connect(bus, model.clone(), probe.controlled(), probe.neutral_pose(), dxl)
            .map_err(|e| release(Failure::new(Code::RobotError, e.to_string())))?;
        for w in &robot.startup().warnings {
            eprintln!("cpggym-server: warning: {w}");
        }
        robot.release_on_drop(self.robot_busy.clone());
        Env::with_hardware(cfg, model, Box::new(robot)).map_err(|e| Failure::new(Code::BadKwargs, e.to_string()))
    }

    fn close(&mut self, identity: &[u8], req: &Value) -> Result<Value, Failure> {
        let (h, _) = self.env_of(identity, req)?;
        if let Some(s) = self.sessions.get_mut(identity) {
            s.envs.remove(&h);
        }
        self.owners.remove(&h);
        Ok(ok(vec![("env", Value::from(h))]))
    }

    fn info(&self, identity: &[u8]) -> Value {
        let mine = self.sessions.get(identity).map_or(0, |s| s.envs.len());
        ok(vec![
            ("protocol", Value::from(PROTOCOL_VERSION)),
            ("server", Value::from(concat!("cpggym-server ", env!("CARGO_PKG_VERSION")))),
            ("endpoint", Value::from(self.endpoint())),
            ("sessions", Value::from(self.sessions.len() as u64)),
            ("envs", Value::from(self.owners.len() as u64)),
            ("my_envs", Value::from(mine as u64)),
            ("workers", Value::from(self.workers.len() as u64)),
            ("idle_timeout_s", Value::from(self.cfg.idle_timeout.as_secs_f64())),
        ])
    }

    fn stats_reply(&self) -> Value {
        let s = &self.stats;
        let up = s.uptime();
        ok(vec![
            ("uptime_s", Value::from(up)),
            ("requests", Value::from(s.requests)),
            ("errors", Value::from(s.errors)),
            ("steps", Value::from(s.steps)),
            ("sim_seconds", Value::from(s.sim_seconds)),
            // Seconds spent computing requests (steps, resets, episodes): with `steps`,
            // the server-side cost of a step, apart from transport.
            ("compute_seconds", Value::from(s.compute_seconds)),
            ("latency_us", map(vec![("p50", Value::from(s.percentile(0.5))), ("p90", Value::from(s.percentile(0.9))), ("p99", Value::from(s.percentile(0.99)))])),
            // Simulated seconds per second of worker compute, and per second of uptime.
            ("real_time_factor", Value::from(if s.compute_seconds > 0.0 { s.sim_seconds / s.compute_seconds } else { 0.0 })),
            ("real_time_factor_uptime", Value::from(if up > 0.0 { s.sim_seconds / up } else { 0.0 })),
        ])
    }

    fn later(&mut self, identity: &[u8], req: &Value, op: Op) -> Handled {
        let (h, env) = match self.env_of(identity, req) {
            Ok(x) => x,
            Err(f) => return Handled::Now(Err(f)),
        };
        match op {
            Op::Reset => {
                let seed = match get(req, "seed") {
                    None | Some(Value::Nil) => None,
                    Some(v) => match v.as_u64() {
                        Some(s) => Some(s),
                        None => return Handled::Now(Err(Failure::new(Code::BadMessage, "`seed` must be a non-negative integer or nil"))),
                    },
                };
                match get(req, "options") {
                    None | Some(Value::Nil) => {}
                    Some(Value::Map(m)) if m.is_empty() => {}
                    Some(Value::Map(m)) => {
                        let keys: Vec<String> = m.iter().map(|(k, _)| k.to_string()).collect();
                        return Handled::Now(Err(Failure::new(Code::BadMessage, format!("unknown reset options {}: none are defined", keys.join(", ")))));
                    }
                    Some(_) => return Handled::Now(Err(Failure::new(Code::BadMessage, "`options` must be a map or nil"))),
                }
                let hardware = lock(&env).is_hardware();
                let work: Box<dyn FnOnce() -> (Value, u64, f64) + Send> = Box::new(move || {
                    let mut env = lock(&env);
                    match env.reset(seed) {
                        Ok(obs) => (ok(vec![("env", Value::from(h)), ("obs", f32_bin(&obs))]), 0, 0.0),
                        Err(e) => (protocol::error(&env_failure(e)), 0, 0.0),
                    }
                });
                if hardware {
                    Handled::Later(work)
                } else {
                    Handled::Inline(work)
                }
            }
            Op::Step => {
                let (want, mode, hardware) = {
                    let e = lock(&env);
                    (e.action_space().len(), e.config().mode, e.is_hardware())
                };
                let action = match get(req, "action").ok_or_else(|| Failure::new(Code::BadMessage, "step needs `action`")).and_then(|a| decode_f32(a, get(req, "dtype"), want)) {
                    Ok(a) => a,
                    Err(f) => return Handled::Now(Err(f)),
                };
                let work: Box<dyn FnOnce() -> (Value, u64, f64) + Send> = Box::new(move || {
                    let mut env = lock(&env);
                    match env.step(&action) {
                        Ok(r) => {
                            let sim = sim_of(&env, &r);
                            (step_reply(h, &r, None), 1, sim)
                        }
                        Err(e) => (protocol::error(&env_failure(e)), 0, 0.0),
                    }
                });
                // A real robot's step waits on the bus and the clock: never on the I/O thread.
                match mode {
                    Mode::Cpg if !hardware => Handled::Inline(work),
                    _ => Handled::Later(work),
                }
            }
        }
    }

    fn step_many(&mut self, identity: &[u8], req: &Value) -> Handled {
        let handles = match get(req, "envs").and_then(|v| v.as_array()) {
            Some(a) => a.clone(),
            None => return Handled::Now(Err(Failure::new(Code::BadMessage, "step_many needs `envs`, a list of env handles"))),
        };
        let actions = match get(req, "actions").and_then(|v| v.as_array()) {
            Some(a) => a.clone(),
            None => return Handled::Now(Err(Failure::new(Code::BadMessage, "step_many needs `actions`, a list of float32 bins"))),
        };
        if handles.len() != actions.len() || handles.is_empty() {
            return Handled::Now(Err(Failure::new(Code::BadMessage, format!("{} envs but {} actions", handles.len(), actions.len()))));
        }
        let autoreset = get(req, "autoreset").and_then(|v| v.as_bool()).unwrap_or(false);
        let mut work = Vec::with_capacity(handles.len());
        let mut seen = std::collections::HashSet::new();
        for (hv, av) in handles.iter().zip(&actions) {
            let one = map(vec![("env", hv.clone())]);
            let (h, env) = match self.env_of(identity, &one) {
                Ok(x) => x,
                Err(f) => return Handled::Now(Err(f)),
            };
            if !seen.insert(h) {
                return Handled::Now(Err(Failure::new(Code::BadMessage, format!("env {h} appears twice in one step_many"))));
            }
            let want = lock(&env).action_space().len();
            match decode_f32(av, get(req, "dtype"), want) {
                Ok(a) => work.push((h, env, a)),
                Err(f) => return Handled::Now(Err(Failure::new(f.code, format!("env {h}: {}", f.message)))),
            }
        }
        Handled::Later(Box::new(move || {
            let results: Vec<(Value, u64, f64)> = work
                .into_par_iter()
                .map(|(h, env, action)| {
                    let mut env = lock(&env);
                    match env.step(&action) {
                        Ok(r) => {
                            let sim = sim_of(&env, &r);
                            let reset_obs = if autoreset && (r.terminated || r.truncated) { env.reset(None).ok() } else { None };
                            (step_reply(h, &r, reset_obs.as_deref()), 1, sim)
                        }
                        Err(e) => (protocol::error(&env_failure(e)), 0, 0.0),
                    }
                })
                .collect();
            let steps = results.iter().map(|r| r.1).sum();
            let sim = results.iter().map(|r| r.2).sum();
            (ok(vec![("results", Value::Array(results.into_iter().map(|r| r.0).collect()))]), steps, sim)
        }))
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.jobs = None;
        // Closing the job channel ends the workers; their sockets close before the context.
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

enum Op {
    Reset,
    Step,
}

enum Handled {
    Now(Result<Value, Failure>),
    /// Bounded work (a cpg-mode step or a reset: about a millisecond) run on the I/O
    /// thread itself: handing it to a worker cost more than the step (a cold cache on
    /// another core plus two thread wake-ups, measured in docs/benchmarks.md).
    Inline(Box<dyn FnOnce() -> (Value, u64, f64) + Send>),
    /// Unbounded work (a whole gait-mode episode, `step_many`) for the workers.
    Later(Box<dyn FnOnce() -> (Value, u64, f64) + Send>),
}

/// Locks an env; a worker that panicked mid-step poisons only that env's lock, which
/// we take over: the env's own state machine still refuses misuse.
fn lock(env: &SharedEnv) -> std::sync::MutexGuard<'_, Env> {
    env.lock().unwrap_or_else(|p| p.into_inner())
}

fn sim_of(env: &Env, r: &StepResult) -> f64 {
    match env.config().mode {
        Mode::Gait => r.info.time,
        Mode::Cpg => env.step_seconds(),
    }
}

fn env_failure(e: EnvError) -> Failure {
    let code = match &e {
        EnvError::NotReset => Code::StepBeforeReset,
        EnvError::EpisodeOver => Code::EpisodeOver,
        EnvError::BadAction(_) => Code::BadAction,
        EnvError::Config(_) => Code::BadKwargs,
        EnvError::Robot(crate::robot::RobotError::Hardware(_)) => Code::RobotError,
        EnvError::Robot(_) => Code::Internal,
    };
    Failure::new(code, e.to_string())
}

fn space(s: &crate::env::BoxSpace) -> Value {
    map(vec![
        ("shape", Value::Array(vec![Value::from(s.len() as u64)])),
        ("dtype", Value::from("float32")),
        ("low", f32_bin(&s.low)),
        ("high", f32_bin(&s.high)),
    ])
}

fn strings(v: Vec<String>) -> Value {
    Value::Array(v.into_iter().map(Value::from).collect())
}

fn describe(handle: u64, id: &str, env: &Env) -> Value {
    let cfg = env.config();
    ok(vec![
        ("env", Value::from(handle)),
        ("env_id", Value::from(id)),
        ("mode", Value::from(match cfg.mode {
            Mode::Gait => "gait",
            Mode::Cpg => "cpg",
        })),
        ("dt", Value::from(env.step_seconds())),
        ("observation_space", space(&env.observation_space())),
        ("action_space", space(&env.action_space())),
        ("joint_names", strings(env.joint_names())),
        ("action_names", strings(env.action_names())),
        ("observation_names", strings(env.observation_layout().names.clone())),
        ("config", Value::from(toml::to_string(cfg).unwrap_or_default())),
    ])
}

fn step_reply(h: u64, r: &StepResult, reset_obs: Option<&[f32]>) -> Value {
    // Named maps (not serde's default positional arrays), so clients see field names.
    let info = rmp_serde::to_vec_named(&r.info).ok().and_then(|b| rmpv::decode::read_value(&mut b.as_slice()).ok()).unwrap_or(Value::Nil);
    let mut fields = vec![
        ("env", Value::from(h)),
        ("obs", f32_bin(reset_obs.unwrap_or(&r.obs))),
        ("reward", Value::from(r.reward)),
        ("terminated", Value::Boolean(r.terminated)),
        ("truncated", Value::Boolean(r.truncated)),
        ("info", info),
    ];
    if reset_obs.is_some() {
        fields.push(("final_obs", f32_bin(&r.obs)));
    }
    ok(fields)
}

fn worker(rx: Receiver<Job>, push: zmq::Socket) {
    while let Ok(job) = rx.recv() {
        let t0 = Instant::now();
        // A panic in env code must not take the server down: it becomes an error reply.
        let (reply, steps, sim) = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(job.work)) {
            Ok(r) => r,
            Err(_) => (protocol::error(&Failure::new(Code::Internal, "the env panicked; it may need a reset")), 0, 0.0),
        };
        let compute = t0.elapsed().as_secs_f64();
        let is_error = get(&reply, "ok").and_then(|v| v.as_bool()) == Some(false);
        let mut st = Vec::with_capacity(25);
        st.extend_from_slice(&steps.to_le_bytes());
        st.extend_from_slice(&sim.to_le_bytes());
        st.extend_from_slice(&compute.to_le_bytes());
        st.push(is_error as u8);
        let payload = protocol::encode(&reply);
        let mut parts: Vec<&[u8]> = vec![&st, &job.identity];
        parts.extend(job.envelope.iter().map(|e| e.as_slice()));
        parts.push(&payload);
        let _ = push.send_multipart(parts, 0);
    }
}
