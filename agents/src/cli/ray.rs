//! `--ray ADDR`: the servers of a `python -m cpggym.ray serve` on a Ray cluster.
//!
//! Ray's client is Python, so the endpoints come from `python -m cpggym.ray endpoints
//! --watch`, run beside the GA for as long as it runs: it keeps an endpoints file
//! current (a server whose actor Ray restarts comes back on a new port), which remote
//! evaluation reads before every generation, and hands over the servers' token once.

use anyhow::{bail, Context, Result};
use cpggym_agents::remote::RemoteConfig;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The running `cpggym.ray endpoints --watch`; stopped when dropped.
pub struct Follower {
    child: Child,
    token_dir: PathBuf,
}

impl Drop for Follower {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.token_dir);
    }
}

/// Starts following the servers of the cluster at `address` into `endpoints_file`, waits
/// (up to `wait`) for the first list, and sets `remote` to read that file with the
/// servers' token. The returned follower must live as long as the run.
pub fn follow(address: &str, endpoints_file: &Path, remote: &mut RemoteConfig, wait: Duration) -> Result<Follower> {
    let py = cpggym_agents::python::interpreter();
    let token_dir = std::env::temp_dir().join(format!("cpggym-ga-ray-{}", std::process::id()));
    std::fs::create_dir_all(&token_dir).with_context(|| format!("creating {}", token_dir.display()))?;
    let token_file = token_dir.join("token");
    let log = token_dir.join("follower.log");
    let _ = std::fs::remove_file(endpoints_file);
    let child = Command::new(&py)
        .args(["-m", "cpggym.ray", "endpoints", "--address", address, "--watch", "--exit-with-parent", "--endpoints-file"])
        .arg(endpoints_file)
        .arg("--token-file")
        .arg(&token_file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?)
        .spawn()
        .with_context(|| format!("running {} -m cpggym.ray (for --ray; set CPGGYM_PYTHON to a Python with cpggym[ray])", py.display()))?;
    let mut f = Follower { child, token_dir };
    let deadline = Instant::now() + wait;
    while !(endpoints_file.exists() && token_file.exists()) {
        if let Some(status) = f.child.try_wait().context("waiting for cpggym.ray")? {
            let why = std::fs::read_to_string(&log).unwrap_or_default();
            let why = why.trim();
            let hint = if why.contains("No module named") || why.contains("needs Ray") {
                format!("\n(install the client with Ray into {}: pip install 'cpggym[ray]', or set CPGGYM_PYTHON)", py.display())
            } else {
                String::new()
            };
            bail!("`{} -m cpggym.ray endpoints --address {address}` failed ({status}): {why}{hint}", py.display());
        }
        if Instant::now() > deadline {
            bail!("no endpoints from the Ray cluster at {address} within {:.0} s", wait.as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let token = std::fs::read_to_string(&token_file).with_context(|| format!("reading {}", token_file.display()))?;
    let _ = std::fs::remove_file(&token_file);
    remote.endpoints_file = Some(endpoints_file.to_path_buf());
    remote.token = Some(token.trim().to_string());
    Ok(f)
}
