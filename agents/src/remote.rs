//! Evaluation through running `cpggym-server`s that survives losing any of them.
//!
//! The episodes of a generation are spread over the live servers. A server that drops
//! its connection, does not answer within the timeout, or answers with an error loses
//! its unfinished episodes to the others, which run them in a further round. An
//! episode's result depends only on its genome, reset seed and env config, never on the
//! server that ran it, so a generation with losses is bit for bit the generation
//! without. Between generations, lost servers that answer again and new ones listed in
//! the endpoints file join. Only when no server is left does evaluation fail, before
//! the generation is recorded: the run's checkpoint stays its last whole generation,
//! and `cpggym-ga resume` continues it once servers are back.

use crate::evaluate::WorldEvaluator;
use crate::ga::Evaluation;
use anyhow::{bail, Context, Result};
use cpggym_env::protocol::{
    Answer, Code, F32Bin, Failure, Field, Hello, HelloReply, Make, MakeReply, OpenMap, Request, Reset, ResetReply, StepMany, StepManyReply, GAIT_ENV_ID, PROTOCOL_VERSION,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The name this evaluator gives in `hello`, with the package version: one version for
/// the workspace, so the same number as the server's `server` name when both are of one
/// build.
const CLIENT_NAME: &str = concat!("cpggym-ga ", env!("CARGO_PKG_VERSION"));

/// How remote evaluation waits and where it finds servers (`[remote]` in a run config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RemoteConfig {
    /// Longest wait for one server's reply to a batch of episodes (s); a server slower
    /// than this is treated as lost and its episodes go to the others. Default 600.
    pub timeout_seconds: f64,
    /// Longest wait for a server's `hello` when it connects or rejoins (s). Default 5.
    pub connect_seconds: f64,
    /// A file of endpoints, one a line, read again before every generation: servers
    /// listed there join the run. A line may name its server's CURVE public key after
    /// the endpoint, `tcp://host:port curve=<40 Z85 characters>`, which then takes the
    /// place of `server_key` for that server; a field starting with `#` starts a comment
    /// (a bare `#` inside a key is Z85, not a comment). `cpggym.ray serve
    /// --endpoints-file` keeps one. Default none.
    pub endpoints_file: Option<PathBuf>,
    /// The servers' access token, sent in `hello`. Never written to a run's config (a
    /// secret has no place in a run folder): `cpggym-ga --ray` sets it from the cluster,
    /// else `$CPGGYM_TOKEN` is used when set. Default none.
    #[serde(skip)]
    pub token: Option<String>,
    /// The servers' CURVE public key: a `server.key` file (`cpggym-server keygen`) or its
    /// 40 Z85 characters. Every link is then encrypted, with a fresh client key pair per
    /// connection, and a server with another key gets nothing. Public, so kept in the
    /// run's config (a resumed run connects the same way). Default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub server_key: Option<String>,
    /// With `server_key`, for servers with an allow-list (`serve --curve-clients`): this
    /// client's own secret certificate (`NAME.key_secret` from `cpggym-server keygen
    /// DIR --name NAME`), used on every connection instead of a fresh key pair. The
    /// config keeps the path, never the key. Default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client_key: Option<PathBuf>,
}

impl Default for RemoteConfig {
    fn default() -> Self {
        Self { timeout_seconds: 600.0, connect_seconds: 5.0, endpoints_file: None, token: None, server_key: None, client_key: None }
    }
}

impl RemoteConfig {
    /// Checks the waits are positive and finite.
    pub fn validate(&self) -> Result<()> {
        for (key, v) in [("remote.timeout_seconds", self.timeout_seconds), ("remote.connect_seconds", self.connect_seconds)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{key} must be a positive number of seconds, got {v}");
            }
        }
        Ok(())
    }
}

/// A server refused to simulate more: its simulated-time budget
/// (`cpggym-server serve --budget-sim-seconds`) is spent. Not a failure of the run: it
/// ends at its last whole generation.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetSpent {
    /// The server that said so.
    pub endpoint: String,
    /// Its message.
    pub message: String,
}

impl std::fmt::Display for BudgetSpent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.endpoint, self.message)
    }
}

impl std::error::Error for BudgetSpent {}

