//! Fitness evaluation of genomes: in this process on all cores, or through servers.

use crate::ga::Evaluation;
use anyhow::{bail, Context, Result};
use cpggym_env::robot::RobotModel;
use cpggym_env::{Env, EnvConfig, Mode};
use rayon::prelude::*;
use rmpv::Value;
use std::sync::Arc;

/// Where genomes are evaluated.
pub trait Evaluator {
    /// Fitness of each genome, in order. The same genome always gets the same bits.
    fn evaluate(&mut self, genomes: &[Vec<f64>]) -> Result<Vec<Evaluation>>;
    /// Genome length.
    fn genome_len(&self) -> usize;
}

/// Genes go over the wire as float32; in-process evaluation rounds the same way so that
/// both paths see identical genomes.
fn to_f32(g: &[f64]) -> Vec<f32> {
    g.iter().map(|&x| x as f32).collect()
}

/// Evaluates in this process, one world per evaluation, in parallel (rayon).
pub struct InProcess {
    cfg: EnvConfig,
    model: Arc<RobotModel>,
    eval_seed: u64,
    len: usize,
    pool: rayon::ThreadPool,
}

impl InProcess {
    /// An evaluator for gait-mode `cfg`; `threads = 0` uses every core.
    pub fn new(mut cfg: EnvConfig, eval_seed: u64, threads: usize) -> Result<Self> {
        cfg.mode = Mode::Gait;
        let model = Arc::new(RobotModel::bioloid()?);
        let env = Env::with_model(cfg.clone(), model.clone())?;
        let len = env.action_space().len();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
        Ok(Self { cfg, model, eval_seed, len, pool })
    }

    /// Evaluates one genome and returns the full step result (for replays and reports).
    pub fn evaluate_one(&self, genome: &[f64]) -> Result<cpggym_env::StepResult> {
        let mut env = Env::with_model(self.cfg.clone(), self.model.clone())?;
        env.reset(Some(self.eval_seed))?;
        Ok(env.step(&to_f32(genome))?)
    }

    /// Evaluates `genomes` in parallel and returns each full step result, in order.
    pub fn evaluate_full(&self, genomes: &[Vec<f64>]) -> Result<Vec<cpggym_env::StepResult>> {
        self.pool.install(|| genomes.par_iter().map(|g| self.evaluate_one(g)).collect())
    }
}

impl Evaluator for InProcess {
    fn evaluate(&mut self, genomes: &[Vec<f64>]) -> Result<Vec<Evaluation>> {
        self.pool.install(|| {
            genomes
                .par_iter()
                .map(|g| {
                    let r = self.evaluate_one(g)?;
                    Ok(Evaluation { fitness: r.reward, sim_seconds: r.info.time })
                })
                .collect()
        })
    }

    fn genome_len(&self) -> usize {
        self.len
    }
}

/// A minimal protocol client for one server (docs/protocol.md).
struct Remote {
    endpoint: String,
    sock: zmq::Socket,
    envs: Vec<u64>,
}

fn pack(v: &Value) -> Vec<u8> {
    let mut b = Vec::new();
    let _ = rmpv::encode::write_value(&mut b, v);
    b
}

fn field<'a>(v: &'a Value, k: &str) -> Option<&'a Value> {
    v.as_map()?.iter().find(|(key, _)| key.as_str() == Some(k)).map(|(_, x)| x)
}

fn m(entries: Vec<(&str, Value)>) -> Value {
    Value::Map(entries.into_iter().map(|(k, v)| (Value::from(k), v)).collect())
}

impl Remote {
    fn request(&self, v: Value, timeout_ms: i64) -> Result<Value> {
        self.sock.send(pack(&v), 0).with_context(|| format!("sending to {}", self.endpoint))?;
        if self.sock.poll(zmq::POLLIN, timeout_ms).with_context(|| format!("polling {}", self.endpoint))? == 0 {
            bail!("no answer from {} within {} s", self.endpoint, timeout_ms / 1000);
        }
        let bytes = self.sock.recv_bytes(0)?;
        let reply = rmpv::decode::read_value(&mut bytes.as_slice()).with_context(|| format!("bad reply from {}", self.endpoint))?;
        if field(&reply, "ok").and_then(|x| x.as_bool()) != Some(true) {
            bail!("{} answered an error: {}", self.endpoint, field(&reply, "error").map(|e| e.to_string()).unwrap_or_default());
        }
        Ok(reply)
    }
}

/// Evaluates through one or more running `cpggym-server`s, spreading the genomes over
/// them; each server runs its share in parallel with `step_many`.
pub struct Servers {
    remotes: Vec<Remote>,
    eval_seed: u64,
    len: usize,
    timeout_ms: i64,
}

