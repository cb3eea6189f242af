//! The server's settings and their defaults, and which endpoints need no credential.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// Server settings. Defaults are documented per field.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// ZeroMQ endpoint to bind. Default `tcp://127.0.0.1:5555`.
    pub bind: String,
    /// Shared access token checked in `hello`. Binding a non-loopback address needs it
    /// or `curve`. Default none.
    pub token: Option<String>,
    /// The server's CURVE key pair ([`super::curve`]): the socket is then a CURVE server,
    /// every link to it is encrypted, and only clients that hold its public key get
    /// through. That is a credential for binding off loopback on its own; a `token` is
    /// then checked as well. Default none (no encryption).
    pub curve: Option<super::curve::KeyPair>,
    /// With `curve`: the client public keys allowed in (checked by ZAP, see
    /// [`super::curve::Zap`]); any other client's handshake fails. Default none: every
    /// client that knows the server's public key gets in.
    pub curve_clients: Option<Vec<[u8; 32]>>,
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
    pub stop: Option<Arc<AtomicBool>>,
    /// Run the I/O thread (which steps cpg-mode envs inline) and libzmq's I/O thread on
    /// this CPU; workers keep every CPU the process may use. The embedding Python
    /// client pins its own thread to the same CPU (see [`super::affinity`]). Default none.
    pub pin_io: Option<usize>,
    /// Also serve one session, the embedding client's, over these inherited pipe
    /// descriptors (requests in, replies out), framed as in [`super::pipe`]: fewer thread
    /// hand-offs than ZeroMQ. The session ends when the client closes its end. Unix
    /// only. Default none.
    pub owner_pipe: Option<(i32, i32)>,
    /// Serve at most this many simulated seconds, all sessions together; a step asked
    /// for afterwards gets `budget_exhausted` (see [`super::budget`]). Default none.
    pub budget_sim_seconds: Option<f64>,
    /// Serve the live view of every env over HTTP (see [`crate::viewer::live`]); its
    /// token is this config's `token`. Default none.
    pub viewer: Option<crate::viewer::live::ViewerConfig>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: "tcp://127.0.0.1:5555".into(),
            token: None,
            curve: None,
            curve_clients: None,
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
            budget_sim_seconds: None,
            viewer: None,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_and_local_transports_count_as_local() {
        for ep in ["ipc:///tmp/x", "inproc://a", "tcp://127.0.0.1:5555", "tcp://localhost:1", "tcp://[::1]:9", "tcp://127.3.4.5:*"] {
            assert!(is_local_endpoint(ep), "{ep}");
        }
        for ep in ["tcp://0.0.0.0:5555", "tcp://10.0.0.1:1", "tcp://[::]:9", "udp://127.0.0.1:1", "tcp://example.org:80"] {
            assert!(!is_local_endpoint(ep), "{ep}");
        }
    }
}