/// Every server is lost: the generation could not be finished. The run stands at its
/// last whole generation.
#[derive(Debug, Clone, PartialEq)]
pub struct NoServerLeft {
    /// Why each server was lost or could not join, one line each.
    pub reasons: Vec<String>,
}

impl std::fmt::Display for NoServerLeft {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "no server left to evaluate on (the checkpoint keeps the last whole generation; start servers and `cpggym-ga resume` the run)")?;
        for r in &self.reasons {
            write!(f, "\n  {r}")?;
        }
        Ok(())
    }
}

impl std::error::Error for NoServerLeft {}

/// A server's error reply as an error: [`BudgetSpent`] for a spent budget, so that a
/// run can tell it from a failure.
fn refused(endpoint: &str, f: Failure) -> anyhow::Error {
    if f.code == Code::BudgetExhausted {
        return BudgetSpent { endpoint: endpoint.to_string(), message: f.message }.into();
    }
    anyhow::anyhow!("{endpoint} answered an error: {f}")
}

/// One connected server: a DEALER socket, a monitor that reports its connection
/// dropping, and the gait envs made on it.
struct Remote {
    endpoint: String,
    sock: zmq::Socket,
    monitor: zmq::Socket,
    envs: Vec<u64>,
}

impl Remote {
    /// Sends a request and returns the reply's body, decoded as `T`. A dropped
    /// connection, no answer within `timeout`, or an error reply is an error naming the
    /// endpoint.
    fn request<T: DeserializeOwned>(&self, req: &Request, timeout: Duration) -> Result<T> {
        let bytes = req.encode().with_context(|| format!("encoding `{}` for {}", req.name(), self.endpoint))?;
        self.sock.send(bytes, 0).with_context(|| format!("sending to {}", self.endpoint))?;
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                bail!("no answer from {} to `{}` within {:.0} s", self.endpoint, req.name(), timeout.as_secs_f64());
            }
            let mut items = [self.sock.as_poll_item(zmq::POLLIN), self.monitor.as_poll_item(zmq::POLLIN)];
            zmq::poll(&mut items, left.as_millis().clamp(1, i64::MAX as u128) as i64).with_context(|| format!("polling {}", self.endpoint))?;
            if items[0].is_readable() {
                let bytes = self.sock.recv_bytes(0).with_context(|| format!("receiving from {}", self.endpoint))?;
                return match Answer::<T>::decode(&bytes).with_context(|| format!("bad reply from {}", self.endpoint))? {
                    Answer::Ok(body) => Ok(body),
                    Answer::Err(f) => Err(refused(&self.endpoint, f)),
                };
            }
            if items[1].is_readable() {
                // A monitor message: the event (u16 id, u32 value), then the address.
                let event = self.monitor.recv_multipart(0).with_context(|| format!("reading the monitor of {}", self.endpoint))?;
                if event.first().is_some_and(|e| e.len() >= 2 && u16::from_le_bytes([e[0], e[1]]) == zmq::SocketEvent::DISCONNECTED.to_raw()) {
                    bail!("{} dropped the connection (server gone)", self.endpoint);
                }
            }
        }
    }
}

/// Episodes done by one server in a round, and the error that stopped it, if any.
type Round = (Vec<(usize, Evaluation)>, Option<anyhow::Error>);

/// Evaluates through one or more running `cpggym-server`s, spreading the episodes over
/// them; each server runs its share in parallel with `step_many`. See the module doc for
/// what happens when servers are lost.
pub struct Servers {
    ctx: zmq::Context,
    /// Every endpoint the run knows, in the order they became known.
    known: Vec<String>,
    /// Those of `known` given on the command line or in the config (not from the file).
    given: Vec<String>,
    /// Servers connected now.
    live: Vec<Remote>,
    /// Why the servers that are not live were lost or could not join.
    reasons: Vec<(String, String)>,
    hello: Request,
    make: Request,
    per_server: usize,
    len: usize,
    cfg: RemoteConfig,
    /// Monitors made so far: each needs an inproc address of its own.
    monitors: u64,
    /// The servers' CURVE public key, read once from `cfg.server_key`.
    server_key: Option<[u8; 32]>,
    /// Keys the endpoints file names for its servers (`curve=`), over `server_key`:
    /// servers of a cluster each make their own key pair.
    listed_keys: std::collections::HashMap<String, [u8; 32]>,
    /// This client's CURVE key pair, read once from `cfg.client_key`.
    client_key: Option<cpggym_env::server::curve::KeyPair>,
}