impl Servers {
    /// Connects to every endpoint and makes `per_server` gait envs on each, configured by
    /// `preset` plus `overrides` (the same kwargs the Python client sends).
    pub fn connect(endpoints: &[String], preset: &str, overrides: &toml::Table, eval_seed: u64, per_server: usize) -> Result<Self> {
        let ctx = zmq::Context::new();
        let mut remotes = Vec::new();
        let mut len = 0;
        let mut kwargs = vec![(Value::from("preset"), Value::from(preset))];
        for (k, v) in overrides {
            kwargs.push((Value::from(k.as_str()), toml_to_mp(v)));
        }
        for ep in endpoints {
            let sock = ctx.socket(zmq::DEALER)?;
            sock.set_linger(0)?;
            sock.connect(ep).with_context(|| format!("connecting {ep}"))?;
            let mut r = Remote { endpoint: ep.clone(), sock, envs: Vec::new() };
            r.request(m(vec![("cmd", Value::from("hello")), ("protocol", Value::from(1u64)), ("client", Value::from("cpggym-ga"))]), 10_000)?;
            for _ in 0..per_server.max(1) {
                let spec = r.request(
                    m(vec![("cmd", Value::from("make")), ("env_id", Value::from("cpggym/BioloidGait-v0")), ("kwargs", Value::Map(kwargs.clone()))]),
                    30_000,
                )?;
                r.envs.push(field(&spec, "env").and_then(|x| x.as_u64()).context("make reply without env")?);
                len = field(&spec, "action_space").and_then(|s| field(s, "shape")).and_then(|s| s.as_array()).and_then(|a| a.first()).and_then(|x| x.as_u64()).unwrap_or(0) as usize;
            }
            remotes.push(r);
        }
        Ok(Self { remotes, eval_seed, len, timeout_ms: 3_600_000 })
    }
}

fn toml_to_mp(v: &toml::Value) -> Value {
    match v {
        toml::Value::String(s) => Value::from(s.as_str()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(f) => Value::from(*f),
        toml::Value::Boolean(b) => Value::Boolean(*b),
        toml::Value::Array(a) => Value::Array(a.iter().map(toml_to_mp).collect()),
        toml::Value::Table(t) => Value::Map(t.iter().map(|(k, v)| (Value::from(k.as_str()), toml_to_mp(v))).collect()),
        toml::Value::Datetime(d) => Value::from(d.to_string()),
    }
}

fn f32_bin(g: &[f64]) -> Value {
    Value::Binary(g.iter().flat_map(|&x| (x as f32).to_le_bytes()).collect())
}

impl Evaluator for Servers {
    fn evaluate(&mut self, genomes: &[Vec<f64>]) -> Result<Vec<Evaluation>> {
        let mut out: Vec<Option<Evaluation>> = vec![None; genomes.len()];
        let seed = self.eval_seed;
        let timeout = self.timeout_ms;
        // Server k takes genomes k, k + S, k + 2S, …; all servers work at once.
        let s = self.remotes.len();
        let results: Vec<Result<Vec<(usize, Evaluation)>>> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .remotes
                .iter_mut()
                .enumerate()
                .map(|(k, r)| {
                    let mine: Vec<usize> = (k..genomes.len()).step_by(s).collect();
                    let r: &mut Remote = r;
                    scope.spawn(move || -> Result<Vec<(usize, Evaluation)>> {
                        let mut got = Vec::new();
                        for chunk in mine.chunks(r.envs.len()) {
                            let envs = &r.envs[..chunk.len()];
                            for &e in envs {
                                r.request(m(vec![("cmd", Value::from("reset")), ("env", Value::from(e)), ("seed", Value::from(seed))]), 30_000)?;
                            }
                            let reply = r.request(
                                m(vec![
                                    ("cmd", Value::from("step_many")),
                                    ("envs", Value::Array(envs.iter().map(|&e| Value::from(e)).collect())),
                                    ("actions", Value::Array(chunk.iter().map(|&i| f32_bin(&genomes[i])).collect())),
                                    ("dtype", Value::from("float32")),
                                ]),
                                timeout,
                            )?;
                            let res = field(&reply, "results").and_then(|x| x.as_array()).context("step_many reply without results")?;
                            for (&i, one) in chunk.iter().zip(res) {
                                let fitness = field(one, "reward").and_then(|x| x.as_f64()).context("result without reward")?;
                                let sim = field(one, "info").and_then(|x| field(x, "time")).and_then(|x| x.as_f64()).unwrap_or(0.0);
                                got.push((i, Evaluation { fitness, sim_seconds: sim }));
                            }
                        }
                        Ok(got)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("evaluation thread panicked")))).collect()
        });
        for r in results {
            for (i, e) in r? {
                out[i] = Some(e);
            }
        }
        out.into_iter().enumerate().map(|(i, e)| e.with_context(|| format!("genome {i} was not evaluated"))).collect()
    }

    fn genome_len(&self) -> usize {
        self.len
    }
}