impl Servers {
    /// Connects to every endpoint (and those of `cfg.endpoints_file`) and makes
    /// `per_server` gait envs on each, configured by `preset` plus `overrides` (the same
    /// kwargs the Python client sends). Servers that do not answer are left out and
    /// tried again before every generation; none answering is an error.
    pub fn connect(endpoints: &[String], preset: &str, overrides: &toml::Table, per_server: usize, cfg: &RemoteConfig) -> Result<Self> {
        cfg.validate()?;
        let server_key = match &cfg.server_key {
            Some(k) => Some(cpggym_env::server::curve::server_key_arg(k).context("remote.server_key (--server-key)")?),
            None => None,
        };
        let client_key = match (&cfg.client_key, &server_key) {
            (Some(_), None) => bail!("remote.client_key (--client-key) needs remote.server_key (--server-key): it is the client's half of a CURVE link"),
            (Some(p), Some(_)) => Some(cpggym_env::server::curve::read_key_pair(p).context("remote.client_key (--client-key)")?),
            (None, _) => None,
        };
        // The preset first, then the overrides over it, as the Python client sends them.
        let mut preset_only = toml::Table::new();
        preset_only.insert("preset".into(), toml::Value::String(preset.into()));
        let mut kwargs = OpenMap::from_toml(&preset_only);
        kwargs.0.extend(OpenMap::from_toml(overrides).0);
        let token = cfg.token.clone().or_else(|| std::env::var("CPGGYM_TOKEN").ok().filter(|t| !t.is_empty()));
        let hello = Request::Hello(Hello { protocol: PROTOCOL_VERSION.into(), client: String::from(CLIENT_NAME).into(), token: token.map_or(Field::Absent, Field::Given) });
        let make = Request::Make(Make { env_id: GAIT_ENV_ID.to_string().into(), kwargs: kwargs.into() });
        let mut s = Self {
            ctx: zmq::Context::new(),
            known: Vec::new(),
            given: endpoints.to_vec(),
            live: Vec::new(),
            reasons: Vec::new(),
            hello,
            make,
            per_server: per_server.max(1),
            len: 0,
            cfg: cfg.clone(),
            monitors: 0,
            server_key,
            client_key,
            listed_keys: std::collections::HashMap::new(),
        };
        for ep in endpoints {
            s.learn(ep);
        }
        s.join()?;
        if s.live.is_empty() {
            return Err(s.no_server_left().into());
        }
        Ok(s)
    }

    /// Endpoints connected now.
    pub fn live_endpoints(&self) -> Vec<String> {
        self.live.iter().map(|r| r.endpoint.clone()).collect()
    }

    fn learn(&mut self, ep: &str) {
        if !self.known.iter().any(|k| k == ep) {
            self.known.push(ep.to_string());
        }
    }

    fn no_server_left(&self) -> NoServerLeft {
        NoServerLeft { reasons: self.reasons.iter().map(|(ep, why)| format!("{ep}: {why}")).collect() }
    }

    /// Reads the endpoints file (if any) and connects every known server that is not
    /// live. A server that fails to join is noted, not an error.
    fn join(&mut self) -> Result<()> {
        if let Some(path) = self.cfg.endpoints_file.clone() {
            let listed = read_endpoints(&path)?;
            // A server the file no longer lists (a restarted Ray actor's old port) is not
            // waited for again at every generation; one still connected stays.
            let live: Vec<String> = self.live_endpoints();
            self.known.retain(|k| self.given.contains(k) || listed.iter().any(|l| &l.endpoint == k) || live.contains(k));
            // The file's word on keys is its latest: a server started again on the same
            // port has a new key pair, and is joined with it.
            self.listed_keys.clear();
            for l in listed {
                if let Some(k) = l.server_key {
                    self.listed_keys.insert(l.endpoint.clone(), k);
                }
                self.learn(&l.endpoint);
            }
        }
        let first = self.len == 0 && self.live.is_empty();
        let waiting: Vec<String> = self.known.iter().filter(|k| !self.live.iter().any(|r| &r.endpoint == *k)).cloned().collect();
        for ep in waiting {
            match self.open(&ep) {
                Ok(r) => {
                    if !first {
                        eprintln!("cpggym-ga: {ep} joined");
                    }
                    self.reasons.retain(|(e, _)| e != &ep);
                    self.live.push(r);
                }
                Err(e) => {
                    self.reasons.retain(|(k, _)| k != &ep);
                    self.reasons.push((ep, format!("{e:#}")));
                }
            }
        }
        Ok(())
    }

    /// Connects one server: hello, then its envs. Their action space must be the one the
    /// other servers have.
    fn open(&mut self, ep: &str) -> Result<Remote> {
        let sock = self.ctx.socket(zmq::DEALER)?;
        sock.set_linger(0)?;
        // ZMTP heartbeats: a peer whose host vanishes (no FIN, no RST) is dropped, and
        // the monitor says so, within seconds instead of at the reply timeout.
        sock.set_heartbeat_ivl(1000)?;
        sock.set_heartbeat_timeout(5000)?;
        let server_key = self.listed_keys.get(ep).or(self.server_key.as_ref()).copied();
        if let Some(server) = &server_key {
            // The client's own key pair for an allow-list; else a fresh one for each
            // connection, which links nothing across runs.
            let (public, secret) = match &self.client_key {
                Some(k) => (k.public, k.secret),
                None => {
                    let mine = zmq::CurveKeyPair::new().context("generating a CURVE client key pair")?;
                    (mine.public_key, mine.secret_key)
                }
            };
            sock.set_curve_serverkey(server).context("ZMQ_CURVE_SERVERKEY")?;
            sock.set_curve_publickey(&public).context("ZMQ_CURVE_PUBLICKEY")?;
            sock.set_curve_secretkey(&secret).context("ZMQ_CURVE_SECRETKEY")?;
        }
        let addr = format!("inproc://cpggym-ga-monitor-{}", self.monitors);
        self.monitors += 1;
        sock.monitor(&addr, zmq::SocketEvent::DISCONNECTED as i32).context("monitoring the socket")?;
        let monitor = self.ctx.socket(zmq::PAIR)?;
        monitor.connect(&addr).context("connecting the socket monitor")?;
        sock.connect(ep).with_context(|| format!("connecting {ep}"))?;
        let mut r = Remote { endpoint: ep.to_string(), sock, monitor, envs: Vec::new() };
        let connect = Duration::from_secs_f64(self.cfg.connect_seconds);
        let greeting: HelloReply = match r.request(&self.hello, connect) {
            // A CURVE server whose key is not the one given drops the handshake: all the
            // client sees is silence.
            Err(e) if server_key.is_some() => return Err(e.context("no CURVE session (is --server-key, or the endpoints file's curve= key, this server's public key, does it serve with --curve-keys, and, with --curve-clients, is --client-key on its list?)")),
            other => other?,
        };
        // A server of another protocol refuses hello itself; one that answered anyway
        // (accepting older clients) would still speak other messages.
        if greeting.protocol != PROTOCOL_VERSION {
            bail!("{ep} ({}) answered hello with protocol {}, this evaluator ({CLIENT_NAME}) speaks protocol {PROTOCOL_VERSION}: upgrade the older side", greeting.server, greeting.protocol);
        }
        for _ in 0..self.per_server {
            let spec: MakeReply = r.request(&self.make, connect.max(Duration::from_secs(30)))?;
            let len = spec.action_space.shape.first().copied().unwrap_or(0) as usize;
            if self.len != 0 && len != self.len {
                bail!("{ep} makes envs with {len} actions where the other servers have {}: a different server or config", self.len);
            }
            self.len = len;
            r.envs.push(spec.env);
        }
        Ok(r)
    }
}

/// One line of an endpoints file: a server, and its CURVE public key if the line names
/// one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Listed {
    /// Where the server listens (`tcp://host:port`, `ipc://path`).
    pub endpoint: String,
    /// Its `curve=` key: the link to it is then CURVE with this server key.
    pub server_key: Option<[u8; 32]>,
}

/// The servers of an endpoints file. A file that does not exist yet lists none.
pub fn read_endpoints(path: &Path) -> Result<Vec<Listed>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading the endpoints file {}", path.display())),
    };
    parse_endpoints(&text).with_context(|| format!("the endpoints file {}", path.display()))
}

/// The servers of an endpoints file's text: per line an endpoint, then optionally
/// `curve=KEY` (40 Z85 characters). A comment starts at a field that starts with `#`,
/// not at any `#`, since `#` is one of Z85's characters. A line that is not of this
/// shape is an error naming it: a key mistyped must not turn into a plain-text link or
/// a server left out without a word.
pub fn parse_endpoints(text: &str) -> Result<Vec<Listed>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().take_while(|f| !f.starts_with('#')).collect();
        let Some((endpoint, rest)) = fields.split_first() else { continue };
        let at = || format!("line {}: {:?}", n + 1, line.trim());
        if !endpoint.contains("://") {
            bail!("{}: {endpoint:?} is not an endpoint (TRANSPORT://ADDRESS, such as tcp://host:port)", at());
        }
        let mut server_key = None;
        for field in rest {
            match field.split_once('=') {
                Some(("curve", key)) if server_key.is_none() => {
                    server_key = Some(cpggym_env::server::curve::parse_z85(key).with_context(|| format!("{}: its curve= key", at()))?);
                }
                Some(("curve", _)) => bail!("{}: two curve= keys", at()),
                _ => bail!("{}: {field:?} is not `curve=KEY` (an endpoint line is `ENDPOINT [curve=KEY]`, a comment starts with #)", at()),
            }
        }
        out.push(Listed { endpoint: endpoint.to_string(), server_key });
    }
    Ok(out)
}

/// Runs `mine` (episode indices) on one server, a batch of its env count at a time.
fn run_share(r: &mut Remote, mine: &[usize], genomes: &[Vec<f64>], seeds: &[u64], timeout: Duration) -> Round {
    let w = seeds.len();
    let mut got = Vec::new();
    for chunk in mine.chunks(r.envs.len().max(1)) {
        let envs = &r.envs[..chunk.len()];
        let batch = || -> Result<Vec<(usize, Evaluation)>> {
            for (&e, &j) in envs.iter().zip(chunk) {
                let reset = Request::Reset(Reset { env: e.into(), seed: seeds[j % w].into(), options: Field::Absent });
                r.request::<ResetReply>(&reset, timeout)?;
            }
            let step = Request::StepMany(StepMany {
                envs: envs.iter().map(|&e| e.into()).collect::<Vec<_>>().into(),
                actions: chunk.iter().map(|&j| F32Bin::from_f64s(&genomes[j / w]).into()).collect::<Vec<_>>().into(),
                dtype: String::from("float32").into(),
                autoreset: Field::Absent,
            });
            let reply: StepManyReply = r.request(&step, timeout)?;
            if reply.results.len() != chunk.len() {
                bail!("{} answered {} results for {} episodes", r.endpoint, reply.results.len(), chunk.len());
            }
            chunk
                .iter()
                .zip(reply.results)
                .map(|(&i, one)| {
                    let one = one.into_result().map_err(|f| refused(&r.endpoint, f))?;
                    Ok((i, Evaluation { fitness: one.reward, sim_seconds: one.info.time }))
                })
                .collect()
        };
        match batch() {
            Ok(done) => got.extend(done),
            Err(e) => return (got, Some(e)),
        }
    }
    (got, None)
}

impl WorldEvaluator for Servers {
    fn evaluate_worlds(&mut self, genomes: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<Evaluation>> {
        self.join()?;
        // Episode j is genome j / W from seed j mod W: each env is reset with its own
        // episode's seed before the batch.
        let w = seeds.len();
        let episodes = genomes.len() * w;
        let mut out: Vec<Option<Evaluation>> = vec![None; episodes];
        let timeout = Duration::from_secs_f64(self.cfg.timeout_seconds);
        let mut pending: Vec<usize> = (0..episodes).collect();
        while !pending.is_empty() {
            if self.live.is_empty() {
                return Err(self.no_server_left().into());
            }
            // Server k takes pending episodes k, k + S, k + 2S, …; all servers work at once.
            let s = self.live.len();
            let rounds: Vec<Round> = std::thread::scope(|scope| {
                let handles: Vec<_> = self
                    .live
                    .iter_mut()
                    .enumerate()
                    .map(|(k, r)| {
                        let mine: Vec<usize> = pending.iter().skip(k).step_by(s).copied().collect();
                        // A socket is Send, not Sync: each thread holds its server mutably.
                        let r: &mut Remote = r;
                        scope.spawn(move || run_share(r, &mine, genomes, seeds, timeout))
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap_or_else(|_| (Vec::new(), Some(anyhow::anyhow!("evaluation thread panicked"))))).collect()
            });
            let mut lost = Vec::new();
            let mut budget = None;
            for (k, (done, err)) in rounds.into_iter().enumerate() {
                for (i, e) in done {
                    out[i] = Some(e);
                }
                if let Some(e) = err {
                    if e.downcast_ref::<BudgetSpent>().is_some() {
                        budget = Some(e);
                    } else {
                        lost.push((k, e));
                    }
                }
            }
            if let Some(e) = budget {
                return Err(e);
            }
            pending.retain(|&j| out[j].is_none());
            // Highest index first, so the others keep theirs while removing.
            for (k, e) in lost.into_iter().rev() {
                let r = self.live.remove(k);
                eprintln!("cpggym-ga: lost {}: {e:#}; its episodes go to the other servers ({} left)", r.endpoint, self.live.len());
                self.reasons.retain(|(ep, _)| ep != &r.endpoint);
                self.reasons.push((r.endpoint.clone(), format!("{e:#}")));
            }
        }
        out.into_iter().enumerate().map(|(j, e)| e.with_context(|| format!("genome {} (world {}) was not evaluated", j / w, j % w))).collect()
    }

    fn genome_len(&self) -> usize {
        self.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cpggym_env::protocol::Auth;

    /// A server that answers hello with another protocol version is refused, both
    /// versions and the server named.
    #[test]
    fn a_hello_reply_of_another_protocol_is_refused_naming_both() {
        let ctx = zmq::Context::new();
        let router = ctx.socket(zmq::ROUTER).unwrap();
        router.set_linger(0).unwrap();
        router.bind("tcp://127.0.0.1:*").unwrap();
        let endpoint = router.get_last_endpoint().unwrap().unwrap();
        let fake = std::thread::spawn(move || {
            let frames = router.recv_multipart(0).unwrap();
            let hello = Request::decode(&frames[1]).unwrap();
            let Request::Hello(h) = hello else { panic!("first request not hello: {hello:?}") };
            assert_eq!(h.client.given().map(String::as_str), Some(CLIENT_NAME));
            let reply = HelloReply { protocol: PROTOCOL_VERSION + 1, server: "cpggym-server 9.0.0".into(), capabilities: vec![], env_ids: vec![], max_message_bytes: 1 << 20, auth: Auth::None, curve_available: false, curve: false, viewer: None };
            router.send_multipart([frames[0].clone(), Answer::Ok(reply).encode().unwrap()], 0).unwrap();
        });
        let e = match Servers::connect(std::slice::from_ref(&endpoint), "bioloid8-arm", &toml::Table::new(), 1, &RemoteConfig::default()) {
            Ok(_) => panic!("a server of another protocol was accepted"),
            Err(e) => e,
        };
        fake.join().unwrap();
        let msg = format!("{e:#}");
        let theirs = format!("with protocol {}", PROTOCOL_VERSION + 1);
        let ours = format!("speaks protocol {PROTOCOL_VERSION}");
        assert!(msg.contains(&endpoint) && msg.contains("cpggym-server 9.0.0") && msg.contains(&theirs) && msg.contains(&ours), "{msg}");
    }

    #[test]
    fn an_endpoints_file_lists_one_a_line_with_comments_and_may_not_exist_yet() {
        let dir = std::env::temp_dir().join(format!("cpggym-endpoints-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("endpoints");
        assert_eq!(read_endpoints(&path).unwrap(), Vec::<Listed>::new());
        std::fs::write(&path, "# servers\ntcp://127.0.0.1:5555\n\n  ipc:///tmp/a.sock  # second\n").unwrap();
        let eps: Vec<String> = read_endpoints(&path).unwrap().into_iter().map(|l| l.endpoint).collect();
        assert_eq!(eps, ["tcp://127.0.0.1:5555", "ipc:///tmp/a.sock"]);
        std::fs::write(&path, "tcp://127.0.0.1:1 curve=short\n").unwrap();
        let e = format!("{:#}", read_endpoints(&path).unwrap_err());
        assert!(e.contains(path.to_str().unwrap()) && e.contains("line 1") && e.contains("40 Z85"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn endpoint_lines_may_carry_each_servers_curve_key() {
        use cpggym_env::server::curve::{z85, KeyPair};
        // Keys with a # in them (one of Z85's characters), which must not start a comment.
        let keys: Vec<KeyPair> = std::iter::repeat_with(|| KeyPair::generate().unwrap()).filter(|k| k.public_z85().contains('#')).take(1).chain([KeyPair::generate().unwrap()]).collect();
        let (a, b) = (z85(&keys[0].public), z85(&keys[1].public));
        let text = format!("# kept by cpggym.ray\ntcp://10.0.0.1:5000 curve={a}\ntcp://10.0.0.2:5001\n\ttcp://10.0.0.3:5002   curve={b}  # third\n");
        let got = parse_endpoints(&text).unwrap();
        assert_eq!(
            got,
            [
                Listed { endpoint: "tcp://10.0.0.1:5000".into(), server_key: Some(keys[0].public) },
                Listed { endpoint: "tcp://10.0.0.2:5001".into(), server_key: None },
                Listed { endpoint: "tcp://10.0.0.3:5002".into(), server_key: Some(keys[1].public) },
            ]
        );
        // Each bad line is an error naming its number and its text.
        for (bad, why) in [
            (format!("tcp://h:1\ntcp://h:2 curve={}\n", &a[..39]), "40 Z85"),
            (format!("tcp://h:1\ntcp://h:2 curve={}~\n", &a[..39]), "Z85 character"),
            ("tcp://h:1\ntcp://h:2 key=abc\n".to_string(), "is not `curve=KEY`"),
            ("tcp://h:1\ntcp://h:2 extra\n".to_string(), "is not `curve=KEY`"),
            (format!("tcp://h:1\ntcp://h:2 curve={a} curve={b}\n"), "two curve= keys"),
            (format!("tcp://h:1\ncurve={a}\n"), "is not an endpoint"),
        ] {
            let e = format!("{:#}", parse_endpoints(&bad).unwrap_err());
            let line = bad.lines().nth(1).unwrap_or_default();
            assert!(e.contains("line 2") && e.contains(line) && e.contains(why), "{bad:?}: {e}");
        }
    }

    #[test]
    fn the_token_is_never_written_with_the_config() {
        let cfg = RemoteConfig { token: Some("s3cret".into()), ..RemoteConfig::default() };
        let text = toml::to_string(&cfg).unwrap();
        assert!(!text.contains("s3cret") && !text.contains("token"), "{text}");
        let back: RemoteConfig = toml::from_str(&text).unwrap();
        assert_eq!(back.token, None);
    }

    #[test]
    fn waits_must_be_positive() {
        assert!(RemoteConfig::default().validate().is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = RemoteConfig { timeout_seconds: bad, ..RemoteConfig::default() }.validate().unwrap_err();
            assert!(e.to_string().contains("remote.timeout_seconds"), "{e}");
        }
    }

    #[test]
    fn no_server_answering_is_an_error_naming_each_endpoint() {
        let cfg = RemoteConfig { connect_seconds: 0.3, ..RemoteConfig::default() };
        let eps = ["ipc:///nonexistent/cpggym-a.sock".to_string(), "tcp://127.0.0.1:9".to_string()];
        let e = match Servers::connect(&eps, "bioloid8-arm", &toml::Table::new(), 1, &cfg) {
            Ok(_) => panic!("connected to no server"),
            Err(e) => e,
        };
        assert!(e.downcast_ref::<NoServerLeft>().is_some(), "{e:#}");
        let text = format!("{e:#}");
        for ep in &eps {
            assert!(text.contains(ep.as_str()), "{text}");
        }
        assert!(text.contains("resume"), "{text}");
    }

    /// A real server with CURVE on loopback, stopped when the test ends.
    struct CurveServer {
        endpoint: String,
        stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
        thread: Option<std::thread::JoinHandle<()>>,
    }

    impl CurveServer {
        fn start(keys: cpggym_env::server::curve::KeyPair) -> Self {
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let cfg = cpggym_env::server::ServerConfig { bind: "tcp://127.0.0.1:*".into(), curve: Some(keys), workers: 1, stop: Some(stop.clone()), ..Default::default() };
            let mut server = cpggym_env::server::Server::bind(cfg).unwrap();
            let endpoint = server.endpoint();
            let thread = std::thread::spawn(move || server.run().unwrap());
            Self { endpoint, stop, thread: Some(thread) }
        }
    }

    impl Drop for CurveServer {
        fn drop(&mut self) {
            self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    #[test]
    fn over_curve_the_right_server_key_connects_and_a_wrong_one_gets_a_bounded_error() {
        use cpggym_env::server::curve::{z85, KeyPair};
        let keys = KeyPair::generate().unwrap();
        let server = CurveServer::start(keys.clone());
        let eps = [server.endpoint.clone()];
        let mut overrides = toml::Table::new();
        overrides.insert("episode_seconds".into(), toml::Value::Float(0.5));
        let wrong = RemoteConfig { connect_seconds: 1.0, server_key: Some(KeyPair::generate().unwrap().public_z85()), ..RemoteConfig::default() };
        let t = Instant::now();
        let e = match Servers::connect(&eps, "bioloid8-arm", &overrides, 1, &wrong) {
            Ok(_) => panic!("a wrong server key got through"),
            Err(e) => format!("{e:#}"),
        };
        assert!(t.elapsed() < Duration::from_secs(10), "the refusal took {:?}", t.elapsed());
        assert!(e.contains("no CURVE session") && e.contains(&server.endpoint), "{e}");
        // Without a key (plain ZMTP) the CURVE server is silent too.
        let plain = RemoteConfig { connect_seconds: 1.0, ..RemoteConfig::default() };
        assert!(Servers::connect(&eps, "bioloid8-arm", &overrides, 1, &plain).is_err(), "a client without CURVE got through");
        // The server serves the right key after both: a generation's worth of episodes.
        let right = RemoteConfig { connect_seconds: 5.0, server_key: Some(z85(&keys.public)), ..RemoteConfig::default() };
        let mut s = Servers::connect(&eps, "bioloid8-arm", &overrides, 2, &right).unwrap();
        let n = s.genome_len();
        let genomes = vec![vec![0.5; n], vec![0.25; n]];
        let got = s.evaluate_worlds(&genomes, &[7]).unwrap();
        assert_eq!(got.len(), 2);
        assert!(got.iter().all(|e| e.fitness.is_finite()), "{got:?}");
        // The key from the endpoints file's line (as a Ray cluster's servers list theirs),
        // with no --server-key: the same episodes, the same results.
        let dir = std::env::temp_dir().join(format!("cpggym-curve-endpoints-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("endpoints.txt");
        std::fs::write(&file, format!("{} curve={}\n", server.endpoint, z85(&keys.public))).unwrap();
        let listed = RemoteConfig { connect_seconds: 5.0, endpoints_file: Some(file.clone()), ..RemoteConfig::default() };
        let mut s = Servers::connect(&[], "bioloid8-arm", &overrides, 2, &listed).unwrap();
        assert_eq!(s.evaluate_worlds(&genomes, &[7]).unwrap(), got);
        // A wrong key on the line gets nothing through, and says which key to check.
        std::fs::write(&file, format!("{} curve={}\n", server.endpoint, KeyPair::generate().unwrap().public_z85())).unwrap();
        let wrong_line = RemoteConfig { connect_seconds: 1.0, ..listed };
        let e = match Servers::connect(&[], "bioloid8-arm", &overrides, 1, &wrong_line) {
            Ok(_) => panic!("a wrong curve= key got through"),
            Err(e) => format!("{e:#}"),
        };
        assert!(e.contains("no CURVE session") && e.contains("curve= key"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
